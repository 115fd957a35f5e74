"""Composability (paper §3.2): which frames L_comp reconstructs, from which frames, and the
composed latents ν that MLP_comp folds from the z between them.

Two forms. From the start (the reacher's): ν_j composes z_1 … z_jC and frame jC is decoded from
frame 0. Segments (the paper's Eq. 4): ν_j composes the C latents of frames (j-1)C+1 … jC and frame
jC is decoded from frame (j-1)C, so that every composition spans C moves, however long the
sequence: where frames are carried, one carry reaches kernel_size // 2 px, and a composition must
stay within it.
"""

from __future__ import annotations

import torch
from torch import nn

from clasp_cli.model.config import ModelConfig
from clasp_cli.model.networks import sample


def composition_targets(cfg: ModelConfig, n_frames: int) -> list[int]:
    """The frames jC, j = 1, 2, …, within a sequence of n_frames (the first comp_frames of them,
    where set); none for a model without composition."""
    c, count = cfg.comp_len, cfg.comp_frames
    targets = list(range(c, n_frames, c)) if cfg.composable else []
    return targets[:count] if count else targets


def composition_sources(cfg: ModelConfig, targets: list[int]) -> list[int]:
    """The frame each target is decoded from, in one generator step with its ν."""
    return [t - cfg.comp_len if cfg.comp_segments else 0 for t in targets]


def _fold(composer: nn.Module, z: torch.Tensor, targets: list[int]) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """MLP_comp folded over z_1, z_2, … from the start of z (B, N, z_dim): q(ν) = (mu, logvar) of
    the composition of the latents up to each target frame (z_t at index t-1)."""
    mu, logvar = composer(torch.cat([z[:, 0], z[:, 1]], dim=-1))
    out = [(mu, logvar)] if 2 in targets else []
    for i in range(2, max(targets)):
        mu, logvar = composer(torch.cat([sample(mu, logvar), z[:, i]], dim=-1))
        if i + 1 in targets:
            out.append((mu, logvar))
    return out


def compose(
    composer: nn.Module, cfg: ModelConfig, z: torch.Tensor, targets: list[int]
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """q(ν_j) = (mu, logvar), each (B, z_dim), for each target frame: the composition of the
    latents z (B, T-1, z_dim) from its source frame to it."""
    if not cfg.comp_segments:
        return _fold(composer, z, targets)
    c = cfg.comp_len  # every segment folded as a sequence of its own, all of them side by side
    segs = torch.stack([z[:, t - c : t] for t in targets], dim=1)  # (B, J, C, z_dim)
    mu, logvar = _fold(composer, segs.flatten(0, 1), [c])[0]
    mus, logvars = mu.unflatten(0, segs.shape[:2]).unbind(1), logvar.unflatten(0, segs.shape[:2]).unbind(1)
    return list(zip(mus, logvars, strict=True))

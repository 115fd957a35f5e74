"""Composability (paper §3.2): which frames L_comp reconstructs, and the composed latents ν that
MLP_comp folds from the z before them.

ν_j composes z_1 … z_jC and frame jC is decoded from frame 0 in one generator step. The paper's
windows (ν_j of the C latents between frames (j-1)C and jC, decoded from frame (j-1)C) made the
reacher's z the pose, and on PushT predicted worse (docs/experiments.md).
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


def composed(
    composer: nn.Module | None, z: torch.Tensor, q_z: tuple[torch.Tensor, torch.Tensor], targets: list[int]
) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
    """The composed latents ν (B, J, z_dim) of the targets, sampled, and their q (mu, logvar) for
    KL(ν). Without a composer (cfg.comp_sum) ν_j is the sum of the sampled z_1 … z_jC, and its q that
    of a sum of independent Gaussians; q_z is z's (mu, logvar), each (B, T-1, z_dim)."""
    if composer is None:
        mu, logvar = q_z
        nu = torch.stack([z[:, :t].sum(1) for t in targets], dim=1)
        return nu, [(mu[:, :t].sum(1), torch.logsumexp(logvar[:, :t], dim=1)) for t in targets]
    q = compose(composer, z, targets)
    return torch.stack([sample(mu, logvar) for mu, logvar in q], dim=1), q


def composed_mean(composer: nn.Module | None, z: torch.Tensor) -> torch.Tensor:
    """The mean of ν composed from all of z (B, C, z_dim), C ≥ 2, folded from the means (the
    probes' reading of a composition): MLP_comp's, or the sum without one."""
    if composer is None:
        return z.sum(1)
    nu = composer(torch.cat([z[:, 0], z[:, 1]], dim=-1))[0]
    for i in range(2, z.shape[1]):
        nu = composer(torch.cat([nu, z[:, i]], dim=-1))[0]
    return nu


def compose(composer: nn.Module, z: torch.Tensor, targets: list[int]) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """MLP_comp folded over z_1, z_2, … from the sequence start (z (B, T-1, z_dim), z_t at index
    t-1): q(ν_j) = (mu, logvar), each (B, z_dim), of the composition of the latents up to each
    target frame."""
    mu, logvar = composer(torch.cat([z[:, 0], z[:, 1]], dim=-1))
    out = [(mu, logvar)] if 2 in targets else []
    for i in range(2, max(targets)):
        mu, logvar = composer(torch.cat([sample(mu, logvar), z[:, i]], dim=-1))
        if i + 1 in targets:
            out.append((mu, logvar))
    return out

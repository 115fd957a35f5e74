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

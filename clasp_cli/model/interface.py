"""The interface both model families implement — CLASP (with its baseline and the supervised model)
and Agrawal et al.'s forward/inverse model — so that training and planning need not ask which."""

from __future__ import annotations

import torch
from torch import nn


class WorldModel(nn.Module):
    """`loss` trains it (forward is the loss, so DistributedDataParallel wraps it); `observe` and
    `imagine` are what the CEM planner drives (plan/cem.py)."""

    # What `imagine` gives of each rollout's last step: a frame (the video models), which the planner
    # scores with its cost features, or the model's own features of it (the forward model).
    imagines_frames = True

    def loss(
        self, frames: torch.Tensor, n_cond: int | None = None, actions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The training objective on frames (B, T, 3, S, S) (and actions (B, T-1) for the labeled
        models): the loss and its parts as detached 0-d tensors."""
        raise NotImplementedError

    def observe(self, frames: torch.Tensor, cond_latents: torch.Tensor | None = None) -> object:
        """The state every rollout of a plan starts from, encoded once from the observed frames."""
        raise NotImplementedError

    def imagine(self, state: object, drive: torch.Tensor) -> tuple[torch.Tensor, object]:
        """M rollouts from one state: each one's last step (frames (M, 3, S, S), or features (M, D)
        where `imagines_frames` is False), and a function that decodes rollout i's frames (None
        where the model predicts no frames)."""
        raise NotImplementedError

    def forward(
        self, frames: torch.Tensor, actions: torch.Tensor | None = None, n_cond: int | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The training loss."""
        return self.loss(frames, n_cond, actions)


def detached(logs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A loss's parts for the log, as 0-d tensors: the training loop reads them as floats after the
    step, so that the step itself has no host sync (and compiles as one graph)."""
    return {k: v.detach() for k, v in logs.items()}

"""The forward/inverse-model baseline after Agrawal et al. 2016 (paper Table 2), trained with labels.

A shared encoder φ = CNN_e (the video model's), an inverse model (φ_t, φ_{t+1}) → u_t and a
forward model (φ_t, u_t) → φ_{t+1}, trained jointly: L = L_inverse + λ·L_forward (λ = 0.1, as in
Agrawal et al.). The forward loss also trains φ, which keeps the features predictable; the
inverse loss keeps them informative about the action. Planning rolls the forward model out in
feature space and scores the last features against the goal's (no image is ever decoded).
"""

from __future__ import annotations

import torch

from clasp_cli.model.config import ModelConfig
from clasp_cli.model.interface import WorldModel, detached
from clasp_cli.model.networks import Encoder, mlp


class ForwardInverse(WorldModel):
    """Agrawal et al.'s joint forward and inverse model over the video model's encoder."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        h = cfg.lstm_hidden
        self.encoder = Encoder(cfg.image_size, cfg.widths, cfg.g_dim)
        self.inverse = mlp([2 * cfg.g_dim, h, h, 1])
        self.forward_model = mlp([cfg.g_dim + 1, h, h, cfg.g_dim])

    def features(self, frames: torch.Tensor) -> torch.Tensor:
        """φ of frames (..., 3, S, S) → (..., g_dim)."""
        lead = frames.shape[:-3]
        return self.encoder(frames.reshape(-1, *frames.shape[-3:]))[0].view(*lead, -1)

    def step(self, phi: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Forward model: φ_t (..., g) and u_t (...,) in degrees → φ_{t+1}; residual, as motion is small."""
        return phi + self.forward_model(torch.cat([phi, (u / self.cfg.action_scale)[..., None]], dim=-1))

    def infer_action(self, phi_a: torch.Tensor, phi_b: torch.Tensor) -> torch.Tensor:
        """Inverse model: the action (degrees) that takes φ_a to φ_b."""
        return self.inverse(torch.cat([phi_a, phi_b], dim=-1))[..., 0] * self.cfg.action_scale

    def loss(
        self, frames: torch.Tensor, n_cond: int | None = None, actions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """L_inverse (actions in units of the action scale) + λ·L_forward over every frame pair."""
        if actions is None:
            raise ValueError("the forward/inverse model trains on action labels")
        phi = self.features(frames)
        u_hat = self.infer_action(phi[:, :-1], phi[:, 1:])
        inv = ((u_hat - actions) / self.cfg.action_scale).pow(2).mean()
        fwd = (self.step(phi[:, :-1], actions) - phi[:, 1:]).pow(2).sum(-1).mean()
        loss = inv + self.cfg.forward_weight * fwd
        logs = {"rec": fwd, "kl_z": torch.zeros(()), "inverse_err_deg": (u_hat - actions).abs().mean(), "loss": loss}
        return loss, detached(logs)

    # --- planning: the interface the CEM planner drives (as CLASP's) ------------------------------

    @torch.no_grad()
    def observe(self, frames: torch.Tensor, cond_latents: torch.Tensor | None = None) -> torch.Tensor:
        """φ of the current (last) observed frame of (1, K, 3, S, S): forward rollouts start there."""
        return self.features(frames[:, -1])

    imagines_frames = False  # its rollouts stay in φ: nothing is decoded

    @torch.no_grad()
    def imagine(self, state: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, None]:
        """M rollouts of actions (M, K) in degrees: the last features (M, g_dim), in the space of φ
        (the cost must be `encoder`), and no frames (nothing is decoded)."""
        return self.rollout_features(state.expand(len(actions), -1), actions), None

    @torch.no_grad()
    def rollout_features(self, phi0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Roll the forward model from φ_0 (B, g) through actions u (B, K): the last features (B, g)."""
        phi = phi0
        for k in range(u.shape[1]):
            phi = self.step(phi, u[:, k])
        return phi

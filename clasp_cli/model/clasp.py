"""The CLASP model (paper §3.1–3.2, App. A–B): SVG-FP backbone, β-KL bottleneck, composability.

One class; `composable=False` is the Denton & Fergus baseline and `supervised=True` the
action-conditioned model after Oh et al. 2015 (the paper's upper bound), which replaces z by an
embedding of the true action. Frames are (B, T, 3, S, S) floats in [0, 1]. z_t is the latent of
the transition from frame t-1 to frame t (index t-1 in arrays); actions u (B, T-1) are degrees.
"""

from __future__ import annotations

import random
from typing import NamedTuple

import torch
from torch import nn

from clasp_cli.model.config import ModelConfig
from clasp_cli.model.networks import (
    ActionTransform,
    Decoder,
    Encoder,
    GaussianMLP,
    LSTMStack,
    kernel_alignment,
    kl_std_normal,
    mlp,
    sample,
)


class Conditioning(NamedTuple):
    """Encoded conditioning frames: g (B, K, g_dim), skip features, latents between them (B, K-1, z)."""

    g: torch.Tensor
    skips: list[torch.Tensor] | None
    latents: torch.Tensor


class CLASP(nn.Module):
    """Stochastic video prediction whose latent is trained to be minimal and composable."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg.image_size, cfg.widths, cfg.g_dim)
        self.decoder = Decoder(cfg.image_size, cfg.widths, cfg.g_dim, cfg.skips)
        if cfg.supervised:
            self.action_embed = mlp([1, 32, cfg.z_dim])
            self.transform = ActionTransform(cfg.g_dim, cfg.z_dim, cfg.factors)
        else:
            self.posterior = GaussianMLP(2 * cfg.g_dim, cfg.infer_hidden, cfg.z_dim)
        # +1: the indicator bit, 0 for a single-step latent z, 1 for a composed latent ν.
        self.generator = LSTMStack(cfg.g_dim + cfg.z_dim + 1, cfg.lstm_hidden, cfg.lstm_layers, cfg.g_dim)
        if cfg.composable and not cfg.supervised:
            self.composer = GaussianMLP(2 * cfg.z_dim, cfg.comp_hidden, cfg.z_dim)

    # --- pieces -------------------------------------------------------------------------------

    def encode(self, frames: torch.Tensor, n_cond: int | None = None) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """All frames in one batched call: g (B, T, g_dim) and the skip features (of frame 0, or of
        the median of the first `n_cond` frames, the conditioning ones; default all)."""
        b, t = frames.shape[:2]
        g, feats = self.encoder(frames.flatten(0, 1))
        skips = None
        if self.cfg.skips and self.cfg.skip_source == "median":
            skips = self.encoder(frames[:, : n_cond or t].median(dim=1).values)[1]
        elif self.cfg.skips:
            skips = [f.view(b, t, *f.shape[1:])[:, 0] for f in feats]
        return g.view(b, t, -1), skips

    def decode(self, g: torch.Tensor, skip_feats: list[torch.Tensor] | None) -> torch.Tensor:
        """Decode (B, N, g_dim) in one call; the skips are shared over N."""
        b, n = g.shape[:2]
        feats = None
        if skip_feats is not None:
            feats = [f[:, None].expand(-1, n, *f.shape[1:]).flatten(0, 1) for f in skip_feats]
        x = self.decoder(g.flatten(0, 1), feats)
        return x.view(b, n, *x.shape[1:])

    def infer(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z_t | x_t, x_{t-1}) for every consecutive pair: (mu, logvar), each (B, T-1, z_dim)."""
        return self.posterior(torch.cat([g[:, 1:], g[:, :-1]], dim=-1))

    def embed_actions(self, u: torch.Tensor) -> torch.Tensor:
        """Supervised model: actions (B, N) in degrees → the latents that drive it (B, N, z_dim)."""
        return self.action_embed((u / self.cfg.action_scale)[..., None])

    def unroll(self, g_cond: torch.Tensor, latents: torch.Tensor, indicator: float = 0.0) -> torch.Tensor:
        """The generator: LSTM(LSTM(x_{t-2}, z_{t-1}), z_t).

        g_cond (B, K, g_dim) are the encoded conditioning frames, latents (B, N, z_dim) with N >= K-1.
        Step t takes the encoding of frame t-1 while it is a conditioning frame, and after that
        its own previous output: predictions are never re-encoded. The supervised model's latents
        are action embeddings, which also transform the LSTM's output. Returns (B, N, g_dim).
        """
        b, k = g_cond.shape[:2]
        state = self.generator.init_state(b, latents.device)
        flag = latents.new_full((b, 1), indicator)
        out, prev = [], None
        for t in range(latents.shape[1]):
            inp = g_cond[:, t] if t < k else prev
            prev, state = self.generator(torch.cat([inp, latents[:, t], flag], dim=-1), state)
            if self.cfg.supervised:
                prev = self.transform(prev, latents[:, t])
            out.append(prev)
        return torch.stack(out, dim=1)

    def compose(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """MLP_comp applied iteratively over C consecutive latents (B, C, z) → q(ν) (mu, logvar)."""
        mu, logvar = self.composer(torch.cat([z[:, 0], z[:, 1]], dim=-1))
        for i in range(2, z.shape[1]):
            mu, logvar = self.composer(torch.cat([sample(mu, logvar), z[:, i]], dim=-1))
        return mu, logvar

    def compose_prefix(self, z: torch.Tensor, c: int, n: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """MLP_comp over z_1, z_2, ... from the start; the q(ν) after every C-th latent, n of them."""
        mu, logvar = self.composer(torch.cat([z[:, 0], z[:, 1]], dim=-1))
        out = [(mu, logvar)] if c == 2 else []
        for i in range(2, n * c):
            mu, logvar = self.composer(torch.cat([sample(mu, logvar), z[:, i]], dim=-1))
            if (i + 1) % c == 0:
                out.append((mu, logvar))
        return out

    # --- training -----------------------------------------------------------------------------

    def supervised_loss(
        self, frames: torch.Tensor, actions: torch.Tensor, n_cond: int
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """The supervised model's objective: reconstruction of every frame from the true actions."""
        g, skips = self.encode(frames, n_cond)
        x_hat = self.decode(self.unroll(g[:, :n_cond], self.embed_actions(actions)), skips)
        rec = 0.5 * (x_hat - frames[:, 1:]).pow(2).flatten(2).sum(-1).mean()
        logs = {"rec": rec.item(), "kl_z": 0.0, "mse_px": (2 * rec / frames[0, 0].numel()).item(), "loss": rec.item()}
        return rec, logs

    def loss(
        self, frames: torch.Tensor, n_cond: int | None = None, step: int = 0, actions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """The training objective L_pred + L_comp (+ the independence penalty); returns (loss, logs).

        Reconstruction is the N(x̂, I) negative log-likelihood, 0.5·Σ(x − x̂)² over a frame's
        pixels and channels (per-pixel means make the KL win and z collapse; MEASURED.md).
        The supervised model needs the actions (B, T-1) and has only the reconstruction term.
        """
        cfg = self.cfg
        b, t = frames.shape[:2]
        if n_cond is None:
            n_cond = random.randint(1, cfg.n_cond) if (cfg.random_cond and self.training) else cfg.n_cond
        if cfg.supervised:
            if actions is None:
                raise ValueError("the supervised model trains on action labels")
            return self.supervised_loss(frames, actions, n_cond)
        g, skips = self.encode(frames, n_cond)
        mu, logvar = self.infer(g)
        z = sample(mu, logvar)
        z_gen = torch.cat([z[:, :n_cond], z[:, n_cond:].detach()], dim=1) if cfg.teacher_posterior else z
        g_pred = self.unroll(g[:, :n_cond], z_gen)
        targets, refs = [frames[:, 1:]], [frames[:, :-1]]
        preds = [g_pred]
        n_groups = (t - 1) // cfg.comp_len if cfg.composable else 0
        if n_groups:
            c = cfg.comp_len
            nus, kl_nu = [], frames.new_zeros(())
            flag = 1.0 if cfg.comp_indicator else 0.0
            if cfg.comp_prefix:
                for nu_mu, nu_logvar in self.compose_prefix(z, c, n_groups):
                    nus.append(sample(nu_mu, nu_logvar))
                    kl_nu = kl_nu + kl_std_normal(nu_mu, nu_logvar).mean()
                # Each ν_j is decoded in one generator step from frame 0 to frame jC.
                nu = torch.stack(nus, dim=1).flatten(0, 1)[:, None]
                g0 = g[:, :1].expand(-1, n_groups, -1).flatten(0, 1)[:, None]
                g_comp = self.unroll(g0, nu, indicator=flag).view(b, n_groups, -1)
                refs.append(frames[:, :1].expand(-1, n_groups, -1, -1, -1))
            else:
                for j in range(n_groups):
                    nu_mu, nu_logvar = self.compose(z[:, j * c : (j + 1) * c])
                    nus.append(sample(nu_mu, nu_logvar))
                    kl_nu = kl_nu + kl_std_normal(nu_mu, nu_logvar).mean()
                # ν_j is decoded from the true frame at the start of its group, x_{jC}, to x_{(j+1)C}.
                g_comp = self.unroll(g[:, 0 : n_groups * c : c], torch.stack(nus, dim=1), indicator=flag)
                refs.append(frames[:, 0 : n_groups * c : c])
            preds.append(g_comp)
            targets.append(frames[:, c : (n_groups + 1) * c : c])
        x_hat = self.decode(torch.cat(preds, dim=1), skips)
        target = torch.cat(targets, dim=1)
        err = 0.5 * (x_hat - target).pow(2)
        mse_px = 2 * err[:, : t - 1].mean() if cfg.motion_weight else None  # unweighted, as without it
        if cfg.motion_weight:
            moved = (target - torch.cat(refs, dim=1)).abs().amax(dim=2, keepdim=True)
            err = err * (1.0 + cfg.motion_weight * moved)
        sq = err.flatten(2).sum(-1)  # (B, N)
        rec = sq[:, : t - 1].mean()
        kl_z = kl_std_normal(mu, logvar).mean()
        beta = cfg.beta_z * (min(step / cfg.beta_warmup, 1.0) if cfg.beta_warmup else 1.0)
        loss = rec + beta * kl_z
        if mse_px is None:
            mse_px = 2 * rec / frames[0, 0].numel()
        logs = {"rec": rec.item(), "kl_z": kl_z.item(), "mse_px": mse_px.item()}
        if n_groups:
            rec_comp = sq[:, t - 1 :].mean()
            kl_nu = kl_nu / n_groups
            loss = loss + rec_comp + cfg.beta_nu * kl_nu
            logs.update(rec_comp=rec_comp.item(), kl_nu=kl_nu.item())
        w = cfg.independence
        if cfg.independence_warmup:
            w *= min(max(step / cfg.independence_warmup - 1.0, 0.0), 1.0)
        if cfg.independence > 0:
            # An action is independent of the state it is applied in; the next pose is not. Penalise
            # the dependence between z_t and the previous frame (kernel alignment, scale-free).
            dep = kernel_alignment(mu.flatten(0, 1), g[:, :-1].detach().flatten(0, 1))
            loss = loss + w * dep
            logs.update(dep=dep.item())
        logs["loss"] = loss.item()
        return loss, logs

    def forward(
        self, frames: torch.Tensor, step: int = 0, actions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss (forward is the loss, so DistributedDataParallel wraps it)."""
        return self.loss(frames, step=step, actions=actions)

    # --- inference ----------------------------------------------------------------------------

    @torch.no_grad()
    def posterior_means(self, frames: torch.Tensor) -> torch.Tensor:
        """Posterior means of z for every consecutive frame pair: (B, T-1, z_dim)."""
        if self.cfg.supervised:
            raise ValueError("the supervised model has no latent posterior")
        g, _ = self.encode(frames)
        return self.infer(g)[0]

    @torch.no_grad()
    def generate(
        self, cond: torch.Tensor, latents: torch.Tensor, cond_latents: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Roll out from conditioning frames (B, K, 3, S, S) with latents for the future steps.

        Latents of the transitions between conditioning frames are `cond_latents` (B, K-1, z_dim)
        or, by default, the posterior means; `latents` (B, N, z_dim) drive the N frames after the
        last conditioning frame. Returns the N predicted frames (B, N, 3, S, S).
        """
        return self.decode(*self.rollout_from(self.condition(cond, cond_latents), latents))

    @torch.no_grad()
    def condition(self, cond: torch.Tensor, cond_latents: torch.Tensor | None = None) -> Conditioning:
        """Encode conditioning frames (B, K, 3, S, S) once, with the latents between them
        (`cond_latents`, or the posterior means), for any number of rollouts from them."""
        g, skips = self.encode(cond)
        if cond_latents is not None:
            z = cond_latents
        elif cond.shape[1] == 1:
            z = g.new_zeros(g.shape[0], 0, self.cfg.z_dim)
        elif self.cfg.supervised:
            raise ValueError("the supervised model needs the actions between its conditioning frames")
        else:
            z = self.infer(g)[0]
        return Conditioning(g, skips, z)

    @torch.no_grad()
    def rollout_from(self, c: Conditioning, latents: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        """`generate` without decoding, from encoded conditioning: the predicted encodings (B, N, g_dim)
        and the skip features to decode them with. Conditioning of batch 1 is shared by all B
        latent sequences (the planner's M rollouts)."""
        b = latents.shape[0]
        g, skips, z = c.g.expand(b, -1, -1), c.skips, c.latents.expand(b, -1, -1)
        if skips is not None:
            skips = [f.expand(b, *f.shape[1:]) for f in skips]
        g_pred = self.unroll(g, torch.cat([z, latents], dim=1))
        return g_pred[:, c.g.shape[1] - 1 :], skips

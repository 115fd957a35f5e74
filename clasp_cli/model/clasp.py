"""The CLASP model (paper §3.1–3.2, App. A–B): SVG-FP backbone, β-KL bottleneck, composability.

One class for three of the four model kinds (ModelConfig.kind): `clasp`; `baseline`, Denton &
Fergus's SVG without composition; and `supervised`, the action-conditioned model after Oh et al.
2015 (the paper's upper bound), which replaces z by an embedding of the true action. Frames are
(B, T, 3, S, S) floats in [0, 1]. z_t is the latent of the transition from frame t-1 to frame t
(index t-1 in arrays); actions u (B, T-1) are degrees."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import nn

from clasp_cli.model.adversary import PatchCritic, adversarial_term
from clasp_cli.model.composition import composed, composition_targets
from clasp_cli.model.config import ModelConfig
from clasp_cli.model.interface import WorldModel, detached
from clasp_cli.model.motion import changed_pixels, kind_moves, motion_weights, reconstruction, shift_costs, shift_votes
from clasp_cli.model.networks import (
    ActionTransform,
    Decoder,
    Encoder,
    GaussianMLP,
    LSTMStack,
    PixelMover,
    frozen,
    kl_std_normal,
    mlp,
    sample,
)

# The vote weights' logits are the weigher's output times this: at 1, Adam (about lr a step) moved a
# weight by under 10% in 250 steps on PushT (agent 1.14, others 1.08); it must fall by e^-4 in a few hundred.
VOTE_WEIGHT_GAIN = 10.0


class Conditioning(NamedTuple):
    """Encoded conditioning frames: g (B, K, g_dim), skip features (the first frame's where frames are
    drawn, the last frame's where they are moved), latents between them (B, K-1, z), the generator's
    state after reading them (None for one frame), where every rollout starts; the last frame."""

    g: torch.Tensor
    skips: list[torch.Tensor] | None
    latents: torch.Tensor
    state: list[tuple[torch.Tensor, torch.Tensor]] | None
    last: torch.Tensor


class CLASP(WorldModel):
    """Stochastic video prediction whose latent is trained to be minimal and composable."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg.image_size, cfg.widths, cfg.g_dim)
        # Moved frames: the decoder reads the previous frame's features (skips) to place its masks.
        self.moves = cfg.output != "draw"
        self.mover = (
            PixelMover(
                cfg.g_dim,
                cfg.move_kernels,
                cfg.kernel_size,
                cfg.image_size,
                cfg.whole_pixel_moves,
                carry=cfg.output == "carry",
                rounded=cfg.round_masks,
                rigid=cfg.rigid_carry,
            )
            if self.moves
            else None
        )
        if cfg.colour_kinds:  # their colours (kind_colours, RGB 0..255) are fitted on the training frames
            self.register_buffer("kind_colours", torch.tensor(cfg.kind_colours).view(-1, 3) / 255.0, persistent=False)
        self.critic = PatchCritic() if cfg.adversarial_weight else None  # model/adversary.py
        mask_bias = self.mover.mask_bias if self.mover is not None else ()
        self.decoder = Decoder(cfg.image_size, cfg.widths, cfg.g_dim, cfg.skips or self.moves, mask_bias)
        if cfg.transforms:
            self.transform = ActionTransform(cfg.g_dim, cfg.z_dim, cfg.factors)
        if cfg.supervised:
            self.action_embed = mlp([cfg.action_dim, 32, cfg.z_dim])
        else:
            self.pair_encoder = (
                Encoder(cfg.image_size, cfg.widths, cfg.g_dim, channels=6) if cfg.posterior_frames else None
            )
            motion = cfg.posterior_shifts or cfg.colour_kinds  # read in place of the encodings g
            reads = cfg.g_dim if cfg.posterior_frames else 0 if motion else 2 * cfg.g_dim
            reads += (cfg.kernel_size**2 if cfg.posterior_shifts else 0) + 3 * cfg.read_kinds
            self.posterior = GaussianMLP(reads, cfg.infer_hidden, cfg.z_dim, unit=cfg.posterior_unit)
            if cfg.vote_weights:  # a pixel's weight from its colour now and before; exp(0) = 1 at first
                self.vote_weigher = nn.Sequential(nn.Conv2d(6, 16, 1), nn.ReLU(), nn.Conv2d(16, 1, 1))
                nn.init.zeros_(self.vote_weigher[-1].weight)
                nn.init.zeros_(self.vote_weigher[-1].bias)
        # +1: the indicator bit, 0 for a single-step latent z, 1 for a composed latent ν.
        self.generator = LSTMStack(cfg.g_dim + cfg.z_dim + 1, cfg.lstm_hidden, cfg.lstm_layers, cfg.g_dim)
        if cfg.composable and not cfg.supervised and not cfg.comp_sum:
            self.composer = GaussianMLP(2 * cfg.z_dim, cfg.comp_hidden, cfg.z_dim)
        if cfg.semi_supervised:
            self.action_head = mlp([cfg.z_dim, 64, cfg.action_dim])
        # The share of β_z, and of z's sampling noise, this training step uses (cfg.beta_warmup sets
        # it); a tensor, so that a compiled step does not recompile as it changes.
        self.register_buffer("beta_scale", torch.ones(()), persistent=False)

    # --- pieces -------------------------------------------------------------------------------

    def encode(self, frames: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        """All frames in one batched call: g (B, T, g_dim) and the skip features: with skips, the
        first frame's (B, C, h, w) each; where frames are moved, every frame's (B, T, C, h, w)."""
        b, t = frames.shape[:2]
        g, feats = self.encoder(frames.flatten(0, 1))
        skips = [f.view(b, t, *f.shape[1:]) for f in feats] if self.moves or self.cfg.skips else None
        if skips and not self.moves:  # drawn frames take the first frame's only
            skips = [f[:, 0] for f in skips]
        return g.view(b, t, -1), skips

    def decode(self, g: torch.Tensor, skip_feats: list[torch.Tensor] | None) -> torch.Tensor:
        """Draw (B, N, g_dim) in one call; the skips (the first frame's) are shared over N."""
        b, n = g.shape[:2]
        feats = None
        if skip_feats is not None:
            feats = [f[:, None].expand(-1, n, *f.shape[1:]).flatten(0, 1) for f in skip_feats]
        x = self.decoder(g.flatten(0, 1), feats)
        return x.view(b, n, *x.shape[1:])

    def frames_from(self, g: torch.Tensor, prev: torch.Tensor | None, feats: list[torch.Tensor] | None) -> torch.Tensor:
        """The frames (B, N, 3, S, S) the generator's outputs g (B, N, g_dim) stand for.

        Drawn: each decoded from its g, `feats` the first frame's skips (or None). Moved: frame n
        moves the pixels of the frame before it, which for the first P is given, prev (B, P, 3,
        S, S) with its features `feats` (B, P, C, h, w) each (teacher forcing), and after those is
        the frame predicted before it, encoded anew for its features."""
        if not self.moves:
            return self.decode(g, feats)
        b, n = g.shape[:2]
        p = min(prev.shape[1], n)
        g0 = g[:, :p].flatten(0, 1)
        x = self._move(g0, prev[:, :p].flatten(0, 1), [f[:, :p].flatten(0, 1) for f in feats])
        out = [x.view(b, p, *x.shape[1:])]
        last = out[0][:, -1]
        for t in range(p, n):
            last = self._move(g[:, t], last, self.encoder(last)[1])
            out.append(last[:, None])
        return torch.cat(out, dim=1)

    def _move(self, g: torch.Tensor, prev: torch.Tensor, feats: list[torch.Tensor]) -> torch.Tensor:
        """One moved frame (B, 3, S, S) from g (B, g_dim) and the frame before it with its features."""
        return self.mover(self.decoder(g, feats), g, prev)

    def reconstruction(self, x_hat: torch.Tensor, target: torch.Tensor, source: torch.Tensor) -> tuple:
        """The weighted term (and the adversary's) and the plain one, of targets (B, N, 3, S, S) from `source`."""
        plain = rec = reconstruction(x_hat, target)
        if self.cfg.motion_weight:
            kinds = self.kind_colours if self.cfg.kind_weights else None
            rec = reconstruction(x_hat, target, motion_weights(target, source, self.cfg.motion_weight, kinds))
        if self.critic is not None:
            rec = rec + adversarial_term(self.critic, self.cfg.adversarial_weight, x_hat, target, source)
        return rec, plain

    def infer(self, frames: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z_t | x_t, x_{t-1}) for every consecutive pair of frames (B, T, 3, S, S), whose encodings
        are g (B, T, g_dim): (mu, logvar), each (B, T-1, z_dim)."""
        b, t = frames.shape[:2]
        feats = []
        if self.pair_encoder is not None:
            pairs = torch.cat([frames[:, 1:], frames[:, :-1]], dim=2).flatten(0, 1)  # (B·(T-1), 6, S, S)
            feats.append(self.pair_encoder(pairs)[0].view(b, t - 1, -1))
        elif not (self.cfg.posterior_shifts or self.cfg.colour_kinds):
            feats.append(torch.cat([g[:, 1:], g[:, :-1]], dim=-1))
        if self.cfg.posterior_shifts:
            cur, prev = frames[:, 1:].flatten(0, 1), frames[:, :-1].flatten(0, 1)
            reach = self.cfg.kernel_size // 2
            weights = self.vote_weights(cur, prev) if self.cfg.vote_weights else None
            # the frames need no gradient, so neither do the costs: only the weights learn
            if self.cfg.shift_votes:
                costs = shift_votes(cur, prev, changed_pixels(cur, prev, dilate=False), reach, weights)
            else:
                costs = shift_costs(cur, prev, changed_pixels(cur, prev), reach)
            feats.append(costs.view(b, t - 1, -1).to(g.dtype))
        if self.cfg.colour_kinds:  # all kinds' memberships shape each centre: all found, those read kept
            feats.append(kind_moves(frames, self.kind_colours)[..., : 3 * self.cfg.read_kinds].to(g.dtype))
        return self.posterior(torch.cat(feats, dim=-1))

    def vote_weights(self, cur: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        """With vote_weights: each pixel's weight (B, 1, S, S), positive, from its colour in frames
        `cur` and `prev` (B, 3, S, S); all 1 before training."""
        logits = VOTE_WEIGHT_GAIN * self.vote_weigher(torch.cat([cur, prev], dim=1).float())
        return logits.clamp(-10, 10).exp()

    def embed_actions(self, u: torch.Tensor) -> torch.Tensor:
        """Supervised model: actions (B, N) in degrees or (B, N, action_dim) → the latents that drive
        it (B, N, z_dim)."""
        return self.action_embed((u[..., None] if u.dim() == 2 else u) / self.cfg.action_scale)

    def unroll(self, g_cond: torch.Tensor, latents: torch.Tensor, indicator: float = 0.0) -> torch.Tensor:
        """The generator: LSTM(LSTM(x_{t-2}, z_{t-1}), z_t).

        g_cond (B, K, g_dim) are the encoded conditioning frames, latents (B, N, z_dim) with N >= K-1.
        Step t takes the encoding of frame t-1 while it is a conditioning frame, and after that its
        own previous output (with `reencode`, `unroll_frames` gives it the frame it predicted). The
        supervised model's latents are action embeddings; they (and z, with latent_transform) also
        transform the LSTM's output. Returns (B, N, g_dim)."""
        return self._unroll(g_cond, latents, indicator)[0]

    def _unroll(
        self, g_cond: torch.Tensor, latents: torch.Tensor, indicator: float = 0.0, state: list | None = None
    ) -> tuple[torch.Tensor, list]:
        """`unroll` from a generator state (None: zeros); also returns the state it ends in."""
        b, k = g_cond.shape[:2]
        state = state or self.generator.init_state(b, latents.device)
        flag = latents.new_full((b, 1), indicator)
        out, prev = [], None
        for t in range(latents.shape[1]):
            inp = g_cond[:, t] if t < k else prev
            prev, state = self.generator(torch.cat([inp, latents[:, t], flag], dim=-1), state)
            if self.cfg.transforms:
                prev = self.transform(prev, latents[:, t])
            out.append(prev)
        return torch.stack(out, dim=1), state

    def unroll_frames(
        self,
        g_cond: torch.Tensor,
        latents: torch.Tensor,
        prev: torch.Tensor,
        feats: list | None,
        state: list | None = None,
        indicator: float = 0.0,
    ) -> torch.Tensor:
        """The frames (B, N, 3, S, S) that latents (B, N, z_dim) make from K given frames (encodings
        g_cond, frames prev (B, K, 3, S, S), features `feats`: the first frame's skips where drawn): the
        steps read those, then their own previous output, or with `reencode` the frame predicted before."""
        if not self.cfg.reencode:
            return self.frames_from(self._unroll(g_cond, latents, indicator, state)[0], prev, feats)
        k = g_cond.shape[1]
        g, state = self._unroll(g_cond, latents[:, :k], indicator, state)
        xs = [self.frames_from(g, prev, feats)]
        last = xs[0][:, -1]
        for t in range(k, latents.shape[1]):
            enc, last_feats = self.encoder(last)
            g_t, state = self._unroll(enc[:, None], latents[:, t : t + 1], indicator, state)
            last = self._move(g_t[:, 0], last, last_feats) if self.moves else self.decode(g_t, feats)[:, 0]
            xs.append(last[:, None])
        return torch.cat(xs, dim=1)

    # --- the objective: L_pred + β_z·KL(z) + L_comp + β_ν·KL(ν) ---------------------------------

    def prediction_term(
        self, frames: torch.Tensor, g: torch.Tensor, skips: list | None, z: torch.Tensor, n_cond: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """L_pred: reconstruct every frame after the first from the previous one (the conditioning
        frames' encodings, then the generator's own outputs) and z. Only the teacher-forced steps'
        error reaches q(z) when `teacher_posterior`. Returns the weighted term and the plain one."""
        if self.cfg.teacher_posterior:
            z = torch.cat([z[:, :n_cond], z[:, n_cond:].detach()], dim=1)
        x_hat = self.unroll_frames(g[:, :n_cond], z, frames[:, :n_cond], skips)
        return self.reconstruction(x_hat, frames[:, 1:], frames[:, :-1])

    def composition_term(
        self, frames: torch.Tensor, g: torch.Tensor, skips: list | None, z: torch.Tensor, q_z: tuple
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """L_comp (weighted) and the mean KL of the composed latents: frame jC decoded from frame 0
        with ν_j (q_z: z's mu and logvar)."""
        targets = composition_targets(self.cfg, frames.shape[1])
        nu, q = composed(getattr(self, "composer", None), z, q_z, targets)  # ν: (B, J, z_dim)
        b, j = nu.shape[:2]
        if self.cfg.comp_latents_only:  # then only ν's path, into q(z) and MLP_comp, takes a gradient
            g, skips = g.detach(), skips and [f.detach() for f in skips]
        g0 = g[:, :1].expand(-1, j, -1).flatten(0, 1)[:, None]
        with frozen(self, on=self.cfg.comp_latents_only):
            g_comp = self.unroll(g0, nu.flatten(0, 1)[:, None], float(self.cfg.comp_indicator)).view(b, j, -1)
            first = frames[:, :1].expand(-1, j, -1, -1, -1)
            feats = skips if not self.moves else [f[:, :1].expand(-1, j, *f.shape[2:]) for f in skips]
            x_hat = self.frames_from(g_comp, first, feats)
        kl_nu = torch.stack([kl_std_normal(mu, logvar).mean() for mu, logvar in q]).mean()
        return self.reconstruction(x_hat, frames[:, targets], first)[0], kl_nu

    def loss(
        self, frames: torch.Tensor, n_cond: int | None = None, actions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The training objective; returns (loss, logs). The supervised model needs the actions
        (B, T-1) and has only its reconstruction term."""
        cfg = self.cfg
        n_cond = n_cond or cfg.n_cond  # training draws it per batch (random_cond)
        g, skips = self.encode(frames)
        if cfg.supervised:
            if actions is None:
                raise ValueError("the supervised model trains on action labels")
            x_hat = self.unroll_frames(g[:, :n_cond], self.embed_actions(actions), frames[:, :n_cond], skips)
            rec, plain = self.reconstruction(x_hat, frames[:, 1:], frames[:, :-1])
            logs = {"rec": rec, "rec_plain": plain, "kl_z": torch.zeros(()), "mse_px": 2 * plain / frames[0, 0].numel()}
            return rec, detached({**logs, "loss": rec})
        mu, logvar = self.infer(frames, g)
        z = sample(mu, logvar, self.beta_scale * cfg.sample_noise)  # the warm-up opens it: from z = μ to a sample
        rec, plain = self.prediction_term(frames, g, skips, z, n_cond)
        kl_z = kl_std_normal(mu, logvar).mean()
        loss = rec + cfg.beta_z * self.beta_scale * kl_z.clamp(min=cfg.kl_free)
        logs = {"rec": rec, "rec_plain": plain, "kl_z": kl_z, "mse_px": 2 * plain / frames[0, 0].numel()}
        composed = composition_targets(cfg, frames.shape[1])
        if composed:
            rec_comp, kl_nu = self.composition_term(frames, g, skips, z, (mu, logvar))
            share = len(composed) / (frames.shape[1] - 1) if cfg.comp_per_frame else 1.0  # of the predicted frames
            loss = loss + share * rec_comp + cfg.beta_nu * kl_nu
            logs.update(rec_comp=rec_comp, kl_nu=kl_nu)
        if cfg.semi_supervised:
            label = self.label_term(z, actions)
            loss = loss + cfg.label_weight * label
            logs["label"] = label
        logs["loss"] = loss
        return loss, detached(logs)

    def label_term(self, z: torch.Tensor, actions: torch.Tensor | None) -> torch.Tensor:
        """The semi-supervised term: ‖MLP(z_t) − u_t/scale‖² averaged over the transitions whose
        label is known (actions (B, T-1) or (B, T-1, d), NaN where training keeps none)."""
        if actions is None:
            raise ValueError("the semi-supervised model trains on the labels it keeps")
        u = actions.reshape(*actions.shape[:2], -1) / self.cfg.action_scale
        known = torch.isfinite(u).all(-1)
        err = (self.action_head(z) - torch.nan_to_num(u)).pow(2).sum(-1)
        return (err * known).sum() / known.sum().clamp(min=1)

    # --- inference ----------------------------------------------------------------------------

    @torch.no_grad()
    def posterior_means(self, frames: torch.Tensor) -> torch.Tensor:
        """Posterior means of z for every consecutive frame pair: (B, T-1, z_dim)."""
        if self.cfg.supervised:
            raise ValueError("the supervised model has no latent posterior")
        return self.infer(frames, self.encode(frames)[0])[0]

    @torch.no_grad()
    def generate(
        self, cond: torch.Tensor, latents: torch.Tensor, cond_latents: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Roll out from conditioning frames (B, K, 3, S, S) with latents for the future steps.

        Latents of the transitions between conditioning frames are `cond_latents` (B, K-1, z_dim)
        or, by default, the posterior means; `latents` (B, N, z_dim) drive the N frames after the
        last conditioning frame. Returns the N predicted frames (B, N, 3, S, S)."""
        return self.rollout(self.condition(cond, cond_latents), latents)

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
            z = self.infer(cond, g)[0]
        # The transitions between the conditioning frames are the same for every rollout from
        # them: read once here (a plan's 40 rollouts then run only their own steps).
        state = self._unroll(g[:, :-1], z)[1] if z.shape[1] else None
        if self.moves:
            skips = [f[:, -1] for f in skips]
        return Conditioning(g, skips, z, state, cond[:, -1])

    # --- planning: the interface the CEM planner drives (ForwardInverse has the same two) ------

    @torch.no_grad()
    def observe(self, frames: torch.Tensor, cond_latents: torch.Tensor | None = None) -> Conditioning:
        """What every rollout of a plan starts from: the observed frames (1, K, 3, S, S) encoded once."""
        return self.condition(frames, cond_latents)

    @torch.no_grad()
    def imagine(self, state: Conditioning, latents: torch.Tensor) -> tuple[torch.Tensor, Callable[[int], torch.Tensor]]:
        """M rollouts (latents (M, K, z_dim)) from one observation: each one's last predicted frame
        (M, 3, S, S), and a function that decodes rollout i's frames (K, 3, S, S).

        The frame is decoded for the planner to score: the generator's own output is trained only
        through the decoder, not to match the encoder's, and scoring it against the goal's encoding
        directly failed (docs/benchmarks.md)."""
        if self.moves or self.cfg.reencode:  # each frame is made from the one before: all are made
            x = self.rollout(state, latents)
            return x[:, -1], lambda i: x[i]
        m, (start, skips, _) = latents.shape[0], self._shared(state, latents.shape[0])
        g = self._unroll(state.g[:, -1:].expand(m, -1, -1), latents, state=start)[0]
        last = self.decode(g[:, -1:], skips)[:, 0]  # only the last frame is scored
        return last, lambda i: self.decode(g[i : i + 1], self._shared(state, 1)[1])[0]

    def _shared(self, c: Conditioning, b: int) -> tuple[list | None, list | None, torch.Tensor]:
        """Conditioning of batch 1 or b as b rollouts read it: the generator's state; the first frame's
        skips, or the last frame's features (b, 1, …) where frames are moved; that frame (b, 1, 3, S, S)."""
        state = None if c.state is None else [(h.expand(b, -1), s.expand(b, -1)) for h, s in c.state]
        skips = None if c.skips is None else [f.expand(b, *f.shape[1:]) for f in c.skips]
        feats = [f[:, None] for f in skips] if self.moves else skips
        return state, feats, c.last.expand(b, *c.last.shape[1:])[:, None]

    @torch.no_grad()
    def rollout(self, c: Conditioning, latents: torch.Tensor, indicator: float = 0.0) -> torch.Tensor:
        """The frames (B, N, 3, S, S) that latents (B, N, z_dim) make from encoded conditioning
        (batch B, or 1 shared by all B: the planner's M rollouts); `indicator`: see `unroll`."""
        b = latents.shape[0]
        state, feats, last = self._shared(c, b)
        return self.unroll_frames(c.g[:, -1:].expand(b, -1, -1), latents, last, feats, state, indicator)

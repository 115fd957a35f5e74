"""The cross-entropy method in the learned action space (paper App. C, Algorithm 1).

Each plan searches sequences of horizon K: M samples, a diagonal Gaussian per step refit on the
M' cheapest, N iterations; the cost compares the last predicted frame with the goal (the cosine
distance of their features; in PushT, the distance between the agent's positions in them). The
first step of the best sequence is the action to execute, u* = MLP_act(z*). The labeled baselines plan over actions directly, from a Gaussian spanning the
action range. Where this departs from the paper (the first samples, rolling out projected
latents) is in CEMConfig and docs/results.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from clasp_cli.errors import ClaspError
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.maps import ActionMaps
from clasp_cli.model.tensors import to_frames, to_tensor
from clasp_cli.plan.features import Features


def vector_range(doc: dict, what: str, example: str) -> tuple[np.ndarray, np.ndarray]:
    """The per-component bounds of the 2-D actions a checkpoint was grounded (or trained) on; one
    clear line where its actions are not `what` (a world's 2-D actions; `example`: its checkpoint)."""
    if "action_range" not in doc:
        raise ClaspError(f"this checkpoint's actions are not {what}: give a checkpoint of that world ({example})")
    low, high = (np.asarray(b, np.float64) for b in doc["action_range"])
    if low.shape != (2,):
        raise ClaspError(f"this checkpoint's actions have {low.size} numbers; {what} have 2")
    return low, high


@dataclass
class CEMConfig:
    """Algorithm 1's parameters: T, K, M, M', N default to the paper's (App. C, Table 5)."""

    steps: int = 5  # T: control steps
    horizon: int = 5  # K: predicted frames per plan
    samples: int = 10  # M: sequences per CEM iteration
    elites: int = 3  # M': sequences the Gaussian is refit on
    iterations: int = 4  # N: CEM iterations
    # The three below depart from the paper where it did not work here (docs/results.md, servo):
    shrink: bool = True  # plan only the steps left until T (False: a receding horizon of K)
    # posterior: the first samples come from the labeled latents' per-dimension mean and spread,
    # where the actions are (the aggregate posterior is wider than the prior along the action);
    # prior: from N(0, I), the paper's.
    init: str = "posterior"
    project: bool = True  # roll out MLP_lat(clip(MLP_act(z))) instead of z (see Planner._drive)
    seed: int = 0


@dataclass
class Plan:
    """One control step's plan: the action to execute and the best predicted trajectory."""

    action: float | np.ndarray  # the reacher's angle; a (u_dim,) move where actions are vectors
    frames: np.ndarray  # (K, S, S, 3) uint8; none for the forward/inverse model
    cost: float
    ms: float


class Planner:
    """CEM over latent sequences, or over action sequences for the labeled baselines, through the
    models' planning interface (`observe`, `imagine`)."""

    def __init__(
        self,
        model: CLASP | ForwardInverse,
        maps: ActionMaps | None,
        features: Features,
        cfg: CEMConfig,
        action_range: tuple[float, float] | tuple[np.ndarray, np.ndarray],
    ) -> None:
        if not 1 <= cfg.elites <= cfg.samples:
            raise ValueError(f"elites must be between 1 and samples ({cfg.samples}), got {cfg.elites}")
        self.model, self.maps, self.features, self.cfg = model, maps, features, cfg
        self.device = next(model.parameters()).device
        # Scalars for the reacher's angle, (u_dim,) bounds for vector actions (PushT's moves).
        self.low, self.high = (torch.as_tensor(np.asarray(b, np.float32), device=self.device) for b in action_range)
        self.gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
        self.in_actions = model.cfg.labeled  # plan over true actions, not latents

    def _noise(self, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.randn(shape, generator=self.gen).to(self.device)

    def _start(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The first sampling distribution (mean, std) over k steps."""
        if self.in_actions:
            shape = (k, *self.low.shape)
            return ((self.low + self.high) / 2).expand(shape), ((self.high - self.low) / 2).expand(shape)
        z_dim = self.model.cfg.z_dim
        if self.cfg.init == "posterior":
            return self.maps.z_mean.expand(k, z_dim), self.maps.z_std.expand(k, z_dim)
        return torch.zeros(k, z_dim, device=self.device), torch.ones(k, z_dim, device=self.device)

    def _drive(self, x: torch.Tensor) -> torch.Tensor:
        """Samples of the planned variable → what the model rolls out (latents, or the
        forward/inverse model's actions)."""
        if self.model.cfg.forward_inverse:
            return x.clamp(self.low, self.high)
        if self.in_actions:
            return self.model.embed_actions(x.clamp(self.low, self.high))
        if self.cfg.project:
            # Roll out the latent of the action that would be executed, so that the plan predicts
            # what the reacher will do: off the action manifold (or outside the range, which is
            # clipped) the generator's motion and MLP_act's reading of it disagree.
            return self.maps.latent(self.maps.action(x).clamp(self.low, self.high))
        return x

    @torch.no_grad()
    def goal_features(self, goal: np.ndarray) -> torch.Tensor:
        """Feature vector (D,) of a goal image (S, S, 3) uint8: computed once per episode."""
        return self.features(to_tensor(goal, self.device)[None])[0]

    @torch.no_grad()
    def plan(
        self,
        observed: np.ndarray,
        goal_features: torch.Tensor,
        horizon: int | None = None,
        past_actions: np.ndarray | None = None,
    ) -> Plan:
        """Plan `horizon` (default K) steps toward the goal from the observed frames (k, S, S, 3)
        uint8, the current one last; the supervised model also needs the k-1 actions between them."""
        t0 = time.perf_counter()
        cfg, k = self.cfg, horizon or self.cfg.horizon
        frames = to_tensor(observed, self.device)[None]
        cond_latents = None
        if self.model.cfg.supervised and len(observed) > 1:
            u = torch.tensor(np.asarray(past_actions, np.float32), device=self.device)
            cond_latents = self.model.embed_actions(u[None])
        state = self.model.observe(frames, cond_latents)  # shared by all M rollouts of every iteration
        mu, sigma = self._start(k)
        for _ in range(cfg.iterations):
            x = mu + sigma * self._noise((cfg.samples, *mu.shape))
            last, decode = self.model.imagine(state, self._drive(x))
            phi = self.features(last) if self.model.imagines_frames else last
            cost = self.features.distance(phi, goal_features)
            order = torch.argsort(cost)
            elite = x[order[: cfg.elites]]
            mu, sigma = elite.mean(0), elite.std(0, unbiased=False) + 1e-3
        best = int(order[0])
        first = x[best, 0]
        u = first if self.in_actions else self.maps.action(first)
        u = u.clamp(self.low, self.high).cpu().numpy()  # only the trained range is executed
        u = float(u) if u.ndim == 0 else u
        ms = (time.perf_counter() - t0) * 1000
        video = to_frames(decode(best)) if decode is not None else np.zeros((0, *observed.shape[1:]), np.uint8)
        return Plan(u, video, float(cost[best]), ms)

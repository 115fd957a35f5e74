"""Visual servoing by planning in the learned action space (paper §4.3, App. C, Algorithm 1).

At each of T control steps, the cross-entropy method searches latent sequences of horizon K: M
samples, a diagonal Gaussian per step refit on the M' cheapest, N iterations; the cost is the
cosine distance between features of the last predicted frame and of the goal. The first latent of
the best sequence becomes the executed action u* = MLP_act(z*), the reacher moves, and the
controller replans from the new observation. The labeled baselines plan over actions directly,
from a Gaussian spanning the action range. Where this departs from the paper (the first samples,
a shrinking horizon, rolling out projected latents) is in CEMConfig and the README.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from clasp_cli.eval.latent import to_tensor
from clasp_cli.features import Features, cosine_distance
from clasp_cli.model.clasp import CLASP, Conditioning
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.maps import ActionMaps
from clasp_cli.sim.reacher import Reacher, wrap_deg


@dataclass
class CEMConfig:
    """Algorithm 1's parameters: T, K, M, M', N default to the paper's (App. C, Table 5)."""

    steps: int = 5  # T: control steps
    horizon: int = 5  # K: predicted frames per plan
    samples: int = 10  # M: sequences per CEM iteration
    elites: int = 3  # M': sequences the Gaussian is refit on
    iterations: int = 4  # N: CEM iterations
    # The three below depart from the paper where it did not work here (README, "Planning"):
    shrink: bool = True  # plan only the steps left until T (False: a receding horizon of K)
    # posterior: the first samples come from the labeled latents' per-dimension mean and spread,
    # where the actions are (the aggregate posterior is wider than the prior along the action);
    # prior: from N(0, I), the paper's.
    init: str = "posterior"
    project: bool = True  # roll out MLP_lat(clip(MLP_act(z))) instead of z (see Planner._latents)
    seed: int = 0


@dataclass
class Plan:
    """One control step's plan: the action to execute and the best predicted trajectory."""

    action: float
    frames: np.ndarray  # (K, S, S, 3) uint8
    cost: float
    ms: float


class Planner:
    """CEM over latent sequences, or over action sequences for the labeled baselines (the
    supervised model rolls its video out; the forward/inverse model its features)."""

    def __init__(
        self,
        model: CLASP | ForwardInverse,
        maps: ActionMaps | None,
        features: Features,
        cfg: CEMConfig,
        action_range: tuple[float, float],
    ) -> None:
        if not 1 <= cfg.elites <= cfg.samples:
            raise ValueError(f"elites must be between 1 and samples ({cfg.samples}), got {cfg.elites}")
        self.model, self.maps, self.features, self.cfg = model, maps, features, cfg
        self.low, self.high = action_range
        self.device = next(model.parameters()).device
        self.gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
        self.in_actions = model.cfg.labeled  # plan over true actions, not latents

    def _noise(self, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.randn(shape, generator=self.gen).to(self.device)

    def _start(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The first sampling distribution (mean, std) over k steps."""
        if self.in_actions:
            mu = torch.full((k,), (self.low + self.high) / 2, device=self.device)
            return mu, torch.full((k,), (self.high - self.low) / 2, device=self.device)
        z_dim = self.model.cfg.z_dim
        if self.cfg.init == "posterior":
            return self.maps.z_mean.expand(k, z_dim), self.maps.z_std.expand(k, z_dim)
        return torch.zeros(k, z_dim, device=self.device), torch.ones(k, z_dim, device=self.device)

    def _latents(self, x: torch.Tensor) -> torch.Tensor:
        """Samples of the planned variable → the latents the video model rolls out."""
        if self.in_actions:
            return self.model.embed_actions(x.clamp(self.low, self.high))
        if self.cfg.project:
            # Roll out the latent of the action that would be executed, so that the plan predicts
            # what the reacher will do: off the action manifold (or outside the range, which is
            # clipped) the generator's motion and MLP_act's reading of it disagree.
            return self.maps.latent(self.maps.action(x).clamp(self.low, self.high))
        return x

    def _cost(
        self, cond: Conditioning | torch.Tensor, x: torch.Tensor, goal: torch.Tensor
    ) -> tuple[torch.Tensor, tuple]:
        """The cost of each of the M samples, in one batch, and what decodes the best one's frames.
        `cond` is the video model's encoded conditioning, or the forward model's current features."""
        if self.model.cfg.forward_inverse:
            phi = self.model.rollout_features(cond.expand(len(x), -1), x.clamp(self.low, self.high))
            return cosine_distance(phi, goal), ()
        g, skips = self.model.rollout_from(cond, self._latents(x))
        last = self.model.decode(g[:, -1:], skips)[:, 0]  # only the last frame is scored
        return cosine_distance(self.features(last), goal), (g, skips)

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
        # Encoded once per plan and shared by all M rollouts of every iteration.
        if self.model.cfg.forward_inverse:
            cond = self.features(frames[:, -1])
        else:
            cond_latents = None
            if self.model.cfg.supervised and len(observed) > 1:
                u = torch.tensor(np.asarray(past_actions, np.float32), device=self.device)
                cond_latents = self.model.embed_actions(u)[None]
            cond = self.model.condition(frames, cond_latents)
        mu, sigma = self._start(k)
        for _ in range(cfg.iterations):
            x = mu + sigma * self._noise((cfg.samples, *mu.shape))
            cost, rollout = self._cost(cond, x, goal_features)
            order = torch.argsort(cost)
            elite = x[order[: cfg.elites]]
            mu, sigma = elite.mean(0), elite.std(0, unbiased=False) + 1e-3
        best = int(order[0])
        first = x[best, 0]
        u = float(first) if self.in_actions else float(self.maps.action(first))
        u = float(np.clip(u, self.low, self.high))  # the reacher executes only the trained range
        ms = (time.perf_counter() - t0) * 1000
        video = np.zeros((0, *observed.shape[1:]), np.uint8)  # the forward/inverse model predicts no frames
        if rollout:
            g, skips = rollout
            best_skips = [f[best : best + 1] for f in skips] if skips is not None else None
            frames = self.model.decode(g[best : best + 1], best_skips)[0]
            video = (frames.movedim(1, -1).clamp(0, 1) * 255 + 0.5).byte().cpu().numpy()
        return Plan(u, video, float(cost[best]), ms)


@torch.no_grad()
def goal_features(features: Features, goal: np.ndarray, device: torch.device) -> torch.Tensor:
    """Feature vector (D,) of a goal image (S, S, 3) uint8."""
    return features(to_tensor(goal, device)[None])[0]


def servo(planner: Planner, env: Reacher, goal: np.ndarray) -> dict:
    """Run T control steps in `env` from its current state toward the goal image.

    Returns the executed frames (T+1, S, S, 3), the plans and per-step actions and angles.
    """
    g = goal_features(planner.features, goal, planner.device)
    cfg = planner.cfg
    frames, plans, angles = [env.render()], [], [env.angle]
    for t in range(cfg.steps):
        # The horizon shrinks to the steps left, so that the plan must arrive by step T (with a
        # fixed K, each step executes only a fraction of a K-step plan and never arrives).
        horizon = min(cfg.horizon, cfg.steps - t) if cfg.shrink else cfg.horizon
        # The video models condition on up to n_cond observed frames (their predictions improve
        # with history: 1.25° against 1.44° one step ahead); the forward model reads only the last.
        keep = 1 if planner.model.cfg.forward_inverse else planner.model.cfg.n_cond
        seen = frames[-keep:]
        past = [p.action for p in plans][len(plans) - len(seen) + 1 :]
        plan = planner.plan(np.stack(seen), g, horizon, np.asarray(past))
        env.step(plan.action)
        frames.append(env.render())
        plans.append(plan)
        angles.append(env.angle)
    return {"frames": np.stack(frames), "plans": plans, "angles": angles}


def angular_distance(a: float, b: float) -> float:
    """|a − b| on the circle, degrees in [0, 180]."""
    return float(abs((a - b + 180.0) % 360.0 - 180.0))


def episode_setup(rng: np.random.Generator, cfg: CEMConfig, action_range: tuple[float, float]) -> tuple[float, float]:
    """The paper's protocol: a uniform random start, and a goal T random actions from the range away."""
    start = float(rng.uniform(0, 360))
    goal = float(wrap_deg(start + rng.uniform(*action_range, cfg.steps).sum()))
    return start, goal


def plan_figure(plans: list[Plan], observations: np.ndarray, goal: np.ndarray, alpha: float = 0.35) -> np.ndarray:
    """Fig. 6 left: one row per control step — the observation, then the best predicted
    trajectory — with the goal superimposed on every image; shorter (shrunk) plans end in white."""
    width = 1 + max(len(p.frames) for p in plans)
    rows = []
    for obs, plan in zip(observations, plans, strict=False):
        row = np.concatenate([obs[None], plan.frames]).astype(np.float32)
        row = ((1 - alpha) * row + alpha * goal.astype(np.float32)).clip(0, 255).astype(np.uint8)
        pad = np.full((width - len(row), *goal.shape), 255, np.uint8)
        rows.append(np.concatenate(list(np.concatenate([row, pad])), axis=1))
    return np.concatenate(rows, axis=0)

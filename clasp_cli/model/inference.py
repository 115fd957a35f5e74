"""What a trained video model does with frames: transplant a motion, predict from actions.

Frames in and out are uint8 arrays (B, T, S, S, 3); actions are the data's units (the reacher's
degrees; BAIR's (dx, dy) moves).
"""

from __future__ import annotations

import numpy as np
import torch

from clasp_cli.errors import ClaspError
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.maps import ActionMaps
from clasp_cli.model.tensors import to_frames, to_tensor


def _device(model: torch.nn.Module) -> torch.device:
    return next(model.parameters()).device


# How a motion is read from q(z) (docs/results.md, what z carries): `mean` its means; `active` its
# means where the posterior is narrower than ACTIVE_STD and the prior's mean (0) where it is about
# as wide as the prior (an unused dimension, whose mean still moves with the pose); `sample` one
# draw, what the generator was trained on.
READINGS = ("mean", "active", "sample")
ACTIVE_STD = 0.5


@torch.no_grad()
def read_latents(model: CLASP, frames: torch.Tensor, reading: str = "mean", seed: int = 0) -> torch.Tensor:
    """The latents (B, T-1, z_dim) of every consecutive pair of frames (B, T, 3, S, S), read from
    q(z) as `reading` says."""
    if reading not in READINGS:
        raise ClaspError(f"unknown reading {reading!r}: choose one of {', '.join(READINGS)}")
    mu, logvar = model.infer(frames, model.encode(frames)[0])
    std = (0.5 * logvar).exp()
    if reading == "active":
        return torch.where(std < ACTIVE_STD, mu, torch.zeros_like(mu))
    if reading == "sample":
        eps = torch.randn(mu.shape, generator=torch.Generator().manual_seed(seed)).to(mu.device)
        return mu + eps * std
    return mu


@torch.no_grad()
def transplant(model: CLASP, donor: np.ndarray, recipient: np.ndarray, reading: str = "mean") -> np.ndarray:
    """Donor (B, T, S, S, 3) and recipient (B, K, S, S, 3) → (B, T-1, S, S, 3).

    z is read from the posterior of each consecutive donor pair (`reading`: READINGS); the rollout
    starts from the recipient's frames (the last one is the starting state) and never sees a donor
    frame.
    """
    device = _device(model)
    z = read_latents(model, to_tensor(donor, device), reading)
    return to_frames(model.generate(to_tensor(recipient, device), z))


@torch.no_grad()
def sequence_latents(model: CLASP, frames: np.ndarray, batch: int = 50) -> np.ndarray:
    """Posterior means of every consecutive pair of (N, T, S, S, 3) sequences: (N, T-1, z_dim)."""
    device = _device(model)
    out = [model.posterior_means(to_tensor(frames[i : i + batch], device)) for i in range(0, len(frames), batch)]
    return torch.cat(out).cpu().numpy()


def action_latents(model: CLASP, maps: ActionMaps | None, u: torch.Tensor) -> torch.Tensor:
    """The latents (B, N, z_dim) that drive the generator for actions u (B, N[, u_dim])."""
    if model.cfg.supervised:
        return model.embed_actions(u)
    if maps is None:  # callers load a latent model with its map (model.store.load_predictor)
        raise ValueError("a latent model needs its action map to turn actions into latents")
    return maps.latent(u)


@torch.no_grad()
def predict(
    model: CLASP,
    maps: ActionMaps | None,
    cond: np.ndarray,
    actions: np.ndarray,
    cond_actions: np.ndarray | None = None,
) -> np.ndarray:
    """Conditioning frames (B, K, S, S, 3) and actions (B, N) → (B, N, S, S, 3).

    The latents between the conditioning frames are CLASP's posterior means; the supervised model
    needs their actions, `cond_actions` (B, K-1), instead.
    """
    device = _device(model)
    u = torch.tensor(np.asarray(actions, dtype=np.float32), device=device)
    cond_lat = None
    if model.cfg.supervised and cond.shape[1] > 1:
        if cond_actions is None:
            raise ClaspError("the supervised model needs the actions between its conditioning frames")
        cond_lat = model.embed_actions(torch.tensor(np.asarray(cond_actions, dtype=np.float32), device=device))
    return to_frames(model.generate(to_tensor(cond, device), action_latents(model, maps, u), cond_lat))

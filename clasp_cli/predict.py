"""Action-conditioned prediction (paper §4.2, Table 1): the video an action sequence produces.

CLASP and its baseline turn each action into a latent with MLP_lat and roll the generator out;
the supervised model takes the actions themselves.
"""

from __future__ import annotations

import numpy as np
import torch

from clasp_cli.data.dataset import Split
from clasp_cli.errors import ClaspError
from clasp_cli.eval.angle import detect_angles, error_report
from clasp_cli.eval.latent import to_tensor
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.maps import ActionMaps


def action_latents(model: CLASP, maps: ActionMaps | None, u: torch.Tensor) -> torch.Tensor:
    """The latents (B, N, z_dim) that drive the generator for actions u (B, N) in degrees."""
    if model.cfg.supervised:
        return model.embed_actions(u)
    if maps is None:
        raise ClaspError("this checkpoint has no action map: run `clasp fit-map` on it first")
    return maps.latent(u)


@torch.no_grad()
def predict(
    model: CLASP,
    maps: ActionMaps | None,
    cond: np.ndarray,
    actions: np.ndarray,
    cond_actions: np.ndarray | None = None,
) -> np.ndarray:
    """Conditioning frames (B, K, S, S, 3) uint8 and actions (B, N) deg → (B, N, S, S, 3) uint8.

    The latents between the conditioning frames are CLASP's posterior means; the supervised model
    needs their actions, `cond_actions` (B, K-1), instead.
    """
    device = next(model.parameters()).device
    u = torch.tensor(np.asarray(actions, dtype=np.float32), device=device)
    cond_lat = None
    if model.cfg.supervised and cond.shape[1] > 1:
        if cond_actions is None:
            raise ClaspError("the supervised model needs the actions between its conditioning frames")
        cond_lat = model.embed_actions(torch.tensor(np.asarray(cond_actions, dtype=np.float32), device=device))
    out = model.generate(to_tensor(cond, device), action_latents(model, maps, u), cond_lat)
    return (out.movedim(-3, -1).clamp(0, 1) * 255 + 0.5).byte().cpu().numpy()


class PredictionTask:
    """The Table 1 protocol on the first n test sequences: condition on n_cond frames, predict
    n_future from the true actions, compare detected angles of predicted and true frames."""

    def __init__(self, split: Split, n: int, n_cond: int = 5, n_future: int = 10, method: str | None = None) -> None:
        if n <= 0:
            raise ClaspError(f"--sequences must be > 0, got {n}")
        if n > len(split):
            raise ClaspError(f"--sequences {n}: the test split has only {len(split)} sequences")
        if n_cond < 1 or n_cond + n_future > split.frames.shape[1]:
            raise ClaspError(
                f"{n_cond} conditioning + {n_future} predicted frames do not fit {split.frames.shape[1]}-frame sequences"
            )
        self.split, self.n, self.n_cond, self.n_future = split, n, n_cond, n_future
        self.method = method or split.detector
        self.lengths = split.arm_length_px()[:n]
        end = n_cond + n_future
        self.actions = np.asarray(split.actions[:n, : end - 1], dtype=np.float32)
        true = np.asarray(split.frames[:n, n_cond - 1 : end])
        self.true_angles = self._detect(true)  # (n, 1 + n_future): the last conditioning frame first

    def _detect(self, frames: np.ndarray) -> np.ndarray:
        n, t = frames.shape[:2]
        flat = frames.reshape(-1, *frames.shape[2:])
        return detect_angles(flat, self.method, np.repeat(self.lengths, t)).reshape(n, t)

    def start_state(self) -> dict:
        """The arm never moves: every predicted frame is the last conditioning frame."""
        return error_report(np.repeat(self.true_angles[:, :1], self.n_future, axis=1), self.true_angles[:, 1:])

    def random_actions(self, low: float, high: float, seed: int = 0) -> dict:
        """Random actions from the same range, applied exactly to the last conditioning angle."""
        u = np.random.default_rng(seed).uniform(low, high, (self.n, self.n_future))
        return error_report(self.true_angles[:, :1] + np.cumsum(u, axis=1), self.true_angles[:, 1:])

    def model(self, model: CLASP, maps: ActionMaps | None, batch: int = 50) -> dict:
        """The error of a model's predictions (maps: its MLP_lat; None for the supervised model)."""
        k = self.n_cond
        outs = []
        for lo in range(0, self.n, batch):
            sl = slice(lo, min(lo + batch, self.n))
            cond = np.asarray(self.split.frames[sl, :k])
            outs.append(predict(model, maps, cond, self.actions[sl, k - 1 :], self.actions[sl, : k - 1]))
        return error_report(self._detect(np.concatenate(outs)), self.true_angles[:, 1:])


def prediction_error(model: CLASP, maps: ActionMaps | None, split: Split, n: int = 100) -> dict:
    """Table 1's error of one model on the first n sequences of a split, default protocol."""
    task = PredictionTask(
        split, min(n, len(split)), model.cfg.n_cond, min(model.cfg.n_future, split.frames.shape[1] - model.cfg.n_cond)
    )
    return task.model(model, maps)

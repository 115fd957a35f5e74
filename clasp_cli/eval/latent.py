"""What the latent z carries: PCA structure (paper §4.1, Fig. 3) and probes for action vs pose.

A disentangled z predicts the action u (R² near 1) and nothing of the absolute pose (R² near 0)
under a *non-linear* probe: linear probes miss codes that carry both, folded together.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from clasp_cli.data.dataset import DataSplit, Split
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.inference import read_latents
from clasp_cli.model.tensors import to_tensor


def frame_pairs(split: DataSplit, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n random consecutive test pairs: frames (n, 2, S, S, 3), actions u (n,) or (n, d), and the pose
    before the action as features (n, k): cos/sin of the reacher's angle, else the split's state."""
    rng = np.random.default_rng(seed)
    seqs = rng.integers(0, len(split), n)
    ts = rng.integers(1, split.frames.shape[1], n)
    order = np.argsort(seqs, kind="stable")  # memory-map and record-cache friendly
    pairs = list(zip(seqs[order].tolist(), ts[order].tolist(), strict=True))
    frames = np.stack([split.frames[s, t - 1 : t + 1] for s, t in pairs])
    u = np.stack([split.actions[s, t - 1] for s, t in pairs]).astype(np.float64)
    if isinstance(split, Split):
        rad = np.radians(np.array([split.angles[s, t - 1] for s, t in pairs], np.float64))
        pose = np.stack([np.cos(rad), np.sin(rad)], 1)
    else:  # BAIR's end-effector position, a LeRobot dataset's state (none for plain videos)
        pose = np.stack([split.state[s, t - 1] for s, t in pairs]).astype(np.float64).reshape(n, -1)
    return frames, u, pose


@torch.no_grad()
def posterior_means(model: CLASP, frames: np.ndarray, batch: int = 250, reading: str = "mean") -> np.ndarray:
    """Posterior means of (n, 2, S, S, 3) pairs: (n, z_dim); with `reading` "sample", one draw of
    q(z) each (what the generator trains on), seeded by the batch's place."""
    device = next(model.parameters()).device
    out = [
        read_latents(model, to_tensor(frames[i : i + batch], device), reading, seed=i)[:, 0]
        for i in range(0, len(frames), batch)
    ]
    return torch.cat(out).cpu().numpy().astype(np.float64)


def r2(pred: np.ndarray, y: np.ndarray) -> float:
    """Coefficient of determination, averaged over target columns."""
    y = y.reshape(len(y), -1)
    pred = pred.reshape(len(pred), -1)
    ss_res = ((y - pred) ** 2).sum(0)
    ss_tot = ((y - y.mean(0)) ** 2).sum(0)
    return float(np.mean(1.0 - ss_res / np.maximum(ss_tot, 1e-12)))


FOLDS = [(slice(0, None, 2), slice(1, None, 2)), (slice(1, None, 2), slice(0, None, 2))]  # interleaved


def knn_r2(x: np.ndarray, y: np.ndarray, k: int = 10) -> float:
    """Two-fold k-nearest-neighbour regression R² of y from x.

    Distances are in x's own units, not standardised: a dimension counts by its spread, as in the
    PCA, and a nearly constant, unused latent dimension cannot drown the ones in use.
    """
    x = x.reshape(len(x), -1)
    preds, trues = [], []
    for tr, te in FOLDS:
        d = ((x[te, None, :] - x[None, tr, :]) ** 2).sum(-1)
        kk = min(k, d.shape[1] - 1)  # a small sample: fewer neighbours
        nn_idx = np.argpartition(d, kk, axis=1)[:, :kk]
        preds.append(y[tr][nn_idx].mean(1))
        trues.append(y[te])
    return r2(np.concatenate(preds), np.concatenate(trues))


def linear_r2(x: np.ndarray, y: np.ndarray) -> float:
    """Two-fold least-squares R² of y from x."""
    xa = np.concatenate([x, np.ones((len(x), 1))], 1)
    preds, trues = [], []
    for tr, te in FOLDS:
        w, *_ = np.linalg.lstsq(xa[tr], y[tr], rcond=None)
        preds.append(xa[te] @ w)
        trues.append(y[te])
    return r2(np.concatenate(preds), np.concatenate(trues))


def probe_report(mu: np.ndarray, u: np.ndarray, pose: np.ndarray) -> tuple[dict, np.ndarray]:
    """PCA and probes of latents mu (n, d) against the true action u (n,) or (n, k) and the pose
    features before it (n, m).

    Returns the report and the first two principal components (n, 2).
    """
    centred = mu - mu.mean(0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    var = s**2 / max(np.sum(s**2), 1e-12)
    pcs = centred @ vt[:2].T
    pc1 = pcs[:, 0]
    u_cols = u.reshape(len(u), -1)
    u_ok = np.isfinite(u_cols).all(1) & (u_cols.shape[1] > 0)  # unlabeled video: no action probes
    pose_ok = np.isfinite(pose).all(1) & (pose.shape[1] > 0)

    def probe(fn: Callable, x: np.ndarray, y: np.ndarray, ok: np.ndarray) -> float | None:
        return round(fn(x[ok], y[ok]), 4) if ok.sum() >= 20 else None

    # |r| of PC1 with the action (its best-correlated component, for a 2-D action)
    pearson = None
    if u_ok.sum() >= 20:
        cols = u_cols[u_ok].T
        pearson = max(abs(float(np.corrcoef(pc1[u_ok], c)[0, 1])) for c in cols) if pc1[u_ok].std() > 0 else 0.0
    # The other direction, weighted by variance as the PCA is: how much of z the action alone
    # explains. Probes of the pose *from* z miss codes that wind around the circle several times
    # (a sinusoid of the pose with k periods); z predicted from u catches any pose dependence.
    z_from_u = None
    if u_ok.sum() >= 20:
        z_var = mu[u_ok].var(0)
        per_dim = [knn_r2(u_cols[u_ok], mu[u_ok, d]) for d in range(mu.shape[1])]
        z_from_u = round(float(np.average(per_dim, weights=z_var + 1e-12)), 4)
    report = {
        "pairs": int(len(mu)),
        "pca_var_ratio": [round(float(v), 4) for v in var[:3]],
        "pc1_pearson_u": None if pearson is None else round(pearson, 4),
        "knn_r2_u": probe(knn_r2, mu, u_cols, u_ok),
        "knn_r2_pose": probe(knn_r2, mu, pose, pose_ok),
        "linear_r2_u": probe(linear_r2, mu, u_cols, u_ok),
        "linear_r2_pose": probe(linear_r2, mu, pose, pose_ok),
        "knn_r2_z_from_u": z_from_u,
    }
    return report, pcs


def latent_report(model: CLASP, split: DataSplit, n: int = 1000, seed: int = 0) -> tuple[dict, np.ndarray, np.ndarray]:
    """PCA of the posterior means of n test pairs, and what they predict (u, the pose).

    Returns the report, the first two principal components (n, 2) and the true actions.
    """
    frames, u, pose = frame_pairs(split, n, seed)
    report, pcs = probe_report(posterior_means(model, frames), u, pose)
    return report, pcs, u

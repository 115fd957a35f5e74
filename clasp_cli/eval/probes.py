"""The field's measures of a latent action space, on the reacher: probes and composability.

Latent-action papers report how well the true action can be read from the latent (a linear probe:
R² and MSE of u from z), the same read from the encoder's own state as a reference, and a leakage
probe (R² of the absolute pose from z: low is good). Every probe here is fit on half of the test
sequences and scored on the other half, so no sequence is on both sides. Each is reported for two
readings of q(z): its means (what transplant and prediction feed the generator, and what the field
mostly reports) and a sample of it (what the generator was trained on). Composability is reported
directly: how far the composed latent ν(z_1..z_C) lies from the latent of the C-step transition,
and how far the rotation decoded from ν lies from the sum of the parts' rotations.
"""

from __future__ import annotations

import numpy as np
import torch

from clasp_cli.data.dataset import Split
from clasp_cli.eval.latent import r2
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.composition import composed_mean
from clasp_cli.model.inference import ACTIVE_STD
from clasp_cli.model.tensors import to_frames, to_tensor
from clasp_cli.perceive.reacher import angle_diff, detect_angles, detector_for

RIDGE = 1e-3  # a small ridge: the encoder's 2·g_dim features are many for a few hundred sequences


@torch.no_grad()
def transitions(model: CLASP, split: Split, n: int, batch: int = 50) -> dict[str, np.ndarray]:
    """Every transition of the first n test sequences: the encoder's state of both frames
    (n·(T-1), 2·g_dim), the posterior's mean and std, one sample of it, the action u, the pose before
    it (cos, sin of the angle) and the sequence each came from."""
    device = next(model.parameters()).device
    gen = torch.Generator().manual_seed(0)
    out: dict[str, list] = {"state": [], "mean": [], "std": [], "sample": []}
    for lo in range(0, n, batch):
        x = to_tensor(np.asarray(split.frames[lo : min(n, lo + batch)]), device)
        g = model.encode(x)[0]
        mu, logvar = model.infer(x, g)
        std = (0.5 * logvar).exp()
        eps = torch.randn(mu.shape, generator=gen).to(device)
        for key, v in (("state", torch.cat([g[:, :-1], g[:, 1:]], -1)), ("mean", mu), ("std", std)):
            out[key].append(v.flatten(0, 1).cpu().numpy())
        out["sample"].append((mu + eps * std).flatten(0, 1).cpu().numpy())
    t = split.frames.shape[1] - 1
    rad = np.radians(np.asarray(split.angles[:n, :-1], np.float64)).ravel()
    return {
        **{k: np.concatenate(v).astype(np.float64) for k, v in out.items()},
        "u": np.asarray(split.actions[:n], np.float64).reshape(-1, 1),
        "pose": np.stack([np.cos(rad), np.sin(rad)], 1),
        "sequence": np.repeat(np.arange(n), t),
    }


def _halves(sequence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fit on the even sequences, score on the odd ones."""
    fit = sequence % 2 == 0
    return fit, ~fit


def _standardised(x: np.ndarray, fit: np.ndarray) -> np.ndarray:
    return (x - x[fit].mean(0)) / np.maximum(x[fit].std(0), 1e-8)


def linear_probe(x: np.ndarray, y: np.ndarray, sequence: np.ndarray) -> dict:
    """Ridge least squares of y from x, fit on half the sequences: R² and MSE on the other half."""
    fit, score = _halves(sequence)
    xs = _standardised(x, fit)
    xa = np.concatenate([xs, np.ones((len(xs), 1))], 1)
    a = xa[fit]
    w = np.linalg.solve(a.T @ a + RIDGE * len(a) * np.eye(a.shape[1]), a.T @ y[fit])
    pred = xa[score] @ w
    return {"r2": round(r2(pred, y[score]), 4), "mse": round(float(((pred - y[score]) ** 2).mean()), 4)}


def knn_probe(x: np.ndarray, y: np.ndarray, sequence: np.ndarray, k: int = 10, standardise: bool = False) -> float:
    """k-nearest-neighbour R² of y from x, neighbours from the fitting half only. `standardise`:
    every dimension scaled to unit spread first (an unused dimension then counts like a used one)."""
    fit, score = _halves(sequence)
    xs = _standardised(x, fit) if standardise else x
    d = ((xs[score, None, :] - xs[None, fit, :]) ** 2).sum(-1)
    k = min(k, d.shape[1] - 1)  # a small sample: fewer neighbours
    idx = np.argpartition(d, k, axis=1)[:, :k]
    return round(r2(y[fit][idx].mean(1), y[score]), 4)


def mlp_probe(x: np.ndarray, y: np.ndarray, sequence: np.ndarray, steps: int = 500, seed: int = 0) -> dict:
    """A small MLP (two hidden layers of 64) of y from x, fit on half the sequences: R² and MSE on
    the other half. The reference for the encoder's state, from which u is not linear."""
    fit, score = _halves(sequence)
    xs = torch.tensor(_standardised(x, fit), dtype=torch.float32)
    y_mu, y_sd = y[fit].mean(0), np.maximum(y[fit].std(0), 1e-8)
    ys = torch.tensor((y - y_mu) / y_sd, dtype=torch.float32)
    torch.manual_seed(seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], 64), torch.nn.ReLU(), torch.nn.Linear(64, 64), torch.nn.ReLU(),
        torch.nn.Linear(64, y.shape[1]),
    )  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), lr=3e-3, weight_decay=1e-4)
    idx = torch.from_numpy(np.flatnonzero(fit))
    with torch.enable_grad():
        for _ in range(steps):
            loss = (net(xs[idx]) - ys[idx]).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        pred = net(xs[torch.from_numpy(np.flatnonzero(score))]).numpy() * y_sd + y_mu
    return {"r2": round(r2(pred, y[score]), 4), "mse": round(float(((pred - y[score]) ** 2).mean()), 4)}


def probe_table(data: dict[str, np.ndarray]) -> dict:
    """The probes of u and of the pose from the posterior's means and samples, and from the
    encoder's state (the reference: all an inverse model reading the encoder could find)."""
    seq, u, pose = data["sequence"], data["u"], data["pose"]
    active = data["std"].mean(0) < ACTIVE_STD  # in use: narrower than the prior on average
    table: dict = {
        "transitions": int(len(u)),
        "fit_on": "even test sequences",
        "scored_on": "odd test sequences",
        "active_dims": int(active.sum()),
        "posterior_std_per_dim": [round(float(s), 3) for s in data["std"].mean(0)],
    }
    for reading in ("mean", "sample"):
        x = data[reading]
        table[reading] = {
            "u_linear": linear_probe(x, u, seq),
            "u_knn_r2": knn_probe(x, u, seq),
            "pose_linear": linear_probe(x, pose, seq),  # leakage: low is good
            "pose_knn_r2": knn_probe(x, pose, seq),
            "pose_knn_r2_standardised": knn_probe(x, pose, seq, standardise=True),
        }
    table["mean"]["pose_linear_active_dims"] = (
        linear_probe(data["mean"][:, active], pose, seq) if active.any() else None
    )
    table["mean"]["u_mlp"] = mlp_probe(data["mean"], u, seq)
    table["encoder_state"] = {
        "u_linear": linear_probe(data["state"], u, seq),
        "u_mlp": mlp_probe(data["state"], u, seq),
        "pose_linear": linear_probe(data["state"], pose, seq),
    }
    return table


@torch.no_grad()
def composability(model: CLASP, split: Split, n: int, method: str | None = None) -> dict | None:
    """‖ν(z_1..z_C) − z(x_0 → x_C)‖ / ‖z(x_0 → x_C)‖ from the posterior means of n test sequences,
    and the rotation decoded from ν (one step from frame 0) against the sum of the rotations each
    z_i decodes to from frame i-1, and against the true sum. None for a model without a composer."""
    if not model.cfg.composable:
        return None
    device = next(model.parameters()).device
    c = model.cfg.comp_len
    x = to_tensor(np.asarray(split.frames[:n, : c + 1]), device)
    g = model.encode(x)[0]
    z = model.infer(x, g)[0]  # (n, C, z_dim)
    nu = composed_mean(getattr(model, "composer", None), z)
    direct = model.infer(x[:, [0, c]], g[:, [0, c]])[0][:, 0]
    rel = ((nu - direct).norm(dim=-1) / direct.norm(dim=-1).clamp_min(1e-8)).cpu().numpy()

    def decoded(start: int, latent: torch.Tensor, indicator: float) -> np.ndarray:
        """One generator step from frame `start` with `latent`, made into a frame: (n, S, S, 3)."""
        return to_frames(model.rollout(model.condition(x[:, start : start + 1]), latent[:, None], indicator)[:, 0])

    method = method or detector_for(split.variant)
    lengths = split.arm_length_px()[:n]
    angles = np.asarray(split.angles[:n, : c + 1], np.float64)
    flag = 1.0 if model.cfg.comp_indicator else 0.0
    composed = angle_diff(detect_angles(decoded(0, nu, flag), method, lengths), angles[:, 0])
    parts = sum(angle_diff(detect_angles(decoded(i, z[:, i], 0.0), method, lengths), angles[:, i]) for i in range(c))
    truth = np.asarray(split.actions[:n, :c], np.float64).sum(1)

    def mean_abs(d: np.ndarray) -> float | None:
        d = np.abs(d[np.isfinite(d)])  # frames with no arm detected are counted, not averaged
        return round(float(d.mean()), 3) if d.size else None

    return {
        "sequences": int(n),
        "steps": int(c),
        "latent_rel_error_mean": round(float(rel.mean()), 4),
        "latent_rel_error_median": round(float(np.median(rel)), 4),
        "composed_vs_parts_deg": mean_abs(angle_diff(composed, parts)),
        "composed_vs_truth_deg": mean_abs(angle_diff(composed, truth)),
        "parts_vs_truth_deg": mean_abs(angle_diff(parts, truth)),
        "undetected": int((~np.isfinite(composed + parts)).sum()),
    }


def action_probes(model: CLASP, split: Split, n: int = 200) -> dict:
    """The probe table and composability on the first n test sequences of a reacher split."""
    n = min(n, len(split))
    return {
        "probes": {"sequences": int(n), **probe_table(transitions(model, split, n))},
        "composability": composability(model, split, n),
    }

"""Trajectory transplantation: the motion of a donor video, rolled out from a recipient's frames."""

from __future__ import annotations

import numpy as np
import torch

from clasp_cli.data.dataset import Split
from clasp_cli.eval.angle import detect_angles, error_report
from clasp_cli.eval.latent import to_tensor
from clasp_cli.model.clasp import CLASP


@torch.no_grad()
def transplant(model: CLASP, donor: np.ndarray, recipient: np.ndarray) -> np.ndarray:
    """Donor (B, T, S, S, 3) and recipient (B, K, S, S, 3) uint8 → (B, T-1, S, S, 3) uint8.

    z is the posterior mean of each consecutive donor pair; the rollout starts from the
    recipient's frames (the last one is the starting state) and never sees a donor frame.
    """
    device = next(model.parameters()).device
    z = model.posterior_means(to_tensor(donor, device))
    out = model.generate(to_tensor(recipient, device), z)
    return (out.movedim(-3, -1).clamp(0, 1) * 255 + 0.5).byte().cpu().numpy()


def transplant_eval(
    model: CLASP,
    split: Split,
    n: int = 100,
    steps: int = 10,
    seed: int = 0,
    method: str | None = None,
    donor_split: Split | None = None,
) -> dict:
    """Mean absolute angle error of transplants between different sequences of `split` (or from
    donors of `donor_split`, e.g. the training arms, onto recipients of `split`).

    Target angle of output frame t: the recipient's true start angle plus the donor's true
    rotations up to t; the output's angle is read by the angle detector (`method`, default the
    split's own).
    """
    src = split if donor_split is None else donor_split
    steps = min(steps, split.frames.shape[1] - 1, src.frames.shape[1] - 1)
    rng = np.random.default_rng(seed)
    donors = rng.integers(0, len(src), n)
    # a recipient is never its own donor
    if donor_split is None:
        recipients = (donors + rng.integers(1, len(split), n)) % len(split)
    else:
        recipients = rng.integers(0, len(split), n)
    outs = []
    for lo in range(0, n, 50):
        d, r = donors[lo : lo + 50], recipients[lo : lo + 50]
        donor_frames = np.stack([src.frames[i, : steps + 1] for i in d])
        outs.append(transplant(model, donor_frames, np.stack([split.frames[i, :1] for i in r])))
    out = np.concatenate(outs)
    lengths = np.repeat(split.arm_length_px()[recipients], steps)
    detected = detect_angles(out.reshape(-1, *out.shape[2:]), method or split.detector, lengths).reshape(n, steps)
    target = split.angles[recipients, :1] + np.cumsum(src.actions[donors, :steps], axis=1)
    return error_report(detected, target)

"""Where a colour is in a frame: the weighted centroid of a per-pixel map, the detectors' common step."""

from __future__ import annotations

import numpy as np


def centroid(weights: np.ndarray, min_mass: float, window: float | None) -> np.ndarray:
    """(N, 2) weighted centroids of (N, H, W) maps; within `window` px of the heaviest pixel's
    neighbourhood when given (a blurred prediction's faint ghosts do not pull it); NaN below min_mass."""
    n, h, w = weights.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
    out = np.full((n, 2), np.nan)
    for i, m in enumerate(weights.astype(np.float64)):
        if window is not None:
            box = box3(m)
            cy, cx = np.unravel_index(int(np.argmax(box)), box.shape)
            m = m * (((ys - cy - 0.5) ** 2 + (xs - cx - 0.5) ** 2) <= window**2)
        mass = m.sum()
        if mass >= min_mass:
            out[i] = (m * xs).sum() / mass, (m * ys).sum() / mass
    return out


def box3(m: np.ndarray) -> np.ndarray:
    p = np.pad(m, 1)
    return sum(p[dy : dy + m.shape[0], dx : dx + m.shape[1]] for dy in range(3) for dx in range(3))

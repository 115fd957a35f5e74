"""A ruler for DeepMind Control's reacher: the two joint angles read from a frame, true or predicted,
and the fingertip they put on the arena (forward kinematics), by fitting the arm's two links to
the pixels of its colour.

The arm is a yellow two-link capsule from the arena's centre (its fingertip orange), seen from the
fixed camera straight above: a link of 0.12 m is 12.5 px of a 64-px frame, 2 px wide. Each pixel's
"armness" comes from its colour (green well above blue: the arm and fingertip, not the floor, the
pink target or the cyan root; a point under the target counts as unknown); the fit is the pair of
angles whose links cover the most of it, on a 4° grid over a blurred map, then refined in 0.5°
and 0.1° steps on the sharp one. Positions are
(x, y) px with pixel i covering [i, i + 1), as perceive/pusht.py has them.
"""

from __future__ import annotations

import functools

import numpy as np

from clasp_cli.sim.dmc import (
    ARM_LENGTH,
    HAND_LENGTH,
    WRIST_LIMIT,
    fingertip,
    px_per_m,
)

# A frame whose best fit covers less than this mean armness along the links shows no arm (a frame
# without one: below 0.02). The target is drawn over the arm where they meet, and the dataset's
# video codec pales a 2-px link: a true frame with most of the arm under the target covers less,
# and gives no reading rather than a guess (1% of the test frames).
MIN_COVER = 0.1
# The arm is about 1% of a frame; a frame with more than this share of arm-coloured pixels (noise,
# a yellow scene) is not the reacher's.
MAX_ARM_SHARE = 0.08
HIDDEN = 0.5  # what a sample point under the target scores: unknown, between floor (0) and arm (1)
_COARSE, _FINE = np.radians(4.0), (np.radians(0.5), np.radians(0.1))
_ALONG = 12  # sample points a link


def to_px(xy: np.ndarray, size: int) -> np.ndarray:
    """Points on the arena's plane (..., 2) m → (x, y) px of a frame (y down, as the camera sees it)."""
    xy = np.asarray(xy, np.float64)
    k = px_per_m(size)
    return np.stack([size / 2 + k * xy[..., 0], size / 2 - k * xy[..., 1]], -1)


def armness(frames: np.ndarray) -> np.ndarray:
    """Per pixel of (N, S, S, 3) uint8 frames, how much of the arm it holds, 0..1: green over blue
    (87 for the arm, 77 its tip; ≤ 0 for the floor, the target and the root), 1 from 60."""
    f = frames.astype(np.float32)
    return np.clip((f[..., 1] - f[..., 2] - 10.0) / 50.0, 0.0, 1.0)


def targetness(frames: np.ndarray) -> np.ndarray:
    """Per pixel, how much of the target's pink it holds, 0..1: red well over green and blue, and
    those two about equal (the fingertip's orange has green far over blue)."""
    f = frames.astype(np.float32)
    red = f[..., 0] - np.maximum(f[..., 1], f[..., 2])
    return np.clip((red - 40.0) / 40.0, 0.0, 1.0) * np.clip(1.0 - np.abs(f[..., 1] - f[..., 2]) / 30.0, 0.0, 1.0)


def bilinear(m: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """m (S, S) at points (x, y) px (pixel centres at i + 0.5); 0 outside the frame."""
    s = m.shape[0]
    u, v = x - 0.5, y - 0.5
    x0, y0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fx, fy = u - x0, v - y0
    p = np.pad(m, 1)
    x0, y0 = np.clip(x0 + 1, 0, s), np.clip(y0 + 1, 0, s)
    return (
        p[y0, x0] * (1 - fx) * (1 - fy)
        + p[y0, x0 + 1] * fx * (1 - fy)
        + p[y0 + 1, x0] * (1 - fx) * fy
        + p[y0 + 1, x0 + 1] * fx * fy
    )


def _links(q1: np.ndarray, q2: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample points (..., 2·_ALONG) px along both links for angle arrays of one shape."""
    t = (np.arange(_ALONG) + 0.5) / _ALONG
    a = q1[..., None]
    b = a + q2[..., None]
    ex, ey = ARM_LENGTH * np.cos(a), ARM_LENGTH * np.sin(a)
    x = np.concatenate([ARM_LENGTH * t * np.cos(a), ex + HAND_LENGTH * t * np.cos(b)], -1)
    y = np.concatenate([ARM_LENGTH * t * np.sin(a), ey + HAND_LENGTH * t * np.sin(b)], -1)
    p = to_px(np.stack([x, y], -1), size)
    return p[..., 0], p[..., 1]


def _cover(m: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    x, y = _links(q1, q2, m.shape[0])
    return bilinear(m, x, y).mean(-1)


def blur(m: np.ndarray) -> np.ndarray:
    p = np.pad(m, 1)
    k = (1.0, 2.0, 1.0)
    rows = sum(w * p[:, i : i + m.shape[1]] for i, w in enumerate(k)) / 4
    return sum(w * rows[i : i + m.shape[0]] for i, w in enumerate(k)) / 4


@functools.cache
def _coarse_grid(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coarse search's angle pairs (C,) and (C,), and the pixel each of their links' sample
    points falls in (C, 2·_ALONG), as indices into a frame padded by one pixel of zeros (outside)."""
    q1, q2 = (g.ravel() for g in np.meshgrid(np.arange(-np.pi, np.pi, _COARSE),
              np.arange(-WRIST_LIMIT, WRIST_LIMIT + 1e-9, _COARSE), indexing="ij"))  # fmt: skip
    x, y = _links(q1, q2, size)
    col, row = (np.clip(np.floor(v).astype(int) + 1, 0, size + 1) for v in (x, y))
    return q1, q2, row * (size + 2) + col


def read_joints(frames: np.ndarray) -> np.ndarray:
    """The joint angles (N, 2) rad (shoulder in [-π, π), wrist within its limits) that (N, S, S, 3)
    uint8 frames show; NaN where a frame shows no arm, or more arm colour than an arm."""
    frames = np.asarray(frames)
    q1g, q2g, index = _coarse_grid(frames.shape[1])
    out = np.full((len(frames), 2), np.nan)
    for i, (m, hidden) in enumerate(zip(armness(frames), targetness(frames), strict=True)):
        if (m > 0.5).mean() > MAX_ARM_SHARE:
            continue
        arm = m
        # The target is drawn over the arm: a link under it is neither seen nor ruled out.
        m = np.maximum(m, HIDDEN * hidden)
        j = int(np.argmax(np.pad(blur(m), 1).ravel()[index].mean(-1)))  # nearest pixel: the map is blurred
        best = np.array([q1g[j], q2g[j]])
        span = _COARSE
        for step in _FINE:
            d = np.arange(-span, span + 1e-9, step)
            a, b = np.meshgrid(best[0] + d, np.clip(best[1] + d, -WRIST_LIMIT, WRIST_LIMIT), indexing="ij")
            c = _cover(m, a, b)
            j = np.unravel_index(int(np.argmax(c)), c.shape)
            best, span = np.array([a[j], b[j]]), step
        if _cover(arm, np.array([best[0]]), np.array([best[1]]))[0] >= MIN_COVER:  # the arm seen, not guessed
            out[i] = (best[0] + np.pi) % (2 * np.pi) - np.pi, best[1]
    return out


def read_fingertip(frames: np.ndarray) -> np.ndarray:
    """The fingertip (N, 2) px that frames show (from the joints read); NaN where no arm."""
    return to_px(fingertip(read_joints(frames)), frames.shape[1])

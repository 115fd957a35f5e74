"""What PushT frames show, read from their colours: the agent's position (a RoyalBlue disc) and the
T block's (LightSlateGray), to sub-pixel, in any frame the env or a model draws.

Positions are (x, y) in the frame's pixels with pixel i covering [i, i + 1), so that the env's
512-px world maps to a frame of S px by × S / 512 (`to_world` undoes it). A frame with too little of
a colour (an agent drawn off the frame, a prediction that lost it) gives NaN, never a guess.
"""

from __future__ import annotations

import numpy as np

from clasp_cli.sim.pusht import AGENT_RADIUS, BLOCK_AREA, BLOCK_CENTROID_LOCAL, BLOCK_RGB, WORLD_PX

_BLOCK_RGB = np.array(BLOCK_RGB)


def agent_colour(frames: np.ndarray) -> np.ndarray:
    """Per pixel, how much of the agent's colour it holds, 0..1, from blue over the larger of red
    and green: 120–130 for the agent (outline, fill), about 20 for the T's greys, ≤ 0 for white, the
    goal zone and the walls; a pixel half agent, half anything else is ≥ 60, and so is the darker,
    washed-out blue a blurred prediction draws."""
    f = frames.astype(np.float32)
    excess = f[..., 2] - np.maximum(f[..., 0], f[..., 1])
    return np.clip((excess - 25.0) / 80.0, 0.0, 1.0)


def _gray(frames: np.ndarray) -> np.ndarray:
    """Per pixel, how much of the block's colours it holds, 0..1 (1 within 12 of one, 0 beyond 45)."""
    f = frames.astype(np.float32)[..., None, :]
    d = np.linalg.norm(f - _BLOCK_RGB, axis=-1).min(-1)
    return np.clip((45.0 - d) / 33.0, 0.0, 1.0) * (agent_colour(frames) < 0.5)


def _centroid(weights: np.ndarray, min_mass: float, window: float | None) -> np.ndarray:
    """(N, 2) weighted centroids of (N, H, W) maps; within `window` px of the heaviest pixel's
    neighbourhood when given (a blurred prediction's faint ghosts do not pull it); NaN below min_mass."""
    n, h, w = weights.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
    out = np.full((n, 2), np.nan)
    for i, m in enumerate(weights.astype(np.float64)):
        if window is not None:
            box = _box3(m)
            cy, cx = np.unravel_index(int(np.argmax(box)), box.shape)
            m = m * (((ys - cy - 0.5) ** 2 + (xs - cx - 0.5) ** 2) <= window**2)
        mass = m.sum()
        if mass >= min_mass:
            out[i] = (m * xs).sum() / mass, (m * ys).sum() / mass
    return out


def _box3(m: np.ndarray) -> np.ndarray:
    p = np.pad(m, 1)
    return sum(p[dy : dy + m.shape[0], dx : dx + m.shape[1]] for dy in range(3) for dx in range(3))


def detect_agent(frames: np.ndarray) -> np.ndarray:
    """The agent's centre, (N, 2) px, in (N, S, S, 3) uint8 frames; NaN where less than a third
    of its disc shows, or where the frame holds more blue than four discs (not a PushT frame: the
    reacher's blue floor, say)."""
    size = frames.shape[1]
    r = AGENT_RADIUS * size / WORLD_PX
    blue = agent_colour(frames)
    found = _centroid(blue, min_mass=np.pi * r * r / 3, window=2 * r + 1)
    found[blue.sum((1, 2)) > 4 * np.pi * r * r] = np.nan
    return found


def detect_block(frames: np.ndarray) -> np.ndarray:
    """The T's area centroid, (N, 2) px; NaN where less than half of it shows."""
    size = frames.shape[1]
    return _centroid(_gray(frames), min_mass=0.5 * BLOCK_AREA * (size / WORLD_PX) ** 2, window=None)


def block_centroid(block_pose: np.ndarray) -> np.ndarray:
    """The T's area centroid in the env's units from its recorded pose (N, 3: x, y, angle)."""
    x, y, a = block_pose[:, 0], block_pose[:, 1], block_pose[:, 2]
    lx, ly = BLOCK_CENTROID_LOCAL
    return np.stack([x + lx * np.cos(a) - ly * np.sin(a), y + lx * np.sin(a) + ly * np.cos(a)], axis=1)


def to_px(world: np.ndarray, size: int) -> np.ndarray:
    """Env positions (512-px world) in a frame of `size` px."""
    return np.asarray(world, np.float64) * size / WORLD_PX


def to_world(px: np.ndarray, size: int) -> np.ndarray:
    """Frame positions in the env's 512-px units."""
    return np.asarray(px, np.float64) * WORLD_PX / size


def _tee_mask(size: int, centroid: np.ndarray, angle: float) -> np.ndarray:
    """The T drawn (1 inside, 0 out) at a frame size with its area centroid at `centroid` px."""
    import cv2

    k = size / WORLD_PX
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    mask = np.zeros((size, size), np.uint8)
    shift = 4  # sub-pixel vertices: cv2 takes fixed-point coordinates with this many fraction bits
    for x0, y0, x1, y1 in ((-60, 0, 60, 30), (-15, 30, 15, 120)):
        local = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64) - BLOCK_CENTROID_LOCAL
        pts = (local @ rot.T) * k + centroid - 0.5
        cv2.fillPoly(mask, [np.round(pts * (1 << shift)).astype(np.int32)], 1, cv2.LINE_8, shift)
    return mask.astype(np.float32)


def estimate_block_pose(frame: np.ndarray) -> np.ndarray | None:
    """The T's pose (x, y, angle; the env's units and its body origin, as `observation.environment_state`)
    seen in one frame: its colour's centroid, and the angle whose drawn T overlaps it best (a
    search in 2° then 0.25° steps). None where the T is not seen."""
    size = frame.shape[0]
    w = _gray(frame[None])[0]
    centroid = detect_block(frame[None])[0]
    if not np.isfinite(centroid).all():
        return None

    def best(angles: np.ndarray) -> float:
        scores = [
            float((_tee_mask(size, centroid, a) * w).sum() / (_tee_mask(size, centroid, a) + w).sum()) for a in angles
        ]
        return float(angles[int(np.argmax(scores))])

    coarse = best(np.radians(np.arange(0, 360, 2.0)))
    angle = best(coarse + np.radians(np.arange(-2, 2.25, 0.25)))
    c, s = np.cos(angle), np.sin(angle)
    lx, ly = BLOCK_CENTROID_LOCAL
    origin = to_world(centroid, size) - np.array([c * lx - s * ly, s * lx + c * ly])
    return np.array([*origin, (angle + np.pi) % (2 * np.pi) - np.pi])

"""A ruler for DeepMind Control's finger-turn_easy: the finger's two joint angles and the spinner's
axis read from a frame, true or predicted, from the pixels of their colour.

Camera 0 looks at the x–z plane the bodies move in from 1 m in front, tilted down (finger.xml).
The finger's links and the spinner's caps have one colour (tan; the fingertip orange). Each
pixel's "bodiness" comes from it: green well above blue and red above green, which the black
background, the blue floor and decorations and the pink target are not. The finger is the pair
of angles whose two links cover the most of it, less what lies just beside them, on a 4° grid over
a blurred map, refined in 0.5° and 0.1° steps on the sharp one. The spinner is the long axis of
the rest of that colour around its hinge (the second moments on the plane, each pixel taken back
to it through the camera). Its two caps make a bar that a half turn leaves as it was, and its tip,
a pink sphere 1.4 px across at one end, does not survive the dataset's video codec: the spinner's
angle is read modulo a half turn. Positions are (x, y) px with pixel i covering [i, i + 1), as the
reacher's ruler has them.
"""

from __future__ import annotations

import functools

import numpy as np

from clasp_cli.perceive.dmc import bilinear, blur

# finger.xml, in m on the x–z plane: the proximal joint, the distal joint's distance from it, how
# far each link's capsule reaches, the fingertip's centre on the distal link; the spinner's hinge.
PROXIMAL = np.array([-0.2, 0.4])
DISTAL_AT, PROXIMAL_REACH, DISTAL_REACH, FINGERTIP_AT = 0.18, 0.17, 0.16, 0.1455
HINGE = np.array([0.2, 0.4])
TIP_AT = 0.13  # the spinner's tip, from its hinge
JOINT_LIMIT = np.radians(110.0)
# camera 0: its place (m), its image axes (xyaxes "1 0 0 0 1 2"; it looks along the third's
# opposite), its vertical field of view
CAMERA_POS = np.array([0.0, -1.0, 0.8])
_Y = np.array([0.0, 1.0, 2.0]) / np.sqrt(5.0)
CAMERA_AXES = np.stack([np.array([1.0, 0.0, 0.0]), _Y, np.cross([1.0, 0.0, 0.0], _Y)])
CAMERA_FOVY_DEG = 45.0

# A finger fit scores the mean bodiness along its links less that along lines just beside them: a
# link is 4 px wide, and on its axis alone a fit could slide within it. The lines lie this far
# beyond the links' surface (their capsules' radius, .03), about 1.4 px.
MARGIN = 0.02
LINK_SIDE = 0.03 + MARGIN
# A finger fit scoring less than this shows no finger: an empty frame scores 0, a true frame ~0.9.
MIN_COVER = 0.3
HIDDEN = 0.5  # what a sample point under the pink target scores: unknown, between 0 and 1
# The spinner: the bodiness within this of its hinge (its bar reaches .14), farther than this
# from the finger's links (their radius and a margin).
SPINNER_REACH, CLEAR_OF_FINGER = 0.15, 0.05
# Its bar covers 0.26 × 0.12 m (about 150 px of a 64-px frame); less than this share of it shows
# no spinner, and a patch rounder than this ratio of its second moments has no axis (the bar's:
# about 4.7).
MIN_SPINNER_SHARE, MIN_ELONGATION = 0.3, 1.5
SPINNER_AREA = 0.26 * 0.12
# The finger and the spinner are about 6% of a frame; more than this share of their colour (noise,
# a tan scene) is not this world.
MAX_BODY_SHARE = 0.25
_COARSE, _FINE = np.radians(4.0), (np.radians(0.5), np.radians(0.1))
_ALONG = 12  # sample points a link


def to_px(xz: np.ndarray, size: int) -> np.ndarray:
    """Points on the bodies' plane (..., 2: x, z) m → (x, y) px of a `size`-px frame from camera 0
    (a pinhole: the camera's own projection, as MuJoCo renders it)."""
    xz = np.asarray(xz, np.float64)
    world = np.stack([xz[..., 0], np.zeros_like(xz[..., 0]), xz[..., 1]], -1) - CAMERA_POS
    cx, cy, cz = np.moveaxis(world @ CAMERA_AXES.T, -1, 0)
    f = (size / 2) / np.tan(np.radians(CAMERA_FOVY_DEG) / 2)
    return np.stack([size / 2 + f * cx / -cz, size / 2 - f * cy / -cz], -1)


@functools.cache
def _plane(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel's centre lies on the bodies' plane, (S, S, 2: x, z) m (the camera's ray
    through it, met with the plane), and the plane's area each pixel covers, (S, S) m²."""
    f = (size / 2) / np.tan(np.radians(CAMERA_FOVY_DEG) / 2)

    def meet(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
        ray = ((xx - size / 2) / f)[..., None] * CAMERA_AXES[0] - ((yy - size / 2) / f)[..., None] * CAMERA_AXES[1]
        ray = ray - CAMERA_AXES[2]
        return (CAMERA_POS + (-CAMERA_POS[1] / ray[..., 1])[..., None] * ray)[..., [0, 2]]

    yy, xx = np.mgrid[:size, :size] + 0.5
    corners = [meet(yy + dy, xx + dx) for dy, dx in ((-0.5, -0.5), (-0.5, 0.5), (0.5, -0.5))]
    a, b = corners[1] - corners[0], corners[2] - corners[0]
    area = np.abs(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])  # the 2-D cross product
    return meet(yy, xx), area


def finger_points(q: np.ndarray) -> dict[str, np.ndarray]:
    """Forward kinematics: the finger's joint angles (..., 2) rad → the distal joint, the
    fingertip's centre and the end of the distal link (..., 2: x, z) m."""
    q = np.asarray(q, np.float64)
    a, b = q[..., 0], q[..., 0] + q[..., 1]
    distal = PROXIMAL + DISTAL_AT * np.stack([np.cos(a), np.sin(a)], -1)
    along = np.stack([np.cos(b), np.sin(b)], -1)
    return {"distal": distal, "fingertip": distal + FINGERTIP_AT * along, "end": distal + DISTAL_REACH * along}


def spinner_tip(angle: np.ndarray) -> np.ndarray:
    """The spinner's tip (..., 2: x, z) m at its hinge angle (...) rad."""
    a = np.asarray(angle, np.float64)
    return HINGE + TIP_AT * np.stack([-np.sin(a), np.cos(a)], -1)


def half_turn_error(read: np.ndarray, true: np.ndarray) -> np.ndarray:
    """|read − true| of spinner angles modulo a half turn, rad in [0, π/2]."""
    return np.abs((np.asarray(read) - np.asarray(true) + np.pi / 2) % np.pi - np.pi / 2)


def bodiness(frames: np.ndarray) -> np.ndarray:
    """Per pixel of (N, S, S, 3) uint8 frames, how much of the finger or spinner it holds, 0..1:
    green over blue (the tan ~55, the fingertip's orange ~65; the pink target, the floor and the
    decorations ≤ 0) while red is above green (not the blue floor), 1 from 45."""
    f = frames.astype(np.float32)
    return np.clip((f[..., 1] - f[..., 2] - 10.0) / 35.0, 0.0, 1.0) * (f[..., 0] > f[..., 1])


def pinkness(frames: np.ndarray) -> np.ndarray:
    """Per pixel, how much of the target's pink it holds, 0..1: red well over green and blue, and
    those two about equal."""
    f = frames.astype(np.float32)
    red = f[..., 0] - np.maximum(f[..., 1], f[..., 2])
    return np.clip((red - 40.0) / 40.0, 0.0, 1.0) * np.clip(1.0 - np.abs(f[..., 1] - f[..., 2]) / 30.0, 0.0, 1.0)


def _links(q1: np.ndarray, q2: np.ndarray, size: int, side: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Sample points (..., 2·_ALONG) px along both links for angle arrays of one shape, or along
    lines `side` m beside them (to the links' left; negative: their right)."""
    t = (np.arange(_ALONG) + 0.5) / _ALONG
    a, b = q1[..., None], q1[..., None] + q2[..., None]
    ex, ez = PROXIMAL[0] + DISTAL_AT * np.cos(a), PROXIMAL[1] + DISTAL_AT * np.sin(a)
    x = np.concatenate([PROXIMAL[0] + PROXIMAL_REACH * t * np.cos(a) - side * np.sin(a),
                        ex + DISTAL_REACH * t * np.cos(b) - side * np.sin(b)], -1)  # fmt: skip
    z = np.concatenate([PROXIMAL[1] + PROXIMAL_REACH * t * np.sin(a) + side * np.cos(a),
                        ez + DISTAL_REACH * t * np.sin(b) + side * np.cos(b)], -1)  # fmt: skip
    p = to_px(np.stack([x, z], -1), size)
    return p[..., 0], p[..., 1]


@functools.cache
def _coarse_grid(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The finger's coarse search: its angle pairs (C,), (C,) and the pixel each sample point falls
    in (3, C, 2·_ALONG: on the links, then beside them left and right), as indices into a frame
    padded by one pixel of zeros."""
    q1, q2 = (
        g.ravel() for g in np.meshgrid(*[np.arange(-JOINT_LIMIT, JOINT_LIMIT + 1e-9, _COARSE)] * 2, indexing="ij")
    )

    def index(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        col, row = (np.clip(np.floor(v).astype(int) + 1, 0, size + 1) for v in (x, y))
        return row * (size + 2) + col

    return q1, q2, np.stack([index(*_links(q1, q2, size, d)) for d in (0.0, LINK_SIDE, -LINK_SIDE)])


def _score(on: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """What a finger fit scores from the bodiness at its sample points: on its links, less beside them."""
    return on.mean(-1) - 0.5 * (left.mean(-1) + right.mean(-1))


def _cover(m: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return _score(*(bilinear(m, *_links(q1, q2, m.shape[0], d)) for d in (0.0, LINK_SIDE, -LINK_SIDE)))


def _fit_finger(m: np.ndarray) -> np.ndarray:
    """The finger's angles (2,) whose links best cover the bodiness map m: coarse, then refined."""
    q1g, q2g, index = _coarse_grid(m.shape[0])
    j = int(np.argmax(_score(*np.pad(blur(m), 1).ravel()[index])))  # nearest pixel: the map is blurred
    best, span = np.array([q1g[j], q2g[j]]), _COARSE
    for step in _FINE:
        d = np.arange(-span, span + 1e-9, step)
        a, b = (np.clip(g, -JOINT_LIMIT, JOINT_LIMIT) for g in np.meshgrid(best[0] + d, best[1] + d, indexing="ij"))
        c = _cover(m, a, b)
        j = np.unravel_index(int(np.argmax(c)), c.shape)
        best, span = np.array([a[j], b[j]]), step
    return best


def _distance_to(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The distance of points (..., 2) from the segment a–b."""
    ab = b - a
    t = np.clip(((points - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[..., None] * ab), axis=-1)


def _spinner_axis(body: np.ndarray, finger: np.ndarray) -> float:
    """The spinner's angle modulo a half turn, in [-π/2, π/2), from the bodiness `body` (S, S)
    around its hinge and clear of the finger at `finger` (2,; NaN: no finger); NaN where too little
    of it shows, or no long axis."""
    plane, area = _plane(body.shape[0])
    rel = plane - HINGE
    w = body * area * (np.linalg.norm(rel, axis=-1) < SPINNER_REACH)
    if np.isfinite(finger).all():
        at = finger_points(finger)
        clear = np.minimum(_distance_to(plane, PROXIMAL, at["distal"]), _distance_to(plane, at["distal"], at["end"]))
        w = w * (clear > CLEAR_OF_FINGER)
    if w.sum() < MIN_SPINNER_SHARE * SPINNER_AREA:
        return float("nan")
    values, vectors = np.linalg.eigh(np.einsum("ij,ijk,ijl->kl", w, rel, rel))
    if values[1] < MIN_ELONGATION * values[0]:
        return float("nan")
    along = vectors[:, 1]  # the tip's direction at angle a is (−sin a, cos a), up to a half turn
    return float((np.arctan2(-along[0], along[1]) + np.pi / 2) % np.pi - np.pi / 2)


def read_state(frames: np.ndarray) -> np.ndarray:
    """The angles (N, 3) rad that (N, S, S, 3) uint8 frames show: the finger's proximal and distal
    joints (within their limits) and the spinner's hinge modulo a half turn, in [-π/2, π/2) (compare
    with `half_turn_error`); NaN for a body a frame does not show, and for both where it holds more
    of their colour than they do."""
    frames = np.asarray(frames)
    out = np.full((len(frames), 3), np.nan)
    for i, (body, pink) in enumerate(zip(bodiness(frames), pinkness(frames), strict=True)):
        if (body > 0.5).mean() > MAX_BODY_SHARE:
            continue
        q = _fit_finger(np.maximum(body, HIDDEN * pink))  # under the target: neither seen nor ruled out
        if _cover(body, q[:1], q[1:])[0] >= MIN_COVER:  # the finger seen, not guessed
            out[i, :2] = q
        out[i, 2] = _spinner_axis(body, out[i, :2])
    return out

"""DeepMind Control, a second world clasp did not draw: dm_control's `reacher-easy` and
`finger-turn_easy` (MuJoCo), rendered headless from each task's fixed camera, and a random
exploration policy that makes training video.

reacher-easy: a two-link arm seen from above turns at the shoulder (unbounded) and the wrist
(±160°), driven by two torques in [-1, 1]. finger-turn_easy: a two-link finger seen from the side
(±110° at each joint, two torques) turns a free spinner, whose tip is to reach a target on its
circle. Each frame holds one action for `repeat` control steps (20 ms each), so that a frame's
motion is visible (docs/dmc.md: 0.5 px a frame at repeat 1 is too little to pay for a latent).
What CLASP grounds is that action: the torque pair, as PlaNet and Dreamer see these worlds.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
import sys
from dataclasses import dataclass

import numpy as np

from clasp_cli.errors import ClaspError


@dataclass(frozen=True)
class DMCTask:
    """What gen-data records of a suite task: its names, its state's and action's parts, where its
    target is, and the points whose motion a frame it reports (body parts as MuJoCo names them)."""

    domain: str
    name: str
    text: str  # the LeRobot task text
    state: tuple[str, ...]  # the joint angles (rad), then their velocities (rad/s)
    action: tuple[str, ...]
    target: tuple[str, str, tuple[int, ...]]  # a geom or site, and the world axes its place is given in
    points: tuple[tuple[str, str, str], ...]  # (what gen-data calls it, geom or site, MuJoCo's name)
    repeat: int  # the default action repeat (docs/dmc.md)


TASKS = {
    "reacher-easy": DMCTask(
        "reacher", "easy", "Move the fingertip into the target.",
        ("shoulder", "wrist", "shoulder_velocity", "wrist_velocity"), ("shoulder_torque", "wrist_torque"),
        ("geom", "target", (0, 1)), (("fingertip", "geom", "finger"),), 5,
    ),
    "finger-turn_easy": DMCTask(
        "finger", "turn_easy", "Turn the spinner until its tip reaches the target.",
        ("proximal", "distal", "hinge", "proximal_velocity", "distal_velocity", "hinge_velocity"),
        ("proximal_torque", "distal_torque"),
        ("site", "target", (0, 2)), (("fingertip", "geom", "fingertip"), ("spinner_tip", "site", "tip")), 2,
    ),
}  # fmt: skip
CAMERA = 0  # the fixed camera above the arena, as pixel-based control uses it
CAMERA_HEIGHT = 0.75  # m above the arena, looking straight down (reacher.xml)
CAMERA_FOVY_DEG = 45.0
# MuJoCo's headless backends, tried in this order where MUJOCO_GL is not set: EGL (Mesa's llvmpipe
# needs no display), then OSMesa.
GL_BACKENDS = ("egl", "osmesa")
NEEDS_DMC = "DeepMind Control needs dm_control: pip install '.[dmc]' in clasp's folder"
GL_PACKAGES = "Debian: apt install libegl1 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa)"
# The default renderer's multisampling and shadows cost 8× the time of the rest (28 against 235
# frames/s at 64 px): off, with reflections and the skybox, which the top camera barely sees.
RENDER_FLAGS = {"skybox": False, "shadow": False, "reflection": False}

# The arm as the model defines it (reacher.xml): link lengths and the height of its plane, in m.
ARM_LENGTH = 0.12
HAND_LENGTH = 0.12  # wrist to the fingertip's centre
ARM_HEIGHT = 0.01
WRIST_LIMIT = np.radians(160.0)
CONTROL_SECONDS = 0.02  # one control step of the suite's reacher
# The reacher's control steps a frame holds its action for: 3.2 px of fingertip motion a 64-px
# frame, R² 0.81 of the joints' change from the action (benchmarks/dmc_motion.py), and 10 frames
# a second. Each task's own is DMCTask.repeat.
ACTION_REPEAT = TASKS["reacher-easy"].repeat


@functools.cache
def _backend_works(name: str) -> bool:
    """Whether MuJoCo renders with `name`, tried in a child process: a backend that fails to load
    leaves this one unable to try the next. Once a process (a child takes a second): every world
    made after the first would otherwise wait for it."""
    probe = "from dm_control import suite; suite.load('reacher', 'easy').physics.render(8, 8, camera_id=0)"
    env = {**os.environ, "MUJOCO_GL": name, "PYOPENGL_PLATFORM": name}
    try:
        done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def choose_gl() -> str:
    """The GL backend MuJoCo renders with: MUJOCO_GL where it is set, else the first of
    GL_BACKENDS that works; tried in a child process first (a backend that fails in this one leaves
    noise at exit), then set for this process before dm_control is imported."""
    if importlib.util.find_spec("dm_control") is None:
        raise ClaspError(NEEDS_DMC)
    given = os.environ.get("MUJOCO_GL")
    for name in [given] if given else GL_BACKENDS:
        if _backend_works(name):
            os.environ["MUJOCO_GL"] = name
            os.environ.setdefault("PYOPENGL_PLATFORM", name)
            return name
    tried = f"MUJOCO_GL={given}" if given else f"tried {', '.join(GL_BACKENDS)}"
    raise ClaspError(f"MuJoCo cannot render headless here ({tried}): {GL_PACKAGES}")


def _suite() -> object:
    try:
        from dm_control import suite
    except ImportError:
        raise ClaspError(NEEDS_DMC) from None
    except (RuntimeError, OSError, AttributeError) as e:  # a MUJOCO_GL that does not load
        gl = os.environ.get("MUJOCO_GL")
        raise ClaspError(
            f"MuJoCo cannot render with MUJOCO_GL={gl} ({str(e).splitlines()[0]}): {GL_PACKAGES}"
        ) from None
    return suite


class DMCWorld:
    """One task's environment, rendering (size, size) frames with the fast settings; a step holds
    its action for `repeat` control steps. `backend`: a GL backend the parent process found to
    work (a data worker's), None: chosen here."""

    def __init__(self, task: str, size: int, repeat: int | None = None, backend: str | None = None) -> None:
        if task not in TASKS:
            raise ClaspError(f"unknown DeepMind Control task {task!r}: choose {', '.join(TASKS)}")
        self.spec = TASKS[task]
        repeat = repeat or self.spec.repeat
        if backend:  # no second probe in a worker: its first render still checks the context
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
        self.backend = backend or choose_gl()  # before dm_control is imported: it picks its GL then
        suite = _suite()
        self.env = suite.load(self.spec.domain, self.spec.name, task_kwargs={"random": 0})
        self.physics = self.env.physics
        model = self.physics.model
        model.vis.quality.offsamples = 0
        model.vis.quality.shadowsize = 0
        model.light_castshadow[:] = 0
        model.mat_reflectance[:] = 0
        self.task, self.size, self.repeat = task, size, repeat
        self._projection: np.ndarray | None = None
        try:
            self.render()  # the GL context is made here: a backend that cannot render says so now
        except Exception as e:  # noqa: BLE001 (MuJoCo's GL errors have no common type)
            gl = os.environ.get("MUJOCO_GL")
            raise ClaspError(
                f"MuJoCo cannot render with MUJOCO_GL={gl} ({str(e).splitlines()[0]}): {GL_PACKAGES}"
            ) from None

    def reset(self, seed: int) -> np.ndarray:
        """The episode `seed` names (the target's place and the arm's start, as
        `suite.load(..., task_kwargs={'random': seed}).reset()` draws them); its first frame."""
        # What suite.load's task_kwargs={'random': seed} sets; one env (and its GL context) serves
        # every episode.
        self.env.task._random = np.random.RandomState(seed)
        self.env.reset()
        return self.render()

    @property
    def action_dim(self) -> int:
        return int(self.env.action_spec().shape[0])

    def step(self, action: np.ndarray) -> np.ndarray:
        """Hold `action` (the torques, clipped to [-1, 1]) for `repeat` control steps; the frame after."""
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        for _ in range(self.repeat):
            self.env.step(a)
        return self.render()

    def render(self) -> np.ndarray:
        return self.physics.render(self.size, self.size, camera_id=CAMERA, render_flag_overrides=RENDER_FLAGS)

    @property
    def state(self) -> np.ndarray:
        """Joint angles (rad; the shoulder's unwrapped) and velocities (rad/s)."""
        return np.concatenate([self.physics.data.qpos, self.physics.data.qvel]).astype(np.float64)

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Put the bodies at `state` (angles, velocities: `state()`'s layout; the target stays); the frame."""
        state = np.asarray(state, np.float64)
        nq = self.physics.model.nq
        with self.physics.reset_context():
            self.physics.data.qpos[:] = state[:nq]
            self.physics.data.qvel[:] = state[nq : nq + self.physics.model.nv]
        return self.render()

    def target(self) -> np.ndarray:
        """The target's centre on the plane the bodies move in (m)."""
        kind, name, axes = self.spec.target
        return np.asarray(getattr(self.physics.named.model, f"{kind}_pos")[name], np.float64)[list(axes)].copy()

    def points_px(self) -> np.ndarray:
        """Where the task's points (DMCTask.points) are in the frame, (n, 2) px (x right, y down): the
        world's places through the camera's own projection (fixed: the camera does not move)."""
        if self._projection is None:
            from dm_control.mujoco.engine import Camera

            self._projection = Camera(self.physics, self.size, self.size, CAMERA).matrix
        matrix = self._projection
        data = self.physics.named.data
        places = np.stack([getattr(data, f"{kind}_xpos")[name] for _, kind, name in self.spec.points])
        h = np.concatenate([places, np.ones((len(places), 1))], 1) @ matrix.T
        return h[:, :2] / h[:, 2:]

    def close(self) -> None:
        self.env.close()

    def __enter__(self) -> DMCWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def px_per_m(size: int) -> float:
    """Pixels a metre on the arm's plane in a frame of `size` px from the fixed camera: its focal
    length over the plane's depth below it."""
    return (size / 2) / np.tan(np.radians(CAMERA_FOVY_DEG) / 2) / (CAMERA_HEIGHT - ARM_HEIGHT)


def fingertip(angles: np.ndarray) -> np.ndarray:
    """Forward kinematics: joint angles (..., 2) rad → the fingertip on the plane (..., 2), m."""
    a = np.asarray(angles, np.float64)
    q1, q12 = a[..., 0], a[..., 0] + a[..., 1]
    x = ARM_LENGTH * np.cos(q1) + HAND_LENGTH * np.cos(q12)
    y = ARM_LENGTH * np.sin(q1) + HAND_LENGTH * np.sin(q12)
    return np.stack([x, y], -1)


def explore(world: DMCWorld, seed: int, length: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One episode of `length` frames under uniform random torques, each held for `world.repeat`
    control steps: frames (T, S, S, 3), the state (T, angles and velocities) and the action each
    frame applies (T, action_dim; the last one drawn but not applied, as a recording stops); and
    where the task's points are in each frame, (T, n, 2) px."""
    rng = np.random.default_rng(seed)
    frames, states, actions, points = [world.reset(seed)], [world.state], [], [world.points_px()]
    for t in range(length):
        a = rng.uniform(-1.0, 1.0, world.action_dim)
        actions.append(a)
        if t < length - 1:
            frames.append(world.step(a))
            states.append(world.state)
            points.append(world.points_px())
    episode = {
        "frames": np.stack(frames).astype(np.uint8),
        "observation.state": np.stack(states).astype(np.float32),
        "action": np.stack(actions).astype(np.float32),
    }
    return episode, np.stack(points)

"""PushT, a world clasp did not draw: gym-pusht's `PushT-v0` (pymunk physics, pygame drawing), and
an exploration policy that makes training video in it.

The agent (a disc) is commanded by target positions, as in LeRobot's `pusht` data; the policy moves
the target 0.3–1 × STEP_PX from the agent each frame (in the env's 512-px units), in phases of a
few frames: mostly toward the T block and on through it, so that it often pushes it, otherwise in
a random direction; every move is turned by a random angle.
What CLASP grounds is the agent's displacement per frame (BAIR's convention: the change of the
end effector's position).
"""

from __future__ import annotations

import functools

import numpy as np

from clasp_cli.errors import ClaspError
from clasp_cli.media import letterbox

ENV_ID = "gym_pusht/PushT-v0"
WORLD_PX = 512.0  # the env's units: positions in [0, 512]
# The largest commanded move per frame: 128 of the env's px, 16 px of a 64-px frame. The agent's PD
# control lags behind it: it moves about 27 env px a frame on average (3.3 px at 64 px, about its
# own diameter), 51 at most. At 48 env px it moved 1.3 px at 64 px: too little for a video model to
# pay for a latent that says where (docs/experiments.md).
STEP_PX = 128.0
IMAGE_PX = 96  # frames as LeRobot's pusht data has them
PUSH_PROBABILITY = 0.7  # of a new phase aiming at the block rather than wandering
PHASE_STEPS = (3, 9)  # how long a phase lasts, in frames
# Each frame's move turns by a random angle of this spread (rad) and has a random length: what
# the agent does next is not foretold by what it did, as a random policy's actions are not.
JITTER_RAD = 0.6
# How gym-pusht draws its world, in the env's units (what the detectors look for):
AGENT_RADIUS = 15.0  # the agent's disc (gym-pusht's add_circle)
BLOCK_AREA = 120.0 * 30 + 30 * 90  # the T's two bars, squared units
# The T's area centroid in its body frame (body origin at the top bar's edge): a mask's centroid
# is there, not at the body position that `observation.environment_state` records.
BLOCK_CENTROID_LOCAL = (0.0, (3600 * 15 + 2700 * 75) / BLOCK_AREA)
BLOCK_RGB = ((143.0, 163.0, 184.0), (119.0, 136.0, 153.0))  # the T's fill and its outline


def make_env(size: int) -> object:
    """PushT-v0 rendering (size, size) frames; a clear error where gym-pusht is not installed."""
    try:
        import gym_pusht  # noqa: F401  (registers the env)
        import gymnasium as gym
    except ImportError:
        raise ClaspError("PushT needs gym-pusht: pip install '.[pusht]' in clasp's folder") from None
    return gym.make(ENV_ID, obs_type="pixels_agent_pos", render_mode="rgb_array", observation_width=size,
                    observation_height=size)  # fmt: skip


# lerobot's name for the state of what the agent acts on: here the T's pose (x, y, angle).
ENV_STATE = "observation.environment_state"


def explore(env: object, seed: int, length: int) -> dict[str, np.ndarray]:
    """One episode of `length` frames: frames (T, S, S, 3), the agent's position (T, 2), the commanded
    target (T, 2), the block's pose (T, 3: x, y, angle in rad; the env's units, lerobot's
    `observation.environment_state`), and what each step earned: reward, done, success (T,)."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    frames, agent, target, block, reward, done, success = [], [], [], [], [], [], []
    phase, left, heading = "push", 0, rng.uniform(0, 2 * np.pi)
    for _ in range(length):
        pos = np.asarray(obs["agent_pos"], np.float64)
        pose = np.asarray(info["block_pose"], np.float64)
        if left <= 0:
            phase = "push" if rng.random() < PUSH_PROBABILITY else "wander"
            left, heading = int(rng.integers(*PHASE_STEPS)), rng.uniform(0, 2 * np.pi)
            aim = pose[:2] + rng.normal(0, 25, 2)  # a point on or near the block
        left -= 1
        direction = aim - pos if phase == "push" else np.array([np.cos(heading), np.sin(heading)])
        dist = float(np.linalg.norm(direction))
        if phase == "push" and dist < STEP_PX / 2:  # at the block: push on through it
            aim = aim + direction / max(dist, 1e-9) * STEP_PX
        angle = np.arctan2(direction[1], direction[0]) + rng.normal(0, JITTER_RAD)
        move = np.array([np.cos(angle), np.sin(angle)]) * STEP_PX * rng.uniform(0.3, 1.0)
        goal = np.clip(pos + move, 10, WORLD_PX - 10)
        frames.append(obs["pixels"])
        agent.append(pos)
        target.append(goal)
        block.append(pose)
        obs, r, terminated, _, info = env.step(goal)
        reward.append(r)
        done.append(terminated)
        success.append(bool(info.get("is_success", False)))
    return {
        "frames": np.stack(frames),
        "observation.state": np.stack(agent).astype(np.float32),
        "action": np.stack(target).astype(np.float32),
        ENV_STATE: np.stack(block).astype(np.float32),
        "next.reward": np.asarray(reward, np.float32),
        "next.done": np.asarray(done, np.bool_),
        "next.success": np.asarray(success, np.bool_),
    }


def block_moves(block_pose: np.ndarray, px: float = 0.5, rad: float = np.radians(0.5)) -> np.ndarray:
    """Per transition (T-1,): whether the block moved by more than `px` or turned more than `rad`."""
    d = np.diff(block_pose, axis=0)
    turn = np.abs((d[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    return (np.linalg.norm(d[:, :2], axis=1) > px) | (turn > rad)


class PushTWorld:
    """PushT as servoing drives it: frames at a model's size (rendered at `render_px`, the data's,
    then letterboxed as training saw them), and moves executed as displacements of the agent."""

    def __init__(self, size: int, render_px: int = IMAGE_PX) -> None:
        self.size, self.env = size, make_env(render_px)
        self._obs: dict = {}

    def reset(self, seed: int) -> None:
        """The env's own random start for `seed` (the agent and the T anywhere)."""
        self._obs, _ = self.env.reset(seed=seed)

    def reset_to(self, agent: np.ndarray, block_pose: np.ndarray) -> None:
        """Put the agent and the T (x, y, angle, as `observation.environment_state` records it) where given.
        gym-pusht sets the T's angle about its centre of gravity after its position, which moves
        its origin: the position asked for is corrected once by the difference."""
        want = np.asarray(block_pose, np.float64)
        ask = want.copy()
        for _ in range(2):
            self._obs, info = self.env.reset(options={"reset_to_state": [*agent, *ask]})
            ask[:2] += want[:2] - np.asarray(info["block_pose"], np.float64)[:2]

    @property
    def state(self) -> np.ndarray:
        """The agent's position, (2,) in the env's units."""
        return np.asarray(self._obs["agent_pos"], np.float64)

    def render(self) -> np.ndarray:
        """The current frame, (size, size, 3) uint8."""
        return letterbox(np.asarray(self._obs["pixels"]), self.size)

    def command(self, offset: np.ndarray) -> np.ndarray:
        """Command the agent to its position + `offset` (env units, kept inside the walls), as the
        training data's policy does; returns where it got to in one control step (its PD control
        lags behind the target)."""
        target = np.clip(self.state + np.asarray(offset, np.float64), 10, WORLD_PX - 10)
        self._obs, *_ = self.env.step(target)
        return self.state

    def step(self, move: np.ndarray) -> np.ndarray:
        """Move the agent by `move` (env units) in one control step: the displacement the models'
        moves are (`delta:observation.state`), not the target the env is commanded with. The target
        is the one from which the env's PD control, at the agent's velocity, moves it by `move` (a
        third of the way to it from rest); the T or a wall may stop it short. Returns where it got
        to."""
        gain, carry = self._response
        velocity = np.asarray(self.env.unwrapped.agent.velocity, np.float64)
        return self.command((np.asarray(move, np.float64) - carry * velocity) / gain)

    @functools.cached_property
    def _response(self) -> tuple[float, float]:
        """How far one control step moves the free agent: gain·(target − position) + carry·velocity.
        gym-pusht's agent is kinematic: each of its physics steps sets v += dt·(k_p·(target − p) −
        k_v·v), then p += dt·v, a linear map of (target − p, v) whose two coefficients are these."""
        env = self.env.unwrapped
        steps = int(round(1 / (env.dt * env.control_hz)))

        def moved(offset: float, velocity: float) -> float:
            p, v = 0.0, velocity
            for _ in range(steps):
                v += env.dt * (env.k_p * (offset - p) - env.k_v * v)
                p += env.dt * v
            return p

        return moved(1.0, 0.0), moved(0.0, 1.0)

    def wander(self, seed: int, steps: int) -> None:
        """`steps` random moves from the current state, of the training data's sizes, in a slowly
        turning direction (how servo episodes draw their goals)."""
        rng = np.random.default_rng(seed)
        heading = rng.uniform(0, 2 * np.pi)
        for _ in range(steps):
            heading += rng.normal(0, 0.5)
            self.command(np.array([np.cos(heading), np.sin(heading)]) * STEP_PX * rng.uniform(0.3, 1.0))

    def close(self) -> None:
        self.env.close()

    def __enter__(self) -> PushTWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

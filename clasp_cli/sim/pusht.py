"""PushT, a world clasp did not draw: gym-pusht's `PushT-v0` (pymunk physics, pygame drawing), and
an exploration policy that makes training video in it.

The agent (a disc) is commanded by target positions, as in LeRobot's `pusht` data; the policy moves
the target at most STEP_PX from the agent each frame (in the env's 512-px units), mostly toward the
T block, so that it often touches and pushes it, and otherwise in a persistent random direction.
What CLASP grounds is the agent's displacement per frame (BAIR's convention: the change of the
end effector's position).
"""

from __future__ import annotations

import numpy as np

from clasp_cli.errors import ClaspError

ENV_ID = "gym_pusht/PushT-v0"
WORLD_PX = 512.0  # the env's units: positions in [0, 512]
# The largest commanded move per frame: 48 of the env's px, 9 px of a 96-px frame. The agent's PD
# control lags behind it: it moves 10.3 env px a frame on average, 19.5 at most (docs/data.md).
STEP_PX = 48.0
PUSH_PROBABILITY = 0.7  # of a new phase aiming at the block rather than wandering
PHASE_STEPS = (5, 15)  # how long a phase lasts, in frames


def make_env(size: int) -> object:
    """PushT-v0 rendering (size, size) frames; a clear error where gym-pusht is not installed."""
    try:
        import gym_pusht  # noqa: F401  (registers the env)
        import gymnasium as gym
    except ImportError:
        raise ClaspError("PushT needs gym-pusht: pip install '.[pusht]' in clasp's folder") from None
    return gym.make(ENV_ID, obs_type="pixels_agent_pos", render_mode="rgb_array", observation_width=size,
                    observation_height=size)  # fmt: skip


def explore(env: object, seed: int, length: int) -> dict[str, np.ndarray]:
    """One episode of `length` frames: frames (T, S, S, 3), the agent's position (T, 2), the commanded
    target (T, 2) and the block's pose (T, 3: x, y, angle in rad), the env's units."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    frames, agent, target, block = [], [], [], []
    phase, left, heading = "push", 0, rng.uniform(0, 2 * np.pi)
    for _ in range(length):
        pos = np.asarray(obs["agent_pos"], np.float64)
        pose = np.asarray(info["block_pose"], np.float64)
        if left <= 0:
            phase = "push" if rng.random() < PUSH_PROBABILITY else "wander"
            left, heading = int(rng.integers(*PHASE_STEPS)), rng.uniform(0, 2 * np.pi)
            aim = pose[:2] + rng.normal(0, 25, 2)  # a point on or near the block
        left -= 1
        direction = aim - pos if phase == "push" else np.array([np.cos(heading), np.sin(heading)]) * STEP_PX
        dist = float(np.linalg.norm(direction))
        move = direction / max(dist, 1e-9) * min(dist, STEP_PX) * rng.uniform(0.6, 1.0)
        goal = np.clip(pos + move, 10, WORLD_PX - 10)
        frames.append(obs["pixels"])
        agent.append(pos)
        target.append(goal)
        block.append(pose)
        obs, _, _, _, info = env.step(goal)
    return {
        "frames": np.stack(frames),
        "observation.state": np.stack(agent).astype(np.float32),
        "action": np.stack(target).astype(np.float32),
        "observation.block_pose": np.stack(block).astype(np.float32),
    }


def block_moves(block_pose: np.ndarray, px: float = 0.5, rad: float = np.radians(0.5)) -> np.ndarray:
    """Per transition (T-1,): whether the block moved by more than `px` or turned more than `rad`."""
    d = np.diff(block_pose, axis=0)
    turn = np.abs((d[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    return (np.linalg.norm(d[:, :2], axis=1) > px) | (turn > rad)

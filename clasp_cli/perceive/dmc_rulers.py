"""Which ruler reads which DeepMind Control task: the reacher's arm (perceive/dmc.py) or the
finger (perceive/finger.py). Each reads the two driven joints' angles from frames, true or
predicted, and puts the fingertip they give in the frame, so that the tables and the servo measure
every task the same way."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from clasp_cli.errors import ClaspError
from clasp_cli.perceive import dmc, finger
from clasp_cli.sim.dmc import fingertip


@dataclass(frozen=True)
class TaskRuler:
    """A task's ruler: what its body and driven joints are called, how frames are read, where the
    fingertip is."""

    body: str
    joints: tuple[str, str]
    cost: str  # the servo's cost that this ruler's fingertip is (plan/features.py)
    source: str  # what reads it, as the tables' JSON says
    _read: Callable[[np.ndarray], np.ndarray]
    _tip: Callable[[np.ndarray, int], np.ndarray]

    def read(self, frames: np.ndarray) -> np.ndarray:
        """The driven joints' angles (N, 2) rad that (N, S, S, 3) uint8 frames show; NaN where a
        frame does not show the body."""
        return self._read(np.asarray(frames))

    def tip_px(self, angles: np.ndarray, size: int) -> np.ndarray:
        """The fingertip (..., 2: x, y) px of a `size`-px frame at joint angles (..., 2) rad."""
        return self._tip(np.asarray(angles, np.float64), size)

    def read_tip(self, frames: np.ndarray) -> np.ndarray:
        """The fingertip (N, 2) px that (N, S, S, 3) frames show; NaN where they do not show the body."""
        return self.tip_px(self.read(frames), np.asarray(frames).shape[1])


RULERS = {
    "reacher-easy": TaskRuler(
        "arm", ("shoulder", "wrist"), "fingertip", "the arm's links fitted to its colour (perceive/dmc.py)",
        dmc.read_joints, lambda q, size: dmc.to_px(fingertip(q), size),
    ),
    "finger-turn_easy": TaskRuler(
        "finger", ("proximal", "distal"), "finger", "the finger's links fitted to its colour (perceive/finger.py)",
        lambda frames: finger.read_state(frames)[:, :2],
        lambda q, size: finger.to_px(finger.finger_points(q)["fingertip"], size),
    ),
}  # fmt: skip


def task_ruler(task: str) -> TaskRuler:
    """The ruler of a DeepMind Control task gen-data writes; a clear error for any other."""
    if task not in RULERS:
        raise ClaspError(f"no ruler reads DeepMind Control task {task!r}: clasp measures {', '.join(RULERS)}")
    return RULERS[task]

"""Visual servoing in DeepMind Control (`clasp servo --dataset dmc`, the reacher or the finger): bring
the fingertip to where a goal image shows it. CEM plans over z (the labeled baselines: over torques), the cost is the
distance between the fingertips in the last predicted frame and in the goal (the ruler's),
and the torques executed are MLP_act(z*), each held for the data's action repeat.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from clasp_cli.device import resolve_device
from clasp_cli.model.checkpoint import read_config
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.maps import ActionMaps
from clasp_cli.perceive.dmc_rulers import task_ruler
from clasp_cli.plan.cem import CEMConfig, Planner, vector_range
from clasp_cli.plan.features import Features
from clasp_cli.sim.dmc import ACTION_REPEAT, CONTROL_SECONDS

# px of a 64-px frame a control step is planned to cover: 3/4 of the data's mean fingertip move
# (3.2 px at the default repeat), the part of it the torques steer rather than the momentum.
STEP_PX = 2.4
MAX_STEPS = 30


def torque_range(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    """The per-torque bounds a checkpoint was grounded (or trained) on."""
    return vector_range(doc, "DeepMind Control's torques", "dmc-reacher-clasp")


def dmc_planner(
    model: CLASP | ForwardInverse, maps: ActionMaps | None, doc: dict, cfg: CEMConfig, device: str, task: str
) -> Planner:
    """The CEM planner with the task's fingertip cost, over the torques the checkpoint knows."""
    cost = Features(task_ruler(task).cost, model).to(resolve_device(device))
    return Planner(model, maps, cost, cfg, torque_range(doc))


def checkpoint_repeat(path: Path) -> tuple[int, str | None]:
    """The action repeat of the data a checkpoint learned from (its frame rate says it), and a note
    where the checkpoint does not record one."""
    fps = read_config(path)["data"].get("fps")
    if not fps:
        return (
            ACTION_REPEAT,
            f"the checkpoint does not say its data's frame rate: each torque is held {ACTION_REPEAT} control steps",
        )
    return max(1, round(1.0 / (float(fps) * CONTROL_SECONDS))), None


def dmc_steps(distance_px: float, size: int) -> int:
    """Control steps for a goal `distance_px` away in a frame of `size` px."""
    return int(min(MAX_STEPS, max(1, math.ceil(distance_px / (STEP_PX * size / 64)))))

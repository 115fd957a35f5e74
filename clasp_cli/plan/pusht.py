"""Visual servoing in PushT (`clasp servo --dataset pusht`): move the agent to where a goal image shows
it. CEM plans over z (the labeled baselines: over moves), the cost is the distance between the
agent's positions in the last predicted frame and in the goal (its colour detector), and the move
executed is MLP_act(z*), a displacement of the agent: the world commands the target from which the
env's PD control moves it that far (PushTWorld.step).
"""

from __future__ import annotations

import math

import numpy as np

from clasp_cli.device import resolve_device
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.maps import ActionMaps
from clasp_cli.plan.cem import CEMConfig, Planner, vector_range
from clasp_cli.plan.features import Features

# CEM's samples and elites for PushT, where a plan is two numbers a step (the reacher's is one): with
# the paper's 10 and 3, pusht-clasp's plans ended 0.41 of the start distance from the goal, with 30
# and 5, 0.20 (50 episodes; docs/pusht.md).
PUSHT_SAMPLES, PUSHT_ELITES = 30, 5


def move_range(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    """The per-axis bounds of the moves a checkpoint was grounded (or trained) on, env units."""
    return vector_range(doc, "PushT's 2-D moves (dx, dy)", "pusht-clasp")


def pusht_planner(
    model: CLASP | ForwardInverse, maps: ActionMaps | None, doc: dict, cfg: CEMConfig, device: str
) -> Planner:
    """The CEM planner with the agent-position cost, over the moves the checkpoint knows."""
    return Planner(model, maps, Features("agent", model).to(resolve_device(device)), cfg, move_range(doc))


def pusht_steps(distance: float, high: np.ndarray) -> int:
    """Control steps for a goal `distance` env px away: no step needs more than 3/4 of the largest
    move the map was grounded on (where it is least sure)."""
    return max(1, math.ceil(distance / (0.75 * float(np.min(np.abs(high))))))

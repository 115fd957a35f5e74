"""Cost of one servo control step (a CEM plan) on this machine, and where its time goes.

python benchmarks/plan_step.py [--checkpoint reacher-clasp] [--threads 1] [--repeats 8] [--profile]

Plans as `clasp servo` does over an episode of T = 5 (horizons 5, 4, ..., 1 with 1 to 5 observed
frames), M = 10, N = 4, the encoder cost. Prints JSON: the median ms per control step, per
horizon, and with --profile the top operators by CPU time.
"""

import argparse
import json

import numpy as np
import torch
from profiling import self_cpu_shares  # benchmarks/, beside this script

from clasp_cli.model.store import load_predictor
from clasp_cli.plan.cem import CEMConfig, Planner
from clasp_cli.plan.features import Features
from clasp_cli.sim.reacher import Reacher


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default="reacher-clasp")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model, maps, _, doc = load_predictor(args.checkpoint, "cpu")
    cfg = CEMConfig()
    planner = Planner(model, maps, Features("encoder", model).eval(), cfg, tuple(doc["action_range_deg"]))
    with Reacher() as env:
        env.reset(10.0)
        frames = [env.render()]
        for a in (10.0, 20.0, 5.0, 8.0):
            env.step(a)
            frames.append(env.render())
    goal, observed = planner.goal_features(frames[0]), np.stack(frames)
    for _ in range(3):  # warm-up
        planner.plan(observed, goal, cfg.horizon)
    per_horizon: dict[int, list[float]] = {h: [] for h in range(1, cfg.steps + 1)}
    for _ in range(args.repeats):
        for t in range(cfg.steps):  # control step t of an episode: t+1 frames seen, T-t steps left
            h = cfg.steps - t
            per_horizon[h].append(planner.plan(observed[: t + 1], goal, h).ms)
    out = {
        "checkpoint": args.checkpoint,
        "threads": torch.get_num_threads(),
        "ms_per_control_step_median": round(float(np.median([v for vs in per_horizon.values() for v in vs])), 2),
        "ms_per_horizon_median": {h: round(float(np.median(v)), 2) for h, v in per_horizon.items()},
    }
    if args.profile:
        out["profile_self_cpu_share"] = self_cpu_shares(lambda: planner.plan(observed, goal, cfg.horizon))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

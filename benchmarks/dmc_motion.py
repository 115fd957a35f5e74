"""How far a DeepMind Control task's bodies move a frame under random torques, and how much of that
motion the action explains, at several action repeats (the choice of gen-data dmc's default).

python benchmarks/dmc_motion.py [--task reacher-easy] [--repeats 1,2,4,8] [--episodes 20] [--length 100]

For each repeat: each of the task's points (the fingertip; the finger's spinner tip too) moves so
many px a frame of a 64-px frame (mean, median), and the R² of a linear fit of the driven joints'
change on the action, and on the action with the previous frame's change added (momentum).
Prints JSON.
"""

import argparse
import json

import numpy as np

from clasp_cli.sim.dmc import TASKS, DMCWorld, explore


def r2(x: np.ndarray, y: np.ndarray) -> float:
    """R² of the least-squares fit y ≈ [x, 1]·W, over every output."""
    xa = np.concatenate([x, np.ones((len(x), 1))], 1)
    w, *_ = np.linalg.lstsq(xa, y, rcond=None)
    return float(1 - ((y - xa @ w) ** 2).sum() / ((y - y.mean(0)) ** 2).sum())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="reacher-easy", choices=list(TASKS))
    p.add_argument("--repeats", default="1,2,4,8")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--length", type=int, default=100)
    args = p.parse_args()
    out = {
        "task": args.task,
        "backend": DMCWorld(args.task, 8).backend,
        "episodes": args.episodes,
        "frames_per_episode": args.length,
        "repeats": {},
    }
    names = [name for name, _, _ in TASKS[args.task].points]
    for k in map(int, args.repeats.split(",")):
        world = DMCWorld(args.task, 64, k)
        driven = world.action_dim  # the joints the torques drive come first in the state
        moves, du, dq, prev = [], [], [], []
        for e in range(args.episodes):
            ep, points = explore(world, 1000 + e, args.length)
            q = ep["observation.state"][:, :driven].astype(np.float64)
            moves.append(np.linalg.norm(np.diff(points, axis=0), axis=-1))
            d = np.diff(q, axis=0)
            du.append(ep["action"][1:-1])
            dq.append(d[1:])
            prev.append(d[:-1])
        du, dq, prev = np.concatenate(du), np.concatenate(dq), np.concatenate(prev)
        m = np.concatenate(moves)
        row = {
            f"{name}_px_per_frame": {
                "mean": round(float(m[:, i].mean()), 2),
                "median": round(float(np.median(m[:, i])), 2),
            }
            for i, name in enumerate(names)
        }
        out["repeats"][k] = {
            **row,
            "r2_from_action": round(r2(du, dq), 3),
            "r2_from_action_and_previous_motion": round(r2(np.concatenate([du, prev], 1), dq), 3),
            "r2_from_previous_motion": round(r2(prev, dq), 3),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

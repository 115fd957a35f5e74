"""The DeepMind Control ruler's own error: the joints and fingertip it reads in a dataset's true test
frames (as decoded from the dataset's video) against the recorded joint angles.

python benchmarks/dmc_ruler.py --data DIR [--clips N]

Prints JSON: the fingertip error (px of the model's 64-px frames: mean, median, p95, p99) of the
ruler (perceive/dmc.py's read_joints), the joint errors (deg), the frames in which it saw no arm,
and its time a frame.
"""

import argparse
import json
import time

import numpy as np

from clasp_cli.eval.dmc_tables import open_dmc
from clasp_cli.perceive.dmc import read_joints, to_px
from clasp_cli.sim.dmc import fingertip


def stats(e: np.ndarray) -> dict:
    """Mean, median, p95 and p99 of the finite values."""
    e = e[np.isfinite(e)]
    return {k: round(float(f(e)), 3) for k, f in (("mean", np.mean), ("median", np.median),
            ("p95", lambda x: np.percentile(x, 95)), ("p99", lambda x: np.percentile(x, 99)))}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--clips", type=int, default=None, help="test clips (default: all)")
    args = p.parse_args()
    _, clips = open_dmc(args.data, 64, args.clips)
    if clips.ruler.body != "arm":
        raise SystemExit(f"{args.data} is not reacher-easy's: its ruler's benchmark is benchmarks/finger_ruler.py")
    frames = clips.frames.reshape(-1, 64, 64, 3)
    q = clips.state[..., :2].reshape(-1, 2)
    truth = to_px(fingertip(q), 64)
    t0 = time.perf_counter()
    read = read_joints(frames)
    ms = (time.perf_counter() - t0) / len(frames) * 1e3
    joints = np.degrees(np.abs((read - q + np.pi) % (2 * np.pi) - np.pi))
    out = {
        "data": args.data,
        "frames": len(frames),
        "ruler_fingertip_px": stats(np.linalg.norm(to_px(fingertip(read), 64) - truth, axis=1)),
        "ruler_joint_deg": {"shoulder": stats(joints[:, 0]), "wrist": stats(joints[:, 1])},
        "ruler_no_arm": round(float(np.isnan(read).any(1).mean()), 4),
        "ruler_ms_per_frame": round(ms, 2),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""Random-batch read speed of a dataset split: what a training step waits for.

python benchmarks/data_access.py DATASET [--batch 16] [--frames 15] [--batches 200]
Prints JSON: ms per batch, cold (first pass over fresh pages) and warm.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from clasp_cli.data.dataset import ReacherDataset


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--frames", type=int, default=15)
    ap.add_argument("--batches", type=int, default=200)
    args = ap.parse_args()
    split = ReacherDataset(args.dataset).split("train")
    n, t = split.frames.shape[:2]
    rng = np.random.default_rng(0)

    def one() -> float:
        idx = np.sort(rng.choice(n, args.batch, replace=False))
        start = rng.integers(0, t - args.frames + 1)
        t0 = time.perf_counter()
        batch = np.asarray(split.frames[idx, start : start + args.frames], np.float32) / 255.0
        assert batch.shape[1] == args.frames
        return time.perf_counter() - t0

    cold = [one() for _ in range(args.batches)]
    warm = [one() for _ in range(args.batches)]
    print(
        json.dumps(
            {
                "dataset": str(args.dataset),
                "batch": args.batch,
                "frames": args.frames,
                "cold_ms_mean": round(1000 * float(np.mean(cold)), 3),
                "cold_ms_p95": round(1000 * float(np.percentile(cold, 95)), 3),
                "warm_ms_mean": round(1000 * float(np.mean(warm)), 3),
                "warm_ms_p95": round(1000 * float(np.percentile(warm, 95)), 3),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()

"""Random-batch read speed of a dataset split: what a training step waits for.

python benchmarks/data_access.py DATASET [--kind reacher|bair [--numpy-crc]] [--batch 16] [--frames 15] [--batches 200]
Prints JSON: ms per batch, cold (first pass over fresh pages, or BAIR records not yet decoded)
and warm (BAIR: the same records again, as far as its 256-trajectory cache holds them).
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from clasp_cli.data import tfrecord
from clasp_cli.data.dataset import open_dataset


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--kind", default="reacher", choices=("reacher", "bair"))
    ap.add_argument(
        "--numpy-crc", action="store_true", help="BAIR: use the numpy CRC-32C even if the C one is installed"
    )
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--frames", type=int, default=15)
    ap.add_argument("--batches", type=int, default=200)
    args = ap.parse_args()
    if args.numpy_crc:
        tfrecord._fast_crc = None
    split = open_dataset(args.dataset, args.kind).split("train")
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
                "kind": args.kind,
                **({"crc32c": "C (google-crc32c)" if tfrecord._fast_crc else "numpy"} if args.kind == "bair" else {}),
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

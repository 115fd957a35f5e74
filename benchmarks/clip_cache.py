"""Decode speed and size of the clip cache of a LeRobot dataset or a folder of videos.

python benchmarks/clip_cache.py DATA [--dataset lerobot|videos] [--size 64] [--camera KEY]
Builds the cache in a scratch $CLASP_HOME (removed after), then opens it again; prints JSON.
"""

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path)
    ap.add_argument("--dataset", default="lerobot", choices=["lerobot", "videos"])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--camera", default=None)
    args = ap.parse_args()
    home = Path(tempfile.mkdtemp(prefix="clasp-cache-bench-"))
    os.environ["CLASP_HOME"] = str(home)
    from clasp_cli.data.dataset import open_dataset

    try:
        t0 = time.perf_counter()
        ds = open_dataset(args.data, args.dataset, args.size, camera=args.camera, show_progress=False)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        open_dataset(args.data, args.dataset, args.size, camera=args.camera, show_progress=False)
        again = time.perf_counter() - t0
        m = ds.manifest
        print(json.dumps({
            "data": str(args.data), "size": args.size, "frames": m["frames"], "episodes": m["episodes"],
            "decode_frames_per_s": m["decode_frames_per_s"], "cache_mib": round(m["bytes"] / 2**20, 1),
            "bytes_per_frame": round(m["bytes"] / m["frames"]), "first_open_s": round(first, 2),
            "reopen_s": round(again, 3),
        }, indent=2))  # fmt: skip
    finally:
        shutil.rmtree(home, ignore_errors=True)


if __name__ == "__main__":
    main()

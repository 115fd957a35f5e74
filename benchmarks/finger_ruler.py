"""The finger ruler's own error: the finger's joints and fingertip and the spinner's axis it reads in
a finger-turn_easy dataset's true test frames (as decoded from its video) against the recorded state.

python benchmarks/finger_ruler.py --data DIR [--episodes N]

Prints JSON: the error of the fingertip (px of 64-px frames: mean, median, p95, p99), of the
three angles (deg; the spinner's modulo a half turn, as the ruler reads it) and of the spinner's
tip (px, the nearer of the two ends of the bar read), the frames in which it saw no finger or no
spinner, and its time a frame.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from dmc_ruler import stats  # benchmarks/, beside this script

from clasp_cli.data.lerobot import lerobot_source
from clasp_cli.perceive.finger import finger_points, half_turn_error, read_state, spinner_tip, to_px


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=20, help="test episodes, the last ones")
    args = p.parse_args()
    source = lerobot_source(args.data)
    table = pq.read_table(args.data / "data/chunk-000/file-000.parquet").to_pydict()
    episode = np.array(table["episode_index"])
    wanted = set(sorted(set(episode.tolist()))[-args.episodes :])
    frames, state = [], []
    for ep, f in source.decode(64):
        if ep.index in wanted:
            frames.append(f)
            state.append(np.array(table["observation.state"])[episode == ep.index])
    frames, state = np.concatenate(frames), np.concatenate(state)
    t0 = time.perf_counter()
    read = read_state(frames)
    ms = (time.perf_counter() - t0) / len(frames) * 1e3
    angles = np.degrees(np.abs((read - state[:, :3] + np.pi) % (2 * np.pi) - np.pi))
    angles[:, 2] = np.degrees(half_turn_error(read[:, 2], state[:, 2]))
    true_tip = to_px(spinner_tip(state[:, 2]), 64)
    ends = [to_px(spinner_tip(read[:, 2] + k * np.pi), 64) for k in (0, 1)]
    spinner = np.minimum(*(np.linalg.norm(e - true_tip, axis=-1) for e in ends))
    fingertip = np.linalg.norm(
        to_px(finger_points(read[:, :2])["fingertip"], 64) - to_px(finger_points(state[:, :2])["fingertip"], 64),
        axis=-1,
    )

    out = {
        "data": str(args.data),
        "frames": len(frames),
        "fingertip_px": stats(fingertip),
        "spinner_tip_px": stats(spinner),
        "angle_deg": {name: stats(angles[:, i]) for i, name in enumerate(("proximal", "distal", "hinge"))},
        "no_finger": round(float(np.isnan(read[:, 0]).mean()), 4),
        "no_spinner": round(float(np.isnan(read[:, 2]).mean()), 4),
        "ms_per_frame": round(ms, 2),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

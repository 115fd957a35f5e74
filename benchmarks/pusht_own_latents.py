"""Whether a latent PushT model's decoder carries the agent when z is its own clip's.

python benchmarks/pusht_own_latents.py --data DIR --checkpoint RUN/snap-500 ... [--clips 100] [--strip S.png]

Each test clip's posterior means drive a rollout from the clip's own first frame (and from its
first 5): the best a transplant can do, since a donor's z can say no more. Prints JSON per
checkpoint: the share of predicted frames in which the detector finds the agent (and per frame), the error of
those it finds (px at 64 px) and the start state's error. `--strip`: four clips' true frames
over the first checkpoint's rollouts from one frame.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from clasp_cli.eval.pusht_tables import open_pusht
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.inference import transplant
from clasp_cli.perceive.pusht import detect_agent, to_px

FUTURE = 10


def measure(model: torch.nn.Module, frames: np.ndarray, positions: np.ndarray, k: int) -> dict:
    """Found share and errors of the rollouts from the first k frames with the clip's own z (those
    of the moves after frame k-1)."""
    pred = transplant(model, frames[:, k - 1 :], frames[:, :k])
    size = frames.shape[2]
    found_at = detect_agent(pred.reshape(-1, *pred.shape[2:])).reshape(*pred.shape[:2], 2)
    true = to_px(positions[:, k : FUTURE + 1], size)
    found = np.isfinite(found_at[..., 0])
    err = np.linalg.norm(found_at - true, axis=-1)
    start = np.linalg.norm(to_px(positions[:, k - 1 : k], size) - true, axis=-1)
    return {
        "given_frames": k,
        "agent_found": round(float(found.mean()), 4),
        "agent_found_per_frame": [round(float(f), 3) for f in found.mean(0)],
        "error_of_found_px": round(float(err[found].mean()), 3) if found.any() else None,
        "start_state_px": round(float(start.mean()), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--clips", type=int, default=100)
    ap.add_argument("--strip", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    result = {}
    for i, path in enumerate(args.checkpoint):
        model = load_model(path)[0].eval()
        _, clips = open_pusht(args.data, model.cfg.image_size, args.clips)
        frames, positions = clips.frames[:, : FUTURE + 1], clips.positions
        result[str(path)] = [measure(model, frames, positions, k) for k in (1, 5)]
        if args.strip and i == 0:
            rolled = transplant(model, frames[:4], frames[:4, :1])
            rows = [np.concatenate(list(f), axis=1) for f in (*frames[:4, 1:], *rolled)]
            Image.fromarray(np.concatenate(rows, axis=0)).save(args.strip)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Whether a latent dmc reacher model carries the arm when z is its own clip's.

python benchmarks/dmc_own_latents.py --data DIR --checkpoint RUN/last ... [--clips 100] [--strip FILE]

Each test clip's posterior means drive a rollout from the clip's first 5 frames: the best a
transplant can do, since a donor's z can say no more. Prints JSON per checkpoint: the share of
predicted frames in which the ruler sees the arm, and the fingertip error against the recorded one
(a frame with no arm counts as the arm left where it was) beside the start state's, in px of the
model's frames. --strip writes the first three clips' true frames over each model's own-z rollouts.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.dmc_tables import open_dmc
from clasp_cli.eval.pusht_tables import STRIP_CLIPS, clip_strip
from clasp_cli.media import write_image
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.inference import transplant

COND, FUTURE = 5, 10


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--clips", type=int, default=100)
    ap.add_argument("--strip", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    result, shown = {}, []
    for path in args.checkpoint:
        model = load_model(path)[0].eval()
        _, clips = open_dmc(args.data, model.cfg.image_size, args.clips)
        frames = clips.frames[:, : COND + FUTURE]
        pred = transplant(model, frames[:, COND - 1 :], frames[:, :COND])
        shown.append(pred[:STRIP_CLIPS])
        joints = clips.read(pred)  # the ruler of the task the data was made in
        true = clips.tip_px(clips.state[:, COND : COND + FUTURE, :2])
        start = np.linalg.norm(clips.tip_px(clips.state[:, COND - 1 : COND, :2]) - true, axis=-1)
        found = np.isfinite(joints[..., 0])
        err = np.where(found, np.linalg.norm(clips.tip_px(joints) - true, axis=-1), start)
        result[str(path)] = {
            "arm_found": round(float(found.mean()), 4),
            "fingertip_error_px": round(float(err.mean()), 3),
            "start_state_px": round(float(start.mean()), 3),
        }
    if args.strip is not None:
        truth = clips.frames[:STRIP_CLIPS, COND : COND + FUTURE]
        write_image(args.strip, clip_strip(truth, shown, [f"own z: {p.parent.name}" for p in args.checkpoint], "truth"))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

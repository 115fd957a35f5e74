"""Whether a latent dmc reacher model carries the arm when z is its own clip's.

python benchmarks/dmc_own_latents.py --data DIR --checkpoint RUN/last ... [--clips 100] [--strip FILE]

Each test clip's posterior means drive a rollout from the clip's first 5 frames: the best a
transplant can do, since a donor's z can say no more. Prints JSON per checkpoint: the share of
predicted frames in which the ruler sees the arm, and the fingertip error against the recorded one
(a frame with no arm counts as the arm left where it was) beside the start state's, in px of the
model's frames. --strip writes the first three clips' true frames over each model's own-z rollouts.
For a composable model it also says what the composition composes, on the clips' first three
frames: the linear R² of MLP_comp(z_1, z_2)'s mean from z_2 alone, and of the posterior of the
two-step pair (frames 0 and 2) from z_2: both near 1 when z says only where a move ends.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.dmc_tables import open_dmc
from clasp_cli.eval.latent import linear_r2
from clasp_cli.eval.pusht_tables import STRIP_CLIPS, clip_strip
from clasp_cli.media import write_image
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.composition import composed_mean
from clasp_cli.model.inference import sequence_latents, transplant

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
        if model.cfg.composable:
            result[str(path)].update(composed_from_the_last(model, clips.frames[:, :3]))
    if args.strip is not None:
        truth = clips.frames[:STRIP_CLIPS, COND : COND + FUTURE]
        write_image(args.strip, clip_strip(truth, shown, [f"own z: {p.parent.name}" for p in args.checkpoint], "truth"))
    print(json.dumps(result, indent=2))


@torch.no_grad()
def composed_from_the_last(model: torch.nn.Module, frames: np.ndarray) -> dict:
    """How much of a composed latent, and of the latent of a two-step pair, the second step's z
    alone says (linear R², two folds), on clips' first three frames (N, 3, S, S, 3)."""
    z = sequence_latents(model, frames).astype(np.float64)  # (N, 2, z_dim): frames 0 → 1 and 1 → 2
    nu = composed_mean(getattr(model, "composer", None), torch.from_numpy(z).float()).double().numpy()
    pair = sequence_latents(model, frames[:, [0, 2]])[:, 0].astype(np.float64)  # frames 0 → 2 in one step
    return {
        "r2_composed_from_z2": round(linear_r2(z[:, 1], nu), 3),
        "r2_composed_from_z1": round(linear_r2(z[:, 0], nu), 3),
        "r2_two_step_pair_from_z2": round(linear_r2(z[:, 1], pair), 3),
    }


if __name__ == "__main__":
    main()

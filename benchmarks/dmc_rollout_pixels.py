"""What a labelled model's rollouts on a gen-data dmc dataset cost by their pixels, beside what the
ruler reads: the pixel loss can fall while the fingertip moves away.

python benchmarks/dmc_rollout_pixels.py --checkpoint CKPT --data DIR [--sequences 100]

From 5 true frames of each of the first --sequences test clips, 10 frames predicted from the
dataset's labels (its `action` column, whatever it holds). Per predicted frame: the squared error
as the training loss counts it, 0.5·Σ(x − x̂)² over a frame's pixels and channels (on [0, 1]), with
the carried frames' masks rounded (as when predicting) and soft (as in training); the same for the
arm left as the last true frame shows it; and, masks rounded, the arm's pixels (the ruler's colour
test) in the prediction as a share of the truth's, and their overlap with the truth's (IoU).
Prints JSON.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.dmc_tables import PredictionTask, open_dmc
from clasp_cli.model.checkpoint import load_model
from clasp_cli.perceive.dmc import armness

K, F = 5, 10


def pixel_error(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """0.5·Σ(x − x̂)² a frame, averaged over clips: (10,)."""
    d = pred.astype(np.float32) / 255.0 - truth.astype(np.float32) / 255.0
    return 0.5 * (d**2).sum(axis=(2, 3, 4)).mean(0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--sequences", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(1)  # small batches: one thread does not spin beside another process
    model, _ = load_model(args.checkpoint)
    model.eval()
    if not model.cfg.supervised or model.mover is None:
        raise SystemExit("a supervised checkpoint whose frames are moved or carried")
    _, clips = open_dmc(args.data, model.cfg.image_size, args.sequences)
    task, truth = PredictionTask(clips, K, F), clips.frames[:, K : K + F]
    result = {"checkpoint": str(args.checkpoint), "data": str(args.data), "clips": len(truth)}
    preds = {}
    for rounded in (False, True):
        model.mover.rounded = rounded
        with torch.no_grad():
            preds[rounded] = task.predicted(model, None)
        err = pixel_error(preds[rounded], truth)
        result["rounded" if rounded else "soft"] = {
            "mean": round(float(err.mean()), 2),
            "per_frame": err.round(2).tolist(),
        }
    still = pixel_error(np.repeat(clips.frames[:, K - 1 : K], F, axis=1), truth)
    result["arm_left_still"] = {"mean": round(float(still.mean()), 2), "per_frame": still.round(2).tolist()}
    pa, ta = armness(preds[True]) > 0.5, armness(truth) > 0.5
    kept = pa.sum((2, 3)).mean(0) / ta.sum((2, 3)).mean(0)
    iou = (pa & ta).sum((2, 3)).mean(0) / (pa | ta).sum((2, 3)).mean(0)
    result["arm_pixels_of_truth"] = kept.round(3).tolist()
    result["arm_iou"] = iou.round(3).tolist()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

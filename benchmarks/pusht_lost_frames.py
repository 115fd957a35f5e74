"""Where PushT models lose the agent in predicted frames, and how much of their error that is.

python benchmarks/pusht_lost_frames.py --data DIR [--checkpoint CKPT ...] [--clips 500] [--strip S.png]

`clasp predict --dataset pusht`'s protocol (5 true frames, 10 predicted from the true moves; a
frame where the detector finds no agent counts as no move). Per checkpoint (default: the packaged
PushT models): the agent error, the share of frames lost, the error of the frames where the agent
is found, the share of the mean error that lost frames make, the share lost at each predicted
step, and the share lost by how near the frame's edge the true agent comes in the clip (its least
distance from an edge over the last conditioning frame and the predicted ones, px at 64 px).
`--strip`: the first checkpoint's first eight clips that lose it, truth above prediction. Prints
JSON.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.pusht_tables import PREDICT_DEFAULTS, PredictionTask, _detect, _relative, open_pusht
from clasp_cli.media import write_image
from clasp_cli.model.store import load_predictor
from clasp_cli.perceive.pusht import detect_agent, to_px

COND, FUTURE = 5, 10
EDGE_BINS = (0, 3, 6, 10, 1000)  # px from the nearest edge


def _share(lost: np.ndarray) -> float | None:
    return round(float(lost.mean()), 4) if lost.size else None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", action="append", help="default: the packaged PushT models")
    ap.add_argument("--clips", type=int, default=500)
    ap.add_argument("--strip", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)
    specs = args.checkpoint or list(PREDICT_DEFAULTS)
    loaded = [load_predictor(spec, "cpu", "video") for spec in specs]
    size = loaded[0][0].cfg.image_size
    _, clips = open_pusht(args.data, size, args.clips)
    task = PredictionTask(clips, COND, FUTURE)
    pos = to_px(clips.positions[:, COND - 1 : COND + FUTURE], size)
    edge = np.minimum(pos, size - 1 - pos).min(axis=(1, 2))
    bins = list(zip(EDGE_BINS[:-1], EDGE_BINS[1:], strict=True))
    out: dict = {
        "clips": len(edge),
        "clips_by_edge_px": {f"{a}-{b}": int(((edge >= a) & (edge < b)).sum()) for a, b in bins},
    }
    for i, (model, maps, path, _) in enumerate(loaded):
        pred = task.predicted(model, maps)
        found = _detect(pred, detect_agent)
        lost = ~np.isfinite(found).all(-1)
        dp, _ = _relative(found, task.origin)
        err = np.linalg.norm(dp - task.true_dp, axis=-1)
        out[str(path)] = {
            "error_px": round(float(err.mean()), 3),
            "lost": round(float(lost.mean()), 4),
            "error_of_found_px": round(float(err[~lost].mean()), 3),
            "share_of_error_from_lost": round(float(err[lost].sum() / err.sum()), 3),
            "lost_per_step": np.round(lost.mean(0), 3).tolist(),
            "lost_by_edge_px": {f"{a}-{b}": _share(lost[(edge >= a) & (edge < b)]) for a, b in bins},
        }
        if i == 0 and args.strip is not None and lost.any():
            truth = clips.frames[:, COND : COND + FUTURE]
            rows = [np.concatenate([np.concatenate(list(truth[j]), 1), np.concatenate(list(pred[j]), 1)])
                    for j in np.flatnonzero(lost.any(1))[:8]]  # fmt: skip
            write_image(args.strip, np.concatenate(rows))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

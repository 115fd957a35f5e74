"""How a model trained on finger-turn_easy predicts it: each test clip's first 5 true frames, then
10 predicted, read by the finger's ruler: from the true torques (the supervised model; CLASP and
the baseline through the action map `clasp fit-map` wrote into the checkpoint, if it has one), and
for CLASP and the baseline from each clip's own posterior means (the best a map can do).

python benchmarks/finger_prediction.py --data DIR --checkpoint RUN/last [--clips 100] [--strip S.png]

Prints JSON, per way (`from_torques`, `own_z`): the fingertip's error (px of 64-px frames; a
frame where the ruler sees no finger counts as no move), the share of frames in which the finger is
seen, and the spinner's axis error (deg, modulo a half turn); and what leaving the finger and the
spinner as they were gives. `--strip`: three clips' true frames over the first way's predictions, at 2×.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from clasp_cli.data.dataset import open_dataset
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.inference import predict, transplant
from clasp_cli.model.maps import has_maps, load_maps
from clasp_cli.perceive.finger import finger_points, half_turn_error, read_state, to_px

COND, FUTURE = 5, 10


def rollouts(model: torch.nn.Module, folder: Path, frames: np.ndarray, torques: np.ndarray) -> dict:
    """The predicted frames (N, FUTURE, S, S, 3) of each way the checkpoint can predict: from the true
    torques (the supervised model; a latent one through the map in its folder), and from each clip's
    own z (a latent one)."""
    out = {}
    with torch.no_grad():
        if model.cfg.supervised or has_maps(folder):
            maps = None if model.cfg.supervised else load_maps(folder)[0]
            given = torques[:, COND - 1 : COND - 1 + FUTURE]
            out["from_torques"] = predict(model, maps, frames[:, :COND], given, torques[:, : COND - 1])
        if not model.cfg.supervised:
            out["own_z"] = transplant(model, frames[:, COND - 1 :], frames[:, :COND])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--clips", type=int, default=100)
    ap.add_argument("--strip", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    model = load_model(args.checkpoint)[0].eval()
    test = open_dataset(args.data, "lerobot", model.cfg.image_size, labels="action", show_progress=False).split("test")
    frames = np.asarray(test.frames[: args.clips])[:, : COND + FUTURE]
    torques = np.asarray(test.actions[: args.clips])
    state = np.asarray(test.state[: args.clips])
    n, size = len(frames), frames.shape[2]
    true = state[:, COND : COND + FUTURE]
    last = state[:, COND - 1 : COND]

    def tip(q: np.ndarray) -> np.ndarray:
        return to_px(finger_points(q)["fingertip"], size)

    still = np.linalg.norm(tip(last[..., :2]) - tip(true[..., :2]), axis=-1)
    out = {
        "checkpoint": str(args.checkpoint),
        "clips": n,
        "start_state_px": round(float(still.mean()), 2),
        "spinner_left_still_deg": round(float(np.degrees(half_turn_error(last[..., 2], true[..., 2]).mean())), 2),
    }
    preds = rollouts(model, args.checkpoint, frames, torques)
    for way, pred in preds.items():
        read = read_state(pred.reshape(-1, size, size, 3)).reshape(n, FUTURE, 3)
        seen = np.isfinite(read[..., 0])
        moved = np.linalg.norm(tip(np.nan_to_num(read[..., :2])) - tip(true[..., :2]), axis=-1)
        error = np.where(seen, moved, still)
        spun = half_turn_error(read[..., 2], true[..., 2])
        spinner = float(np.degrees(np.nanmean(spun))) if np.isfinite(spun).any() else None  # JSON has no NaN
        out[way] = {
            "fingertip_error_px": round(float(error.mean()), 2),
            "finger_seen": round(float(seen.mean()), 3),
            "spinner_axis_error_deg": None if spinner is None else round(spinner, 2),
        }
    print(json.dumps(out, indent=2))
    if args.strip:
        pred = next(iter(preds.values()))
        rows = []
        for c in range(min(3, n)):
            rows.append(np.concatenate(list(frames[c, COND - 1 :]), 1))
            rows.append(np.concatenate([frames[c, COND - 1], *pred[c]], 1))
        strip = Image.fromarray(np.concatenate(rows, 0).astype(np.uint8))
        strip.resize((strip.width * 2, strip.height * 2), Image.NEAREST).save(args.strip)


if __name__ == "__main__":
    main()

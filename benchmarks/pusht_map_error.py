"""Which z drives a latent PushT model's rollout nearer: q(z)'s own reading of the clip, or MLP_lat's of its moves.

python benchmarks/pusht_map_error.py --data DIR --checkpoint CKPT [--checkpoint CKPT2 ...] [--clips 100]

`clasp predict --dataset pusht`'s protocol (5 true frames, 10 predicted), on the first test clips,
with four drives of the same model: the clip's own posterior means (`own`), MLP_lat of the true
moves (`mapped`, the table's row), the own means plus the map's residuals of other clips at the
same step (`own + others' residual`: an error as large as the map's, but blind to the clip), and
the map's output plus the clip's own residual scaled by a half (`mapped + half residual`). Each row
gives the agent error (px at 64 px), apart for clips where the T is pushed and where it is not,
and the share of frames where the agent is lost. Also the residual's size: 1 − R² of the map on
these latents. Checkpoints need a fitted map (`clasp fit-map`). Prints JSON.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.pusht_tables import PredictionTask, _detect, _relative, open_pusht
from clasp_cli.model.inference import sequence_latents
from clasp_cli.model.store import load_predictor
from clasp_cli.model.tensors import to_frames, to_tensor
from clasp_cli.perceive.pusht import detect_agent

COND, FUTURE = 5, 10


def rollouts(model: torch.nn.Module, frames: np.ndarray, cond_z: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Frames predicted from the first COND true frames, the latents between them `cond_z` and the
    future latents `z` (N, FUTURE, z_dim)."""
    out = []
    for lo in range(0, len(frames), 50):
        sl = slice(lo, lo + 50)
        cond = to_tensor(frames[sl, :COND], "cpu")
        out.append(to_frames(model.generate(cond, torch.tensor(z[sl]), torch.tensor(cond_z[sl]))))
    return np.concatenate(out)


def measure(spec: str, data: Path, clips_n: int) -> dict:
    model, maps, path, _ = load_predictor(spec, "cpu", "video")
    if maps is None:
        raise SystemExit(f"{path}: a labeled model has no latent to read; give a latent model with its map")
    _, clips = open_pusht(data, model.cfg.image_size, clips_n)
    task = PredictionTask(clips, COND, FUTURE)
    end = COND + FUTURE
    frames = clips.frames[:, :end]
    z_all = sequence_latents(model, frames)  # (N, end-1, z_dim): z_t at index t-1
    cond_z, own = z_all[:, : COND - 1], z_all[:, COND - 1 :]
    with torch.no_grad():
        mapped = maps.latent(torch.tensor(clips.moves[:, COND - 1 : end - 1], dtype=torch.float32)).numpy()
    resid = own - mapped
    others = resid[np.random.default_rng(0).permutation(len(resid))]
    drives = {
        "own": own,
        "mapped": mapped,
        "own + others' residual": own + others,
        "mapped + half residual": mapped + 0.5 * resid,
    }
    rows = {}
    for name, z in drives.items():
        pred = rollouts(model, frames, cond_z, z.astype(np.float32))
        dp, lost = _relative(_detect(pred, detect_agent), task.origin)
        err = np.linalg.norm(dp - task.true_dp, axis=-1).mean(1)  # per clip
        rows[name] = {
            "agent_error_px": round(float(err.mean()), 3),
            "pushed_clips_px": round(float(err[task.pushed].mean()), 3),
            "other_clips_px": round(float(err[~task.pushed].mean()), 3),
            "agent_lost": round(lost, 4),
        }
    var = own.reshape(-1, own.shape[-1]).var(0)
    unexplained = float((resid.reshape(-1, own.shape[-1]) ** 2).mean(0).sum() / var.sum())
    return {"checkpoint": str(path), "pushed_clips": int(task.pushed.sum()), "map_1_minus_r2": round(unexplained, 4),
            "rows": rows}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", action="append", required=True)
    ap.add_argument("--clips", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    print(json.dumps([measure(c, args.data, args.clips) for c in args.checkpoint], indent=2))


if __name__ == "__main__":
    main()

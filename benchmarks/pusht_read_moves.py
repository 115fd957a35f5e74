"""Whether the supervised PushT model, given the moves as a latent model's q(z) reads them, falls to
that latent model's error: is the gap between them in how precisely z says the move, or in the
latent model's generator?

python benchmarks/pusht_read_moves.py --data DIR --supervised CKPT --latent CKPT [--latent CKPT2 ...] [--clips 100]

`clasp predict --dataset pusht`'s protocol (5 true frames, 10 predicted), on the first test clips.
For each latent checkpoint (with its fitted map), the moves it reads are MLP_act of its posterior
means over each clip's transitions; the supervised model is then driven by them in place of the
true moves (the moves between the conditioning frames too), and by the true moves plus Gaussian
noise of the reading's error size (the same RMS per axis, blind to the clip; three draws, the same
for every checkpoint). Rows: the agent error
(px at 64 px) and the share of frames where it is lost, beside the supervised model's own row and
the latent model's (from the true moves through its MLP_lat). Also the reading's error: the RMS of
read − true move, in px at 64 px; and the noise of the z its generator trains on, a sample of
q(z) (its noise scaled by the model's sample_noise): the RMS of MLP_act(sample) − MLP_act(mean),
with the supervised model driven by the moves a sample reads. Prints JSON.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.pusht_tables import PredictionTask, PushTClips, open_pusht
from clasp_cli.model.inference import read_latents, sequence_latents
from clasp_cli.model.store import load_predictor
from clasp_cli.model.tensors import to_tensor
from clasp_cli.perceive.pusht import to_px

COND, FUTURE = 5, 10


def row(clips: PushTClips, model: torch.nn.Module, maps: object) -> dict:
    """A model's agent error and lost share, predicting these clips from their moves."""
    r = PredictionTask(clips, COND, FUTURE).model(model, maps)
    return {"agent_error_px": r["mean"], "agent_lost": r["agent_lost"]}


def rms(d: np.ndarray) -> np.ndarray:
    """Root mean square per axis of differences (..., 2)."""
    return np.sqrt((d**2).reshape(-1, 2).mean(0))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--supervised", required=True)
    ap.add_argument("--latent", action="append", required=True)
    ap.add_argument("--clips", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    sup, _, sup_path, _ = load_predictor(args.supervised, "cpu", "video")
    if not sup.cfg.supervised:
        raise SystemExit(f"{sup_path}: --supervised takes the supervised model")
    _, clips = open_pusht(args.data, sup.cfg.image_size, args.clips)
    end = COND + FUTURE
    clips = replace(clips, frames=clips.frames[:, :end], moves=clips.moves[:, : end - 1])
    out = {
        "supervised": str(sup_path),
        "clips": len(clips.frames),
        "true moves": row(clips, sup, None),
    }
    for spec in args.latent:
        model, maps, path, _ = load_predictor(spec, "cpu", "video")
        if maps is None:
            raise SystemExit(f"{path}: --latent takes a latent model with its map")
        with torch.no_grad():
            mean = torch.tensor(sequence_latents(model, clips.frames))
            batches = range(0, len(mean), 50)
            sample = [read_latents(model, to_tensor(clips.frames[i : i + 50], "cpu"), "sample", i) for i in batches]
            trained = mean + model.cfg.sample_noise * (torch.cat(sample) - mean)  # what its generator trains on
            read, sampled = maps.action(mean).numpy(), maps.action(trained).numpy()
        miss = read - clips.moves
        draws = [np.random.default_rng(seed).normal(size=miss.shape) * rms(miss) for seed in range(3)]
        noisy = [row(replace(clips, moves=clips.moves + d), sup, None) for d in draws]
        out[str(path)] = {
            "reading_rms_px": rms(to_px(miss, clips.size)).round(3).tolist(),
            "latent model, mapped from the true moves": row(clips, model, maps),
            "supervised, the moves it reads": row(replace(clips, moves=read), sup, None),
            "supervised, true moves + noise of that size (each draw)": noisy,
            "supervised, true moves + noise of that size": round(
                float(np.mean([r["agent_error_px"] for r in noisy])), 4
            ),
            "sampling_noise_rms_px": rms(to_px(sampled - read, clips.size)).round(3).tolist(),
            "supervised, the moves a sample of q(z) reads": row(replace(clips, moves=sampled), sup, None),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

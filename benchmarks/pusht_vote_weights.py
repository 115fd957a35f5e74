"""What a PushT model trained with `--vote-weights` learned to weigh: the weights its posterior
gives the agent's changed pixels against the other changed pixels (the T's, where it is pushed).

python benchmarks/pusht_vote_weights.py --data DIR --checkpoint RUN [--checkpoint RUN/snap-500 ...] [--clips 300]

Over the consecutive frame pairs of the first test clips, at 64 px: among the pixels that change
(q(z) counts only their votes), those of the agent's colour in either frame, and the rest. Prints
JSON per checkpoint: the mean weight of each, and the agent's share of all the votes' weight
against its share of the pixels (what the plain votes give it).
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.pusht_tables import open_pusht
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.motion import changed_pixels
from clasp_cli.model.tensors import to_tensor
from clasp_cli.perceive.pusht import agent_colour

FRAMES = 11  # the first 11 frames of a clip: 10 pairs


@torch.no_grad()
def measure(model: torch.nn.Module, frames: np.ndarray) -> dict:
    """Mean weights and shares over the pairs of frames (N, T, S, S, 3)."""
    agent_px = (agent_colour(frames) > 0.5)[:, :, None]  # (N, T, 1, S, S)
    agent = torch.from_numpy(agent_px[:, 1:] | agent_px[:, :-1]).flatten(0, 1)
    x = to_tensor(frames)
    cur, prev = x[:, 1:].flatten(0, 1), x[:, :-1].flatten(0, 1)
    w = model.vote_weights(cur, prev)
    changed = changed_pixels(cur, prev, dilate=False).bool()
    on, off = changed & agent, changed & ~agent
    return {
        "mean_weight_agent": round(float(w[on].mean()), 3),
        "mean_weight_other": round(float(w[off].mean()), 3),
        "agent_share_of_pixels": round(float(on.sum() / changed.sum()), 3),
        "agent_share_of_weight": round(float(w[on].sum() / w[changed].sum()), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--clips", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    result = {}
    for path in args.checkpoint:
        model = load_model(path)[0].eval()
        if not model.cfg.vote_weights:
            raise SystemExit(f"{path} was not trained with --vote-weights")
        _, clips = open_pusht(args.data, model.cfg.image_size, args.clips)
        result[str(path)] = measure(model, clips.frames[:, :FRAMES])
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

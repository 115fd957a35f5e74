"""What the keypoints of a PushT model trained with `--keypoints K` learned to follow: for each
kind, the share of its softmax on the agent's pixels, and how well its move between two frames
says the agent's move and the T's.

python benchmarks/pusht_keypoints.py --data DIR --checkpoint RUN/last [--checkpoint ...] [--clips 300]

Over the consecutive frame pairs of the first test clips (10 a clip), at the model's size. Prints
JSON per checkpoint and kind: `agent_mass` (the mean share of the kind's weight on pixels of the
agent's colour, in the later frame of each pair; the kinds weigh only the pixels near the change), `r2_agent_move` and `r2_block_move` (linear
R² of the agent's displacement, and of the T's centroid's, from the kind's move), and `gain`
(the slope of the agent's displacement in px on the kind's move in px: 1 when it is the agent).
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.eval.latent import linear_r2
from clasp_cli.eval.pusht_tables import open_pusht
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.clasp import KEYPOINT_PX
from clasp_cli.model.motion import keypoint_region
from clasp_cli.model.tensors import to_tensor
from clasp_cli.perceive.pusht import agent_colour, detect_block, to_px

FRAMES = 11  # the first 11 frames of a clip: 10 pairs


@torch.no_grad()
def measure(model: torch.nn.Module, frames: np.ndarray, moves: np.ndarray) -> list[dict]:
    """Per kind, over the pairs of frames (N, T, S, S, 3) and the agent's moves (N, T-1, 2), env px."""
    n, t, s = frames.shape[:3]
    x = to_tensor(frames)
    kp = model.keypoints
    scores = kp.scores(x.flatten(0, 1)).view(n, t, -1, s * s)
    cur, prev = x[:, 1:].flatten(0, 1), x[:, :-1].flatten(0, 1)
    near = keypoint_region(cur, prev)
    cur_s, prev_s = scores[:, 1:].flatten(0, 1), scores[:, :-1].flatten(0, 1)
    moved = (kp(cur_s, prev_s, near) * KEYPOINT_PX).numpy()  # (pairs, kinds, 2) px
    agent = torch.from_numpy(agent_colour(frames[:, 1:]) > 0.5).reshape(-1, 1, s * s)
    mass = (kp.weights(cur_s, near) * agent).sum(-1).mean(0)  # (kinds,), in the later frame of each pair
    agent_move = to_px(moves.reshape(-1, 2), s)
    block = detect_block(frames.reshape(n * t, s, s, 3)).reshape(n, t, 2)
    block_move = (block[:, 1:] - block[:, :-1]).reshape(-1, 2)
    seen = np.isfinite(block_move).all(1)
    rows = []
    for k in range(moved.shape[1]):
        m = moved[:, k]
        slope = float((m * agent_move).sum() / max(float((m * m).sum()), 1e-12))
        rows.append(
            {
                "kind": k,
                "agent_mass": round(float(mass[k]), 4),
                "r2_agent_move": round(linear_r2(m, agent_move), 3),
                "r2_block_move": round(linear_r2(m[seen], block_move[seen]), 3),
                "gain": round(slope, 3),
            }
        )
    return rows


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
        if not model.cfg.keypoints:
            raise SystemExit(f"{path} was not trained with --keypoints")
        _, clips = open_pusht(args.data, model.cfg.image_size, args.clips)
        result[str(path)] = measure(model, clips.frames[:, :FRAMES], clips.moves[:, : FRAMES - 1])
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""What a latent model's z carries on finger-turn_easy: how well the joints' change over a step, the
torques of that step and the change of the step before (momentum) are read from the posterior
means, linearly and by k-NN; and whether z is the pose the step ends in (k-NN of the next joint
angles from z) or a change that depends on the pose (k-NN of the change from z and the pose).

python benchmarks/finger_latents.py --data DIR --checkpoint RUN/last [--checkpoint ...] [--clips 200]

Over frames 1–11 of the first test clips (10 pairs each; frame 0 gives the previous change). Prints
JSON per checkpoint, with what the torques alone, and with the previous change, say of the joints'
change: the most a z that carries only the torques can explain of it.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from clasp_cli.data.dataset import open_dataset
from clasp_cli.eval.latent import knn_r2, linear_r2, posterior_means
from clasp_cli.model.checkpoint import load_model

PAIRS = 10


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--clips", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it looks at
    models = [(path, load_model(path)[0].eval()) for path in args.checkpoint]
    sizes = {m.cfg.image_size for _, m in models}
    if len(sizes) > 1:
        raise SystemExit(f"the checkpoints see frames of different sizes ({sorted(sizes)}): probe them apart")
    test = open_dataset(args.data, "lerobot", sizes.pop(), labels="action", show_progress=False).split("test")
    frames = np.asarray(test.frames[: args.clips])
    q = np.asarray(test.state[: args.clips])[..., :2]  # the finger's two joints
    steps = slice(1, PAIRS + 1)
    pairs = np.stack([frames[:, t : t + 2] for t in range(1, PAIRS + 1)], 1).reshape(-1, 2, *frames.shape[2:])
    change = (q[:, 2 : PAIRS + 2] - q[:, steps]).reshape(-1, 2)
    before = (q[:, steps] - q[:, :PAIRS]).reshape(-1, 2)
    torques = np.asarray(test.actions[: args.clips])[:, steps].reshape(-1, 2)
    out = {
        "pairs": len(pairs),
        "linear_r2_change_from_torques": round(linear_r2(torques, change), 3),
        "linear_r2_change_from_torques_and_previous_change": round(
            linear_r2(np.concatenate([torques, before], 1), change), 3
        ),
    }
    for path, model in models:
        with torch.no_grad():
            mu = posterior_means(model, pairs)
        with_pose = np.concatenate([mu / mu.std(0).clip(1e-6), np.cos(q[:, steps]).reshape(-1, 2),
                                    np.sin(q[:, steps]).reshape(-1, 2)], 1)  # fmt: skip
        out[str(path)] = {
            **{
                f"{how}_r2_{name}_from_z": round(fit(mu, y), 3)
                for name, y in (("change", change), ("torques", torques), ("previous_change", before))
                for how, fit in (("linear", linear_r2), ("knn", knn_r2))
            },
            "knn_r2_next_pose_from_z": round(knn_r2(mu, q[:, 2 : PAIRS + 2].reshape(-1, 2)), 3),
            "knn_r2_change_from_z_and_pose": round(knn_r2(with_pose, change), 3),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""How much of the torques the joint angles of two or three frames can tell: the ceiling of a z read
from so many frames, on a gen-data dmc dataset's recorded states (not on its images).

python benchmarks/dmc_torque_ceiling.py --data DIR [--steps 4000]

A transition is frame t → t+1 under the torques u_t. Two frames show the pose q_t and the change
q_{t+1} − q_t; three frames also show the change before it, q_t − q_{t−1}, from which the velocity
the torques act on can be read. Each readout is fit on the train episodes (gen-data's first
--train) and scored on the test ones: the R² of the torques (the mean over their two dimensions),
by least squares from the changes, from the changes and their products with the pose's cos and sin
(the arm's inertia depends on its pose), and by a small MLP (two hidden layers of 128, Adam) from
each frame count's angles. The angles are the simulator's, so a z read from frames can only do
worse. Prints JSON.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from clasp_cli.eval.latent import r2


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles (or their differences) into [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def linear(x: np.ndarray, u: np.ndarray, train: np.ndarray) -> float:
    """Test R² of the least-squares fit u ≈ [x, 1]·W on the train rows."""
    xa = np.c_[x, np.ones(len(x))]
    w, *_ = np.linalg.lstsq(xa[train], u[train], rcond=None)
    return r2(xa[~train] @ w, u[~train])


def mlp(x: np.ndarray, u: np.ndarray, train: np.ndarray, steps: int) -> float:
    """Test R² of a small MLP fit to u from x on the train rows (inputs standardised on them)."""
    torch.manual_seed(0)
    xt, ut = torch.tensor(x, dtype=torch.float32), torch.tensor(u, dtype=torch.float32)
    xt = (xt - xt[train].mean(0)) / (xt[train].std(0) + 1e-6)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], 128),
        torch.nn.ReLU(),
        torch.nn.Linear(128, 128),
        torch.nn.ReLU(),
        torch.nn.Linear(128, u.shape[1]),
    )
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    xs, us = xt[train], ut[train]
    for _ in range(steps):
        b = torch.randint(0, len(xs), (256,))
        loss = (net(xs[b]) - us[b]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return r2(net(xt[~train]).numpy(), u[~train])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--steps", type=int, default=4000, help="the MLP's training steps")
    args = p.parse_args()
    torch.set_num_threads(1)  # a small fit: one thread is the fastest beside anything else
    info = json.loads((args.data / "synthetic.json").read_text())
    table = pq.read_table(next((args.data / "data").rglob("*.parquet")))
    ep = np.asarray(table["episode_index"])
    u_all = np.array(table["action"].to_pylist(), np.float64)
    q = np.array(table["observation.state"].to_pylist(), np.float64)[:, : u_all.shape[1]]
    # transition i (frame i → i+1 under u_i) with frame i−1 in the same episode
    ok = np.zeros(len(ep), bool)
    ok[1:-1] = (ep[1:-1] == ep[2:]) & (ep[1:-1] == ep[:-2])
    i = np.nonzero(ok)[0]
    change, before = wrap(q[i + 1] - q[i]), wrap(q[i] - q[i - 1])
    pose = np.c_[np.cos(q[i]), np.sin(q[i])]
    u, train = u_all[i], ep[i] < info["episodes"]["train"]
    by_pose = lambda d: (d[:, :, None] * pose[:, None]).reshape(len(i), -1)  # noqa: E731
    out = {
        "data": str(args.data),
        "transitions": {"train": int(train.sum()), "test": int((~train).sum())},
        "linear_r2_torques": {
            "the change (two frames)": round(linear(change, u, train), 3),
            "the change and the one before (three frames)": round(linear(np.c_[change, before], u, train), 3),
            "three frames, the changes also times the pose's cos and sin": round(
                linear(np.c_[change, before, by_pose(change), by_pose(before), pose], u, train), 3
            ),
        },
        "mlp_r2_torques": {
            "two frames (the pose as cos, sin; the change)": round(mlp(np.c_[pose, change], u, train, args.steps), 3),
            "three frames (also the change before)": round(mlp(np.c_[pose, change, before], u, train, args.steps), 3),
        },
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""`clasp gen-data --dataset pusht`: PushT episodes written as a LeRobot v3.0 dataset, with the schema
of LeRobot's own `pusht` data (`observation.image` video, `observation.state` = the agent's
position, `action` = the commanded target position, `next.reward`, `next.done`, `next.success`, fps
10) with the T block's pose per frame as `observation.environment_state` (x, y, angle), so that
`clasp train --dataset lerobot` reads it as it reads a downloaded one, and lerobot reads it as its
own. Every episode is a pure function of (seed, index); the last `n_test`
episodes are the dataset's "test" split.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from clasp_cli.data.lerobot_write import write_v3
from clasp_cli.data.staging import SYNTHETIC_MARK, render_pool, staged_out
from clasp_cli.media import write_video
from clasp_cli.progress import progress_bar
from clasp_cli.sim.pusht import ENV_STATE, STEP_PX, WORLD_PX, block_moves, explore, make_env

FPS = 10
VIDEO_KEY = "observation.image"
TASK = "Push the T-shaped block onto the T-shaped target."
NAMES = {
    "observation.state": ["x", "y"],
    "action": ["x", "y"],
    ENV_STATE: ["x", "y", "theta"],
}

_ENV: dict = {}


def _episode(task: tuple[int, int, int, int]) -> tuple[int, dict]:
    seed, index, length, size = task
    if "env" not in _ENV:  # one env per worker process
        _ENV["env"] = make_env(size)
    episode_seed = int(np.random.SeedSequence([seed, index]).generate_state(1)[0])
    return index, explore(_ENV["env"], episode_seed, length)


def generate_pusht(
    out: Path,
    n_train: int,
    n_test: int,
    length: int,
    size: int,
    seed: int = 0,
    workers: int = 0,
    preview: int = 0,
    overwrite: bool = False,
    codec: str = "av1",
    show_progress: bool = True,
) -> dict:
    """Roll the exploration policy out in PushT and write the episodes; returns what was made, with
    the fraction of frames in which the T moves and the rendering speed."""
    make_env(size).close()  # gym-pusht is there, or one clear line now
    n = n_train + n_test
    workers = max(1, min(workers or os.cpu_count() or 1, n))
    tasks = [(seed, i, length, size) for i in range(n)]
    episodes: list[dict | None] = [None] * n
    with staged_out(out, overwrite) as tmp:  # a refused --out is said before anything is rendered
        t0 = time.perf_counter()
        with progress_bar("pusht", n * length, unit="frames", enabled=show_progress) as bar:
            if workers == 1:
                for i, ep in map(_episode, tasks):
                    episodes[i] = ep
                    bar.advance(length)
            else:
                with render_pool(workers, __name__) as pool:
                    for i, ep in pool.imap_unordered(_episode, tasks):
                        episodes[i] = ep
                        bar.advance(length)
            _ENV.clear()
        seconds = time.perf_counter() - t0
        moving = np.concatenate([block_moves(e[ENV_STATE]) for e in episodes])
        steps = np.concatenate([np.linalg.norm(np.diff(e["observation.state"], axis=0), axis=1) for e in episodes])
        splits = {"train": f"0:{n_train}", "test": f"{n_train}:{n}"}
        write_v3(tmp, episodes, FPS, VIDEO_KEY, TASK, NAMES, codec, splits)
        summary = {
            "format": "clasp-pusht",
            "seed": seed,
            "episodes": {"train": n_train, "test": n_test},
            "frames_per_episode": length,
            "image_size": size,
            "step_bound_px": {"env_512": STEP_PX, f"image_{size}": round(STEP_PX * size / WORLD_PX, 2)},
            "t_moves_fraction": round(float(moving.mean()), 4),
            "agent_step_px": {"mean": round(float(steps.mean()), 2), "max": round(float(steps.max()), 2)},
        }
        (tmp / SYNTHETIC_MARK).write_text(json.dumps(summary, indent=2) + "\n")
        if preview:
            (tmp / "preview").mkdir()
            for i, e in enumerate(episodes[:preview]):
                write_video(tmp / "preview" / f"episode_{i:03d}.mp4", e["frames"], fps=FPS)
    return {"out": str(out), "dataset": "pusht (LeRobot v3.0)", "frames": n * length, "seconds": round(seconds, 2),
            "frames_per_second": round(n * length / max(seconds, 1e-9), 1), "workers": workers, **summary}  # fmt: skip

"""`clasp gen-data --dataset dmc`: DeepMind Control episodes written as a LeRobot v3.0 dataset, as
`gen-data --dataset pusht` writes PushT: `observation.image` (video), `observation.state` (the joint
angles and velocities), `action` (the torques the step applied), `observation.environment_state`
(the target's place), and in the episodes table each episode's `env_seed`, with which
`suite.load(domain, task, task_kwargs={'random': env_seed}).reset()` gives its first frame.
Every episode is a pure function of (seed, index); the last `n_test` are the "test" split.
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
from clasp_cli.sim.dmc import ACTION_REPEAT, CONTROL_SECONDS, TASKS, DMCWorld, choose_gl, explore

VIDEO_KEY = "observation.image"
ENV_STATE = "observation.environment_state"
AXES = "xyz"


def _names(task: str) -> dict[str, list[str]]:
    """Each feature's component names, for `task`."""
    spec = TASKS[task]
    target = [f"target_{AXES[a]}" for a in spec.target[2]]
    return {"observation.state": list(spec.state), "action": list(spec.action), ENV_STATE: target}


_WORLD: dict = {}


def _made(root: Path) -> dict:
    """What gen-data dmc recorded of a dataset ({} for one it did not make)."""
    try:
        doc = json.loads((Path(root) / SYNTHETIC_MARK).read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) and doc.get("format") == "clasp-dmc" else {}


def dataset_repeat(root: Path) -> int:
    """The action repeat a dataset was made with (gen-data dmc's default where it does not say)."""
    return int(_made(root).get("action_repeat", ACTION_REPEAT))


def dataset_task(root: Path) -> str:
    """The suite task a dataset was made in (reacher-easy where it does not say)."""
    return str(_made(root).get("task", "reacher-easy"))


def episode_seed(seed: int, index: int) -> int:
    """The env seed of episode `index` of a dataset made with `seed`."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def _episode(task: tuple[str, int, int, int, int, int, str]) -> tuple[int, dict, np.ndarray]:
    name, seed, index, length, size, repeat, backend = task
    if "world" not in _WORLD:  # one env (and GL context) per worker process
        _WORLD["world"] = DMCWorld(name, size, repeat, backend)
    world = _WORLD["world"]
    ep, points = explore(world, episode_seed(seed, index), length)
    ep[ENV_STATE] = np.repeat(world.target()[None].astype(np.float32), length, axis=0)
    return index, ep, points


def generate_dmc(
    out: Path,
    task: str,
    n_train: int,
    n_test: int,
    length: int,
    size: int,
    repeat: int | None,
    seed: int = 0,
    workers: int = 0,
    preview: int = 0,
    overwrite: bool = False,
    codec: str = "av1",
    show_progress: bool = True,
) -> dict:
    """Roll random torques out in `task` and write the episodes; returns what was made, with how far
    the task's points (the fingertip; the finger's spinner tip) move a frame and the rendering speed."""
    backend = choose_gl()  # a clear line now where dm_control is missing or MuJoCo cannot render
    repeat = repeat or TASKS[task].repeat
    n = n_train + n_test
    workers = max(1, min(workers or os.cpu_count() or 1, n))
    tasks = [(task, seed, i, length, size, repeat, backend) for i in range(n)]
    episodes: list[dict | None] = [None] * n
    points: list[np.ndarray | None] = [None] * n
    with staged_out(out, overwrite) as tmp:  # a refused --out is said before anything is rendered
        t0 = time.perf_counter()
        with progress_bar(task, n * length, unit="frames", enabled=show_progress) as bar:
            if workers == 1:
                for i, ep, at in map(_episode, tasks):
                    episodes[i], points[i] = ep, at
                    bar.advance(length)
            else:
                with render_pool(workers, __name__) as pool:
                    for i, ep, at in pool.imap_unordered(_episode, tasks):
                        episodes[i], points[i] = ep, at
                        bar.advance(length)
            _WORLD.clear()
        seconds = time.perf_counter() - t0
        moves = np.concatenate([np.linalg.norm(np.diff(at, axis=0), axis=-1) for at in points])  # (frames, points)
        fps = 1.0 / (CONTROL_SECONDS * repeat)
        fps = round(fps) if abs(fps - round(fps)) < 1e-9 else fps  # lerobot's fps is an int where it can be
        splits = {"train": f"0:{n_train}", "test": f"{n_train}:{n}"}
        seeds = {"env_seed": [episode_seed(seed, i) for i in range(n)]}
        write_v3(tmp, episodes, fps, VIDEO_KEY, TASKS[task].text, _names(task), codec, splits, "dm_control", seeds)
        summary = {
            "format": "clasp-dmc",
            "task": task,
            "domain_task": [TASKS[task].domain, TASKS[task].name],
            "seed": seed,
            "episodes": {"train": n_train, "test": n_test},
            "frames_per_episode": length,
            "image_size": size,
            "action_repeat": repeat,
            "control_seconds": CONTROL_SECONDS,
            **{
                f"{name}_px_per_frame": {"mean": round(float(m.mean()), 2), "max": round(float(m.max()), 2)}
                for (name, _, _), m in zip(TASKS[task].points, moves.T, strict=True)
            },
            "gl_backend": backend,
        }
        (tmp / SYNTHETIC_MARK).write_text(json.dumps(summary, indent=2) + "\n")
        if preview:
            (tmp / "preview").mkdir()
            for i, e in enumerate(episodes[n_train : n_train + preview]):
                write_video(tmp / "preview" / f"episode_{n_train + i:03d}.mp4", e["frames"], fps=fps)
    return {"out": str(out), "dataset": f"dmc {task} (LeRobot v3.0)", "frames": n * length, "seconds": round(seconds, 2),
            "frames_per_second": round(n * length / max(seconds, 1e-9), 1), "workers": workers, **summary}  # fmt: skip

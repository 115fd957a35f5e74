"""Servoing measured (paper §4.3, Tables 2 and 4, Fig. 6 right): the final distance to the goal
over the same random episodes for every row."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from clasp_cli.device import resolve_device, threads
from clasp_cli.errors import ClaspError
from clasp_cli.eval.plots import efficiency_figure
from clasp_cli.eval.tables import distance_stats, markdown_table, model_row
from clasp_cli.model.store import checkpoint_name, dmc_checkpoints, load_predictor, packaged
from clasp_cli.perceive.dmc_rulers import task_ruler
from clasp_cli.perceive.pusht import to_px
from clasp_cli.plan.cem import CEMConfig, Planner
from clasp_cli.plan.dmc import checkpoint_repeat, dmc_planner, torque_range
from clasp_cli.plan.features import Features
from clasp_cli.plan.pusht import move_range, pusht_planner
from clasp_cli.plan.servo import angular_distance, episode_setup, held_out_scene, servo
from clasp_cli.progress import progress_iter
from clasp_cli.sim.dmc import DMCWorld, explore
from clasp_cli.sim.pusht import STEP_PX, PushTWorld
from clasp_cli.sim.reacher import Reacher

SERVO_DEFAULTS = ("reacher-baseline", "reacher-clasp", "reacher-agrawal", "reacher-supervised")


@threads(1)  # one plan at a time, each small: one thread (clasp_cli.device.threads)
def evaluate_servo(
    episodes: int, checkpoints: list[str] | None, cfg: CEMConfig, cost: str, device: str, plot: Path | None = None
) -> dict:
    """Table 2: final distance to the goal over the same random episodes for every row."""
    if episodes <= 0:
        raise ClaspError(f"--episodes must be > 0, got {episodes}")
    loaded = [load_predictor(spec, device) for spec in checkpoints or packaged(SERVO_DEFAULTS)]
    ranges = {tuple(doc["action_range_deg"]) for *_, doc in loaded}
    if len(ranges) > 1:
        raise ClaspError(f"the checkpoints were trained on different action ranges: {sorted(ranges)}")
    low, high = ranges.pop()
    sizes = {m.cfg.image_size for m, *_ in loaded}
    if len(sizes) > 1:
        raise ClaspError(f"the checkpoints take different image sizes: {sorted(sizes)}")
    scenes = [held_out_scene(path) for _, _, path, _ in loaded]
    if len({(a, None if s is None else repr(s.describe())) for a, s in scenes}) > 1:
        raise ClaspError("the checkpoints were trained on different scenes (variants); evaluate them separately")
    appearance, source = scenes[0]
    rng = np.random.default_rng(cfg.seed)
    setups = [episode_setup(rng, cfg, (low, high)) for _ in range(episodes)]
    # Its own stream: the plain protocol's episodes stay the same with or without backgrounds.
    backgrounds = (
        np.random.default_rng([cfg.seed, 1]).integers(0, source.pool_size("test"), episodes)
        if source is not None
        else [None] * episodes
    )
    random_u = rng.uniform(low, high, (episodes, cfg.steps)).sum(1)
    rows = [
        {"row": "Start Position", **distance_stats([angular_distance(s, g) for s, g in setups])},
        {
            "row": "Random",
            **distance_stats([angular_distance(s + u, g) for (s, g), u in zip(setups, random_u, strict=True)]),
        },
    ]
    size = sizes.pop()
    with Reacher(appearance, size=size) as env:
        for model, maps, path, doc in loaded:
            planner = Planner(model, maps, Features(cost, model).to(resolve_device(device)).eval(), cfg, (low, high))
            dist, ms = [], []
            for (start, goal), bg in progress_iter(list(zip(setups, backgrounds, strict=True)), checkpoint_name(path)):
                env.set_background(None if bg is None else source.get("test", int(bg), size))
                env.reset(goal)
                goal_img = env.render()
                env.reset(start)
                run = servo(planner, env, goal_img)
                dist.append(angular_distance(run["states"][-1], goal))
                ms += [p.ms for p in run["plans"]]
            row = model_row(checkpoint_name(path), model.cfg, doc.get("labeled"), str(path))
            rows.append({**row, **distance_stats(dist), "ms_per_step": round(float(np.mean(ms)), 2)})
    if plot is not None:
        efficiency_plot(plot, rows, "final distance to the goal (deg)")
    return {
        "notes": [note for *_, doc in loaded for note in doc["notes"]],
        "episodes": episodes,
        "protocol": "start ~ U[0, 360); goal = start + T actions ~ U[range]; distance of the true final angle",
        "measured_by": "the simulator's true angle (no detector)",
        "scene": {
            "arm": appearance.to_dict(),
            "backgrounds": None if source is None else {**source.describe(), "pool": "test"},
        },
        "cost": cost,
        "cem": asdict(cfg),
        "rows": rows,
        "markdown": markdown_table(rows, "final distance"),
    }


def efficiency_plot(path: Path, rows: list[dict], ylabel: str) -> None:
    """Fig. 6 right from table rows: each kind's error against its number of labeled sequences."""
    series: dict[str, list[tuple[int, float, float]]] = {}
    for r in rows:
        if isinstance(r.get("labeled"), int) and "mean" in r:
            series.setdefault(r["kind"], []).append((r["labeled"], r["mean"], r["std"]))
    if not series:
        raise ClaspError("--plot needs rows with a known number of labeled sequences")
    efficiency_figure(path, series, ylabel)


PUSHT_SERVO_DEFAULTS = ("pusht-clasp", "pusht-semi", "pusht-supervised")


@threads(1)  # one plan at a time, each small: one thread (clasp_cli.device.threads)
def evaluate_servo_pusht(episodes: int, checkpoints: list[str] | None, cfg: CEMConfig, device: str) -> dict:
    """Servoing in PushT over the same random episodes for every row: the env's start for a seed,
    a goal where T random moves of the data's sizes take the agent from it, and the final distance
    of the true agent position to the goal's (env px; the T, pushed or not, is not scored)."""
    if episodes <= 0:
        raise ClaspError(f"--episodes must be > 0, got {episodes}")
    loaded = [load_predictor(spec, device) for spec in checkpoints or packaged(PUSHT_SERVO_DEFAULTS)]
    for *_, doc in loaded:
        move_range(doc)  # PushT checkpoints only, before any episode is run
    sizes = {m.cfg.image_size for m, *_ in loaded}
    if len(sizes) > 1:
        raise ClaspError(f"the checkpoints take different image sizes: {sorted(sizes)}")
    size = sizes.pop()
    seeds = np.random.default_rng(cfg.seed).integers(0, 2**31 - 1, episodes).tolist()
    rng = np.random.default_rng([cfg.seed, 1])
    with PushTWorld(size) as world:
        setups = []  # (seed, start, goal position, goal frame)
        for s in seeds:
            world.reset(s)
            start = world.state
            world.wander(s, cfg.steps)
            setups.append((s, start, world.state, world.render()))
        random_final = []
        for s, *_ in setups:
            world.reset(s)
            for _ in range(cfg.steps):
                heading = rng.uniform(0, 2 * np.pi)
                world.command(np.array([np.cos(heading), np.sin(heading)]) * STEP_PX * rng.uniform(0.3, 1.0))
            random_final.append(world.state)
        rows = [
            {"row": "Start Position", **distance_stats([float(np.linalg.norm(g - st)) for _, st, g, _ in setups])},
            {
                "row": "Random",
                **distance_stats(
                    [float(np.linalg.norm(g - f)) for (_, _, g, _), f in zip(setups, random_final, strict=True)]
                ),
            },
        ]
        for model, maps, path, doc in loaded:
            planner = pusht_planner(model, maps, doc, cfg, device)
            dist, ms = [], []
            for s, _, goal, goal_img in progress_iter(setups, checkpoint_name(path)):
                world.reset(s)
                run = servo(planner, world, goal_img)
                dist.append(float(np.linalg.norm(run["states"][-1] - goal)))
                ms += [p.ms for p in run["plans"]]
            row = model_row(checkpoint_name(path), model.cfg, doc.get("labeled"), str(path))
            rows.append({**row, **distance_stats(dist), "ms_per_step": round(float(np.mean(ms)), 2)})
    for r in rows:
        r["mean_model_px"] = round(float(to_px(r["mean"], size)), 3)
        r["of_start"] = round(r["mean"] / rows[0]["mean"], 4)
    return {
        "notes": [note for *_, doc in loaded for note in doc["notes"]],
        "episodes": episodes,
        "protocol": f"the env's start for a seed; goal = where {cfg.steps} random moves take the agent; "
        "distance of the true final agent position to the goal's",
        "measured_by": "the simulator's agent position (env px, 512 across)",
        "cost": "agent (the colour detector's position in the last predicted frame against the goal's)",
        "cem": asdict(cfg),
        "rows": rows,
        "markdown": markdown_table(rows, "final distance", "env px"),
    }


DMC_SERVO_KINDS = ("baseline", "clasp", "supervised")  # the packaged models of the task, by default


@threads(1)  # one plan at a time, each small: one thread (clasp_cli.device.threads)
def evaluate_servo_dmc(
    episodes: int, checkpoints: list[str] | None, cfg: CEMConfig, device: str, task: str = "reacher-easy"
) -> dict:
    """Servoing in a DeepMind Control task over the same episodes for every row: the env's start
    for a seed (the body at rest), the goal the frame that T random torques take it to (an episode as
    gen-data makes them), and the final distance of the true fingertip to the goal's (px). By
    default, the packaged checkpoints of the task."""
    ruler = task_ruler(task)
    loaded = [load_predictor(spec, device) for spec in dmc_checkpoints(checkpoints, task, DMC_SERVO_KINDS)]
    for *_, doc in loaded:
        torque_range(doc)  # DeepMind Control checkpoints only, before any episode is run
    sizes = {m.cfg.image_size for m, *_ in loaded}
    repeats = {checkpoint_repeat(path)[0] for _, _, path, _ in loaded}
    if len(sizes) > 1 or len(repeats) > 1:
        raise ClaspError(
            f"the checkpoints take different image sizes or action repeats: {sorted(sizes)}, {sorted(repeats)}"
        )
    size, repeat = sizes.pop(), repeats.pop()
    seeds = np.random.default_rng(cfg.seed).integers(0, 2**31 - 1, episodes).tolist()

    def tip(state: np.ndarray) -> np.ndarray:
        return ruler.tip_px(np.asarray(state)[:2], size)

    with DMCWorld(task, size, repeat) as world:
        setups = []  # (seed, start fingertip, goal fingertip, goal frame)
        for s in seeds:
            ep, _ = explore(world, s, cfg.steps + 1)
            setups.append((s, tip(ep["observation.state"][0]), tip(ep["observation.state"][-1]), ep["frames"][-1]))
        rng = np.random.default_rng([cfg.seed, 1])
        random_final = []
        for s, *_ in setups:
            world.reset(s)
            for _ in range(cfg.steps):
                world.step(rng.uniform(-1.0, 1.0, 2))
            random_final.append(tip(world.state))
        rows = [
            {"row": "Start Position", **distance_stats([float(np.linalg.norm(g - st)) for _, st, g, _ in setups])},
            {"row": "Random", **distance_stats([float(np.linalg.norm(g[2] - f)) for g, f in zip(setups, random_final, strict=True)])},
        ]  # fmt: skip
        for model, maps, path, doc in loaded:
            planner = dmc_planner(model, maps, doc, cfg, device, task)
            dist, ms = [], []
            for s, _, goal, goal_img in progress_iter(setups, checkpoint_name(path)):
                world.reset(s)
                run = servo(planner, world, goal_img)
                dist.append(float(np.linalg.norm(tip(run["states"][-1]) - goal)))
                ms += [p.ms for p in run["plans"]]
            row = model_row(checkpoint_name(path), model.cfg, doc.get("labeled"), str(path))
            rows.append({**row, **distance_stats(dist), "ms_per_step": round(float(np.mean(ms)), 2)})
    for r in rows:
        r["of_start"] = round(r["mean"] / rows[0]["mean"], 4)
    return {
        "notes": [note for *_, doc in loaded for note in doc["notes"]],
        "episodes": episodes,
        "task": task,
        "action_repeat": repeat,
        "protocol": f"the env's start for a seed, the {ruler.body} at rest; goal = the frame {cfg.steps} random torques "
        "take it to; distance of the true final fingertip to the goal's",
        "measured_by": f"the simulator's joint angles (px of {size}-px frames)",
        "cost": "fingertip (the ruler's, in the last predicted frame against the goal's)",
        "cem": asdict(cfg),
        "rows": rows,
        "markdown": markdown_table(rows, "final distance", "px"),
    }

"""`clasp servo`: plan to a goal image, in the simulated reacher (`--goal`), PushT (`--dataset
pusht`) or DeepMind Control (`--dataset dmc`: the reacher or the finger): read the goal and start
images, decide where the episode starts and how many steps the goal needs, run the planner, write
the executed video and the plan figure."""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from clasp_cli.device import resolve_device, threads
from clasp_cli.errors import ClaspError
from clasp_cli.media import fit_size, label_grid, read_frames, write_image, write_video
from clasp_cli.model.store import dmc_checkpoints, load_predictor
from clasp_cli.perceive.dmc_rulers import task_ruler
from clasp_cli.perceive.pusht import detect_agent, estimate_block_pose, to_px, to_world
from clasp_cli.perceive.reacher import checkpoint_detector, detect_angle
from clasp_cli.plan.cem import CEMConfig, Planner
from clasp_cli.plan.dmc import checkpoint_repeat, dmc_planner, dmc_steps
from clasp_cli.plan.features import Features
from clasp_cli.plan.pusht import move_range, pusht_planner, pusht_steps
from clasp_cli.plan.servo import angular_distance, control_steps, held_out_scene, plan_figure, servo
from clasp_cli.sim.dmc import DMCWorld
from clasp_cli.sim.pusht import PushTWorld
from clasp_cli.sim.reacher import Reacher, wrap_deg


def _what_ran(path: Path, out: Path, plot: Path | None, cost: str, cfg: CEMConfig) -> dict:
    """The JSON's first fields: the checkpoint, what was written, the cost and the planner."""
    return {"checkpoint": str(path), "out": str(out), **({"plot": str(plot)} if plot else {}), "cost": cost,
            "cem": asdict(cfg)}  # fmt: skip


def write_run(run: dict, goal: np.ndarray, out: Path, plot: Path | None) -> None:
    """The executed video, each frame beside the goal and labelled with its step, and with `plot`
    the figure of every replanned trajectory."""
    frames = run["frames"]  # at the model's size, as the goal is
    n = len(frames) - 1
    gap = np.full((frames.shape[1], 2, 3), 255, np.uint8)  # a white line between the two
    cells = [np.concatenate([f, gap, goal], axis=1) for f in frames]
    names = ["start", *(f"step {t}/{n}" for t in range(1, n + 1))]
    write_video(out, np.stack([label_grid(c, [], [name, "goal"], 2) for c, name in zip(cells, names, strict=True)]))
    if plot is not None:
        write_image(plot, plan_figure(run["plans"], run["frames"], goal))


@threads(1)  # small work: one thread (clasp_cli.device.threads)
def servo_files(
    goal: Path,
    start: Path | None,
    start_angle: float | None,
    checkpoint: str | None,
    out: Path,
    plot: Path | None,
    cfg: CEMConfig,
    cost: str,
    device: str,
    background: Path | None = None,
    auto_steps: bool = True,
    auto_horizon: bool = True,
) -> dict:
    """Servo the simulated reacher to a goal image; write the executed video (and the plan figure).

    `background`: the static scene behind the arm (the goal's), for a backgrounds checkpoint.
    `auto_steps`: as many control steps as the goal needs (control_steps) instead of cfg.steps;
    `auto_horizon`: plans that reach the end of them (a goal beyond a shorter horizon looks no nearer
    when the arm moves toward it). The result says whether the goal was `reachable` in the steps taken.
    """
    if start is not None and start_angle is not None:
        raise ClaspError("give --start or --start-angle, not both")
    model, maps, path, doc = load_predictor(checkpoint, device)
    size = model.cfg.image_size
    notes = list(doc["notes"])
    goal_img = fit_size(read_frames(goal)[-1:], size, "goal", notes)[0]
    method = checkpoint_detector(path) or "edges"
    appearance, source = held_out_scene(path)
    scene = None
    if background is not None:
        scene = fit_size(read_frames(background)[:1], size, "background", notes)[0]
    elif source is not None:
        notes.append(
            "the checkpoint was trained on textured backgrounds; the simulated scene is the plain one "
            "(pass --background IMAGE, the goal's)"
        )
    goal_angle = float(detect_angle(goal_img, method, require_arm=True))
    if np.isnan(goal_angle):
        raise ClaspError(f"no arm detected in the goal {goal}: servo plans to the arm it shows")
    if start is not None:
        start_angle = float(
            detect_angle(fit_size(read_frames(start)[-1:], size, "start", notes)[0], method, require_arm=True)
        )
        if np.isnan(start_angle):
            raise ClaspError(f"no arm detected in the start image {start}: give --start-angle instead")
    elif start_angle is None:
        start_angle = float(np.random.default_rng(cfg.seed).uniform(0, 360))
        notes.append(f"random start angle {start_angle:.1f}° (seed {cfg.seed})")
    low, high = doc["action_range_deg"]
    # The reacher turns counter-clockwise only.
    needed = float(wrap_deg(goal_angle - start_angle))
    if auto_steps:
        cfg = replace(cfg, steps=control_steps(needed, high))
    if auto_horizon:
        cfg = replace(cfg, horizon=cfg.steps)
    reachable = needed <= cfg.steps * high + 1e-6
    if reachable is False:
        notes.append(
            f"the goal is {needed:.1f}° counter-clockwise of the start; {cfg.steps} steps of at most "
            f"{high:g}° reach {cfg.steps * high:g}°: it cannot be reached, planned toward it"
        )
    planner = Planner(model, maps, Features(cost, model).to(resolve_device(device)).eval(), cfg, (low, high))
    with Reacher(appearance, size=size, background=scene) as env:
        env.reset(start_angle)
        run = servo(planner, env, goal_img)
    write_run(run, goal_img, out, plot)
    final = run["states"][-1]
    start_distance, final_distance = angular_distance(start_angle, goal_angle), angular_distance(final, goal_angle)
    if final_distance > start_distance:
        notes.append(
            f"the arm ended farther from the goal than it started ({final_distance:.1f}° > {start_distance:.1f}°)"
        )
    return {
        **_what_ran(path, out, plot, cost, cfg),
        "start_angle": round(start_angle, 3),
        "goal_angle": round(goal_angle, 3),
        "reachable": reachable,
        "actions": [round(p.action, 3) for p in run["plans"]],
        "angles": [round(a, 3) for a in run["states"]],
        "final_angle": round(final, 3),
        "start_distance_deg": round(start_distance, 3),
        "final_distance_deg": round(final_distance, 3),
        "ended_farther": final_distance > start_distance,
        "plan_cost_per_step": [round(p.cost, 6) for p in run["plans"]],  # cosine distance of the best plan
        "ms_per_step": round(float(np.mean([p.ms for p in run["plans"]])), 2),
        "notes": notes,
    }


def start_scene(start: Path, size: int, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The agent's position and the T's pose (env units) that a start image shows."""
    frame = fit_size(read_frames(start)[-1:], size, "start", notes)[0]
    agent = detect_agent(frame[None])[0]
    if not np.isfinite(agent).all():
        raise ClaspError(f"no agent (the blue disc) found in the start image {start}: give --seed S instead")
    pose = estimate_block_pose(frame)
    if pose is None:
        raise ClaspError(f"no T block (grey) found in the start image {start}: give --seed S instead")
    return to_world(agent, size), pose


def _rounded(v: np.ndarray) -> list[float]:
    """Env px to two decimals, from float64 (float32 values print with their binary noise)."""
    return np.round(np.asarray(v, np.float64), 2).tolist()


@threads(1)  # small work: one thread (clasp_cli.device.threads)
def servo_pusht_files(
    goal: Path,
    start: Path | None,
    seed: int,
    checkpoint: str | None,
    out: Path,
    plot: Path | None,
    cfg: CEMConfig,
    device: str,
    auto_steps: bool = True,
    auto_horizon: bool = True,
) -> dict:
    """Servo the agent to where the goal image shows it, from the start image's scene (the agent
    and the T where it shows them) or else the env's start for `seed`; write the executed video
    (and the plan figure). `auto_steps`/`auto_horizon`: as many control steps as the distance
    needs, each plan reaching the end of them."""
    model, maps, path, doc = load_predictor(checkpoint or "pusht-clasp", device)
    size = model.cfg.image_size
    notes = list(doc["notes"])
    goal_img = fit_size(read_frames(goal)[-1:], size, "goal", notes)[0]
    goal_px = detect_agent(goal_img[None])[0]
    if not np.isfinite(goal_px).all():
        raise ClaspError(f"no agent (the blue disc) found in the goal image {goal}")
    goal_pos = to_world(goal_px, size)
    planner_cfg = cfg
    scene = None if start is None else start_scene(start, size, notes)
    with PushTWorld(size) as world:
        if scene is None:
            world.reset(seed)
        else:
            world.reset_to(*scene)
        origin = world.state
        distance = float(np.linalg.norm(goal_pos - origin))
        if auto_steps:
            planner_cfg = replace(planner_cfg, steps=pusht_steps(distance, move_range(doc)[1]))
        if auto_horizon:
            planner_cfg = replace(planner_cfg, horizon=planner_cfg.steps)
        run = servo(pusht_planner(model, maps, doc, planner_cfg, device), world, goal_img)
    write_run(run, goal_img, out, plot)
    final = np.asarray(run["states"][-1], np.float64)
    final_distance = float(np.linalg.norm(final - goal_pos))
    if final_distance > distance:
        notes.append(
            f"the agent ended farther from the goal than it started ({final_distance:.1f} > {distance:.1f} env px)"
        )
    return {
        **_what_ran(path, out, plot, "agent", planner_cfg),
        **({"start": str(start)} if start else {"seed": seed}),
        "start_position": _rounded(origin),
        "goal_position": _rounded(goal_pos),
        "moves": [_rounded(p.action) for p in run["plans"]],
        "positions": [_rounded(s) for s in run["states"]],
        "start_distance": round(distance, 2),
        "final_distance": round(final_distance, 2),
        "final_distance_px": round(float(np.linalg.norm(to_px(final - goal_pos, size))), 3),
        "ended_farther": final_distance > distance,
        "units": f"env px (512 across); _px: the model's {size}-px frames",
        "ms_per_step": round(float(np.mean([p.ms for p in run["plans"]])), 2),
        "notes": notes,
    }


@threads(1)  # small work: one thread (clasp_cli.device.threads)
def servo_dmc_files(
    goal: Path,
    start: Path | None,
    seed: int,
    checkpoint: str | None,
    out: Path,
    plot: Path | None,
    cfg: CEMConfig,
    device: str,
    task: str = "reacher-easy",
    auto_steps: bool = True,
    auto_horizon: bool = True,
) -> dict:
    """Servo a DeepMind Control task's body (the reacher's arm, the finger) until its fingertip is
    where the goal image shows it, from the env's start for `seed` (the target's place and the
    body's), with the driven joints put where the start image shows them, at rest, when one is
    given; write the executed video (and the plan figure)."""
    ruler = task_ruler(task)
    spec = checkpoint or dmc_checkpoints(None, task, ("clasp",))[0]
    model, maps, path, doc = load_predictor(spec, device)
    size = model.cfg.image_size
    notes = list(doc["notes"])
    goal_img = fit_size(read_frames(goal)[-1:], size, "goal", notes)[0]
    goal_q = ruler.read(goal_img[None])[0]
    if not np.isfinite(goal_q).all():
        raise ClaspError(f"no {task} {ruler.body} found in the goal image {goal}")
    goal_tip = ruler.tip_px(goal_q, size)
    repeat, note = checkpoint_repeat(path)
    notes += [note] if note else []
    planner_cfg = cfg
    with DMCWorld(task, size, repeat) as world:
        world.reset(seed)
        if start is not None:
            start_q = ruler.read(fit_size(read_frames(start)[-1:], size, "start", notes)[0][None])[0]
            if not np.isfinite(start_q).all():
                raise ClaspError(f"no {task} {ruler.body} found in the start image {start}: give --seed S instead")
            state = world.state
            state[:2], state[len(state) // 2 :] = start_q, 0.0  # the driven joints as shown, everything at rest
            world.set_state(state)
            notes.append(
                f"the {ruler.body} is put where the start image shows it, at rest; the rest of the scene is seed {seed}'s"
            )
        origin = world.state
        distance = float(np.linalg.norm(ruler.tip_px(origin[:2], size) - goal_tip))
        if auto_steps:
            planner_cfg = replace(planner_cfg, steps=dmc_steps(distance, size))
        if auto_horizon:
            planner_cfg = replace(planner_cfg, horizon=planner_cfg.steps)
        run = servo(dmc_planner(model, maps, doc, planner_cfg, device, task), world, goal_img)
    write_run(run, goal_img, out, plot)
    final = np.asarray(run["states"][-1], np.float64)
    final_distance = float(np.linalg.norm(ruler.tip_px(final[:2], size) - goal_tip))
    if final_distance > distance:
        notes.append(
            f"the fingertip ended farther from the goal than it started ({final_distance:.2f} > {distance:.2f} px)"
        )
    return {
        **_what_ran(path, out, plot, "fingertip", planner_cfg),
        "task": task,
        "seed": seed,
        **({"start": str(start)} if start else {}),
        "action_repeat": repeat,
        "goal_joints_rad": np.round(goal_q, 4).tolist(),
        "start_state": np.round(origin, 4).tolist(),
        "torques": [np.round(np.asarray(p.action, np.float64), 4).tolist() for p in run["plans"]],
        "final_state": np.round(final, 4).tolist(),
        "start_distance_px": round(distance, 3),
        "final_distance_px": round(final_distance, 3),
        "ended_farther": final_distance > distance,
        "units": f"fingertip distances in px of {size}-px frames; state: joint angles (rad), velocities (rad/s)",
        "ms_per_step": round(float(np.mean([p.ms for p in run["plans"]])), 2),
        "notes": notes,
    }

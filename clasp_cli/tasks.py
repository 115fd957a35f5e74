"""What the CLI's model commands do, with files in and files out (the CLI only parses)."""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
import torch

from clasp_cli.data.actions import check_range, check_vector_range, parse_actions
from clasp_cli.data.bair import BairDataset
from clasp_cli.data.dataset import ReacherDataset, open_dataset
from clasp_cli.device import resolve_device
from clasp_cli.errors import ClaspError
from clasp_cli.eval.angle import angle_diff, detect_angle, detect_angles, detector_for
from clasp_cli.eval.latent import latent_report, to_tensor
from clasp_cli.eval.plots import efficiency_figure, pca_figure
from clasp_cli.features import Features
from clasp_cli.media import read_frames, write_image, write_video
from clasp_cli.model.checkpoint import load_model, read_config
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.maps import ActionMaps, MapFit, fit_maps, load_maps, map_errors, save_maps
from clasp_cli.packaged import resolve_checkpoint
from clasp_cli.predict import PredictionTask, predict
from clasp_cli.progress import progress_iter
from clasp_cli.servo import CEMConfig, Planner, angular_distance, episode_setup, plan_figure, servo
from clasp_cli.sim.backgrounds import BackgroundSource, source_from_manifest
from clasp_cli.sim.reacher import Appearance, Reacher, wrap_deg
from clasp_cli.transplant import transplant, transplant_eval


def fit_size(frames: np.ndarray, size: int, what: str, notes: list[str]) -> np.ndarray:
    """Resize frames to the model's size (area interpolation), noting it for the user."""
    h, w = frames.shape[1:3]
    if (h, w) == (size, size):
        return frames
    notes.append(f"{what} resized from {w}x{h} to {size}x{size}")
    return np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in frames])


def _rounded(values: np.ndarray) -> list[float | None]:
    return [None if np.isnan(a) else round(float(a), 3) for a in np.asarray(values, dtype=np.float64)]


def checkpoint_name(path: Path) -> str:
    """A checkpoint's name in tables: its folder, or the run folder of a run's last/."""
    return path.parent.name if path.name == "last" else path.name


def load(checkpoint: str | Path | None, device: str, need: str = "") -> tuple[CLASP, Path]:
    """A model from a checkpoint path or packaged name; `need` names what the command needs of it
    ("latent": a posterior over z, "video": a decoder)."""
    path = resolve_checkpoint(checkpoint)
    model, _ = load_model(path, resolve_device(device))
    if need == "latent" and model.cfg.labeled:
        raise ClaspError(f"checkpoint {path} is a labeled baseline: it has no latent z to transplant or map")
    if need == "video" and model.cfg.forward_inverse:
        raise ClaspError(f"checkpoint {path} is the forward/inverse model: it predicts features, not video")
    return model, path


def checkpoint_detector(path: Path) -> str | None:
    """The angle detector for what a checkpoint was trained on; None for BAIR (no angle)."""
    return detector_for(read_config(path)["data"].get("variant", "plain"))


def transplant_files(
    donor: Path, recipient: Path, checkpoint: str | None, out: Path, side_by_side: bool, device: str
) -> dict:
    """Transplant a donor video's motion onto a recipient; write the video, return its JSON."""
    model, path = load(checkpoint, device, "latent")
    size = model.cfg.image_size
    notes: list[str] = []
    d = fit_size(read_frames(donor), size, "donor", notes)
    if len(d) < 2:
        raise ClaspError(f"donor {donor} has {len(d)} frame; a motion needs at least 2")
    r = fit_size(read_frames(recipient), size, "recipient", notes)
    result = transplant(model, d[None], r[None])[0]
    video = np.concatenate([r[-1:], result])  # the recipient's starting frame, then one per donor step
    if side_by_side:
        video = np.concatenate([d, video], axis=2)
    write_video(out, video)
    doc = {"checkpoint": str(path), "out": str(out), "frames": int(len(video))}
    method = checkpoint_detector(path)
    if method is not None:
        angles = detect_angles(np.concatenate([r[-1:], result]), method)
        donor_angles = detect_angles(d, method)
        doc.update(
            detector=method,
            angles=_rounded(angles),
            rotation_per_step=_rounded(angle_diff(angles[1:], angles[:-1])),
            donor_rotation_per_step=_rounded(angle_diff(donor_angles[1:], donor_angles[:-1])),
        )
    return {**doc, "notes": notes}


def evaluate_transplant(
    data: Path, checkpoints: list[str | None], n: int, plot: Path | None, device: str, donors: str = "test"
) -> dict:
    """The model issue's bars on a dataset's test split: latent structure and transplant error.
    `donors` 'train': the motion comes from training sequences (other arm shapes, backgrounds)."""
    ds = ReacherDataset(data)
    test = ds.split("test")
    donor_split = ds.split(donors) if donors != "test" else None
    if n <= 0:
        raise ClaspError(f"--sequences must be > 0, got {n}")
    results, panels = {}, []
    for spec in checkpoints:
        model, path = load(spec, device, "latent")
        check_size(ds, model, path)
        rep, pcs, u = latent_report(model, test, n=1000)
        tr = transplant_eval(model, test, n=n, steps=min(10, ds.seq_len - 1), donor_split=donor_split)
        name = checkpoint_name(path)
        results[name] = {"checkpoint": str(path), "composable": model.cfg.composable, "latent": rep, "transplant": tr}
        panels.append((f"{name}: PC1 {rep['pca_var_ratio'][0]:.0%} var, |r| with u {rep['pc1_pearson_u']:.2f}", pcs, u))
    if plot is not None:
        lo, hi = ds.manifest["action_range_deg"]
        pca_figure(plot, panels, (lo, hi))
    return {
        "data": str(data),
        "split": "test",
        "donors": donors,
        "detector": test.detector,
        "sequences": n,
        "models": results,
        **({"plot": str(plot)} if plot else {}),
    }


def check_size(ds: ReacherDataset, model: torch.nn.Module, path: Path) -> None:
    """A checkpoint must take the dataset's frame size."""
    if model.cfg.image_size != ds.image_size:
        raise ClaspError(f"checkpoint {path} is for {model.cfg.image_size}px frames, the dataset has {ds.image_size}px")


def _sequence_latents(model: CLASP, frames: np.ndarray, batch: int = 50) -> np.ndarray:
    """Posterior means of every consecutive pair of (N, T, S, S, 3) sequences: (N, T-1, z_dim)."""
    device = next(model.parameters()).device
    out = [model.posterior_means(to_tensor(frames[i : i + batch], device)) for i in range(0, len(frames), batch)]
    return torch.cat(out).cpu().numpy()


def fit_map_files(
    checkpoint: str | None, data: Path, labeled: int, out: Path | None, heldout: int, fit: MapFit, device: str
) -> dict:
    """Fit MLP_lat and MLP_act on `labeled` training sequences of a frozen model; save them."""
    model, path = load(checkpoint, device)
    if model.cfg.labeled:
        raise ClaspError(f"checkpoint {path} is a labeled baseline: it takes actions directly and needs no map")
    ds = open_dataset(data, read_config(path)["data"].get("dataset", "reacher"))
    check_size(ds, model, path)
    train, test = ds.split("train"), ds.split("test")
    if not 1 <= labeled <= len(train):
        raise ClaspError(f"--labeled must be between 1 and the {len(train)} training sequences, got {labeled}")
    heldout = min(heldout, len(test))
    if heldout < 1:
        raise ClaspError("the dataset's test split is empty: the held-out error needs test sequences")
    target = Path(out) if out is not None else path
    if out is not None and target.exists():
        raise ClaspError(f"--out {target} already exists; remove it, or leave --out out to fit in place")
    t0 = time.perf_counter()
    # The video model is frozen: latents are computed once, without gradients, and only the maps train.
    z = _sequence_latents(model, np.asarray(train.frames[:labeled]))
    # one (z, u) pair per transition; u is a number (reacher) or a vector (BAIR's move)
    u = np.asarray(train.actions[:labeled])
    u = u.reshape(-1, *u.shape[2:])
    maps = fit_maps(z.reshape(-1, z.shape[-1]), u, fit)
    z_te = _sequence_latents(model, np.asarray(test.frames[:heldout]))
    u_te = np.asarray(test.actions[:heldout])
    errors = map_errors(maps, z_te.reshape(-1, z_te.shape[-1]), u_te.reshape(-1, *u_te.shape[2:]))
    described = ds.describe()
    info = {
        "labeled": labeled,
        "data": {k: described.get(k) for k in ("root", "dataset", "variant", "sha256")},
        **(
            {"action_range_deg": described["action_range_deg"]}
            if "action_range_deg" in described
            # a vector action's trained range: per-component extremes of the labeled moves
            else {"action_range": [u.min(0).round(6).tolist(), u.max(0).round(6).tolist()]}
        ),
        "fit": asdict(fit),
        "train_errors": map_errors(maps, z.reshape(-1, z.shape[-1]), u),
        "heldout": {"sequences": heldout, **errors},
    }
    if out is None:
        save_maps(path, maps, info)
    else:
        copy_checkpoint(path, target, lambda folder: save_maps(folder, maps, info))
    return {"checkpoint": str(path), "out": str(target), **info, "seconds": round(time.perf_counter() - t0, 2)}


def copy_checkpoint(src: Path, dst: Path, add: Callable[[Path], None]) -> None:
    """Copy a checkpoint's model files (not a run's optimizer state or an old map) to a new folder,
    let `add` write into it, and only then give it its name: a failure leaves nothing behind."""
    skip = {"optimizer.safetensors", "trainer.json", "map.json", "map.safetensors"}
    tmp = dst.with_name(f".{dst.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        for f in Path(src).iterdir():
            if f.is_file() and f.name not in skip:
                shutil.copy(f, tmp / f.name)
        add(tmp)
        os.replace(tmp, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def load_predictor(
    checkpoint: str | Path | None, device: str, need: str = ""
) -> tuple[CLASP, ActionMaps | None, Path, dict]:
    """A model, its action map (None for the labeled baselines), its path and the trained action range."""
    model, path = load(checkpoint, device, need)
    if model.cfg.labeled:
        doc = read_config(path)
        low, high = doc["data"]["action_range_deg"]
        labeled = doc["train"].get("labeled") or doc["data"].get("counts", {}).get("train", "all")
        return model, None, path, {"action_range_deg": [low, high], "labeled": labeled}
    maps, doc = load_maps(path, resolve_device(device))
    return model, maps, path, doc


def predict_files(
    start: Path,
    actions_spec: str,
    checkpoint: str | None,
    out: Path,
    truth: Path | None,
    device: str,
) -> dict:
    """Predict the video of an action sequence from a start image or video; write it, return its JSON."""
    model, maps, path, doc = load_predictor(checkpoint, device, "video")
    u = parse_actions(actions_spec, maps.u_dim if maps is not None else 1)
    if "action_range" in doc:  # a vector action (BAIR)
        check_vector_range(u, *doc["action_range"])
    else:
        check_range(u, *doc["action_range_deg"])
    size = model.cfg.image_size
    frames = read_frames(start)
    if frames.shape[1:3] != (size, size):
        raise ClaspError(
            f"start {start} is {frames.shape[2]}x{frames.shape[1]}; the model takes {size}x{size} frames "
            f"(resize it, or use a checkpoint trained at that size)"
        )
    notes = []
    # The supervised model needs the actions between conditioning frames, which a video does not carry.
    keep = 1 if model.cfg.supervised else model.cfg.n_cond
    if len(frames) > keep:
        notes.append(f"conditioned on the last {keep} of the start's {len(frames)} frames")
        frames = frames[-keep:]
    truth_frames = None
    if truth is not None:
        truth_frames = read_frames(truth)
        if truth_frames.shape[1:3] != (size, size) or len(truth_frames) < len(u) + 1:
            raise ClaspError(
                f"--side-by-side {truth} must hold at least {len(u) + 1} {size}x{size} frames "
                f"(the start frame, then one per action); it has {len(truth_frames)} of "
                f"{truth_frames.shape[2]}x{truth_frames.shape[1]}"
            )
        truth_frames = truth_frames[: len(u) + 1]
    pred = predict(model, maps, frames[None], u[None])[0]
    video = np.concatenate([frames[-1:], pred])  # the starting state, then one frame per action
    result = {
        "checkpoint": str(path),
        "out": str(out),
        "frames": int(len(video)),
        "actions": np.round(u, 6).tolist(),
        "notes": notes,
    }
    method = checkpoint_detector(path)
    if method is not None:
        angles = detect_angles(video, method)
        rotation = angle_diff(angles[1:], angles[:-1])
        result.update(
            detector=method,
            angles=_rounded(angles),
            rotation_per_step=_rounded(rotation),
            rotation_error_per_step=_rounded(np.abs(angle_diff(rotation, u))),
        )
    if truth_frames is not None:
        if method is not None:
            true_angles = detect_angles(truth_frames, method)
            result["truth_angles"] = _rounded(true_angles)
            result["angle_error"] = _rounded(np.abs(angle_diff(angles, true_angles)))
        video = np.concatenate([truth_frames, video], axis=2)
    write_video(out, video)
    return result


def bair_prediction_videos(
    data: Path, checkpoints: list[str] | None, n: int, n_cond: int, n_future: int, videos: Path, device: str
) -> dict:
    """BAIR's Table 1 needs annotated end-effector positions: write, per test sequence, the true
    frames and each checkpoint's prediction from the true moves (the last conditioning frame first),
    and an annotation template to fill in for `clasp predict --annotations`."""
    if not checkpoints:
        raise ClaspError("BAIR has no packaged checkpoint: pass --checkpoint (a model trained with --dataset bair)")
    test = BairDataset(data).split("test")
    if not 1 <= n <= len(test):
        raise ClaspError(f"--sequences must be between 1 and the {len(test)} test sequences, got {n}")
    end = n_cond + n_future
    if n_cond < 1 or end > test.frames.shape[1]:
        raise ClaspError(f"{n_cond} conditioning + {n_future} predicted frames do not fit 30-frame trajectories")
    loaded = [load_predictor(spec, device, "video") for spec in checkpoints]
    videos.mkdir(parents=True, exist_ok=True)
    template: dict[str, dict] = {}
    names = [checkpoint_name(path) for _, _, path, _ in loaded]
    for i in progress_iter(range(n), "predicting"):
        frames = test.frames[i, :end]
        entry = {"truth": [None] * (n_future + 1)}
        write_video(videos / f"seq_{i:03d}_truth.mp4", frames[n_cond - 1 :])
        for (model, maps, _, _), name in zip(loaded, names, strict=True):
            pred = predict(model, maps, frames[None, :n_cond], test.actions[i, n_cond - 1 : end - 1][None])[0]
            write_video(videos / f"seq_{i:03d}_{name}.mp4", np.concatenate([frames[n_cond - 1 : n_cond], pred]))
            entry[name] = [None] * (n_future + 1)
        template[str(i)] = entry
    tpl = videos / "annotations.json"
    tpl.write_text(
        json.dumps({"frames": "the last conditioning frame, then one per predicted frame", "sequences": template})
        + "\n"
    )
    return {"data": str(data), "sequences": n, "rows": names, "videos": str(videos), "annotation_template": str(tpl)}


PREDICT_DEFAULTS = ("reacher-baseline", "reacher-clasp", "reacher-supervised")


def evaluate_predict(
    data: Path, checkpoints: list[str] | None, n: int, n_cond: int, n_future: int, device: str, seed: int = 0
) -> dict:
    """Table 1 on a dataset's test split: Start State, Random, then one row per checkpoint."""
    ds = ReacherDataset(data)
    task = PredictionTask(ds.split("test"), n, n_cond, n_future)
    low, high = ds.manifest["action_range_deg"]
    rows = [
        {"row": "Start State", **task.start_state()},
        {"row": "Random", **task.random_actions(low, high, seed)},
    ]
    loaded = [load_predictor(spec, device, "video") for spec in checkpoints or packaged(PREDICT_DEFAULTS)]
    for model, _, path, _ in loaded:
        check_size(ds, model, path)  # every checkpoint must fit the data before any row is computed
    for model, maps, path, doc in loaded:
        rows.append(
            {
                "row": checkpoint_name(path),
                "kind": _kind(model),
                "labeled": doc.get("labeled"),
                "checkpoint": str(path),
                **task.model(model, maps),
            }
        )
    return {
        "data": str(data),
        "split": "test",
        "sequences": n,
        "conditioning_frames": n_cond,
        "predicted_frames": n_future,
        "detector": task.method,
        "rows": rows,
        "markdown": markdown_table(rows),
    }


def packaged(names: tuple[str, ...]) -> list[Path]:
    """Those of the named packaged checkpoints that are installed (at least one)."""
    found = []
    for name in names:
        try:
            found.append(resolve_checkpoint(name))
        except ClaspError:
            continue
    if not found:
        raise ClaspError("none of the packaged checkpoints is installed; pass --checkpoint")
    return found


def markdown_table(rows: list[dict], what: str = "error") -> str:
    """Table 1 or 2 as markdown: mean ± std, median and p95 of an angle error (deg)."""
    lines = [f"| Model | labels | {what} (deg, mean ± std) | median | p95 |", "|---|---|---|---|---|"]
    for r in rows:
        name = r["row"] if "kind" not in r else f"{r['row']} ({r['kind']})"
        labels = "" if r.get("labeled") is None else str(r["labeled"])
        if "mean" not in r:
            lines.append(f"| {name} | {labels} | nothing detected | | |")
            continue
        lines.append(f"| {name} | {labels} | {r['mean']:.1f} ± {r['std']:.1f} | {r['median']:.1f} | {r['p95']:.1f} |")
    return "\n".join(lines)


def _goal_image(path: Path, size: int) -> np.ndarray:
    frames = read_frames(path)
    if frames.shape[1:3] != (size, size):
        raise ClaspError(f"{path} is {frames.shape[2]}x{frames.shape[1]}; the model takes {size}x{size} frames")
    return frames[-1]


def held_out_scene(path: Path) -> tuple[Appearance, BackgroundSource | None]:
    """The held-out scene of a checkpoint's training data: the test arm and, for the backgrounds
    variant, the pool of held-out backgrounds that servo episodes draw from."""
    data = read_config(path)["data"]
    appearance = Appearance(**((data.get("appearance") or {}).get("test") or {}))
    source = source_from_manifest(data["backgrounds"]) if data.get("variant") == "backgrounds" else None
    return appearance, source


def servo_files(
    goal: Path,
    start: Path | None,
    start_angle: float | None,
    checkpoint: str | None,
    out: Path,
    plan_out: Path | None,
    cfg: CEMConfig,
    cost: str,
    device: str,
    background: Path | None = None,
) -> dict:
    """Servo the simulated reacher to a goal image; write the executed video (and the plan figure).
    `background`: the static scene behind the arm (that of the goal image), for the backgrounds variant."""
    if start is not None and start_angle is not None:
        raise ClaspError("give --start or --start-angle, not both")
    model, maps, path, doc = load_predictor(checkpoint, device)
    size = model.cfg.image_size
    goal_img = _goal_image(goal, size)
    notes = []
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
    goal_angle = float(detect_angle(goal_img, method))
    if np.isnan(goal_angle):
        notes.append(f"no arm detected in {goal}: planning toward it anyway, no distance reported")
    if start is not None:
        start_angle = float(detect_angle(_goal_image(start, size), method))
        if np.isnan(start_angle):
            raise ClaspError(f"no arm detected in the start image {start}: give --start-angle instead")
    elif start_angle is None:
        start_angle = float(np.random.default_rng(cfg.seed).uniform(0, 360))
        notes.append(f"random start angle {start_angle:.1f}° (seed {cfg.seed})")
    low, high = doc["action_range_deg"]
    if not np.isnan(goal_angle):
        needed = float(wrap_deg(goal_angle - start_angle))  # the reacher turns counter-clockwise only
        if needed > cfg.steps * high:
            notes.append(
                f"the goal is {needed:.1f}° counter-clockwise of the start; {cfg.steps} steps of at most "
                f"{high:g}° reach {cfg.steps * high:g}°: planning toward it"
            )
    planner = Planner(model, maps, Features(cost, model).to(resolve_device(device)).eval(), cfg, (low, high))
    with Reacher(appearance, size=size, background=scene) as env:
        env.reset(start_angle)
        run = servo(planner, env, goal_img)
    figure = plan_figure(run["plans"], run["frames"], goal_img) if plan_out is not None else None
    write_video(out, run["frames"])
    if figure is not None:
        write_image(plan_out, figure)
    final = run["angles"][-1]
    return {
        "checkpoint": str(path),
        "out": str(out),
        **({"plan_out": str(plan_out)} if plan_out else {}),
        "cost": cost,
        "cem": asdict(cfg),
        "start_angle": round(start_angle, 3),
        "goal_angle": None if np.isnan(goal_angle) else round(goal_angle, 3),
        "actions": [round(p.action, 3) for p in run["plans"]],
        "angles": [round(a, 3) for a in run["angles"]],
        "final_angle": round(final, 3),
        "final_distance": None if np.isnan(goal_angle) else round(angular_distance(final, goal_angle), 3),
        "plan_cost_per_step": [round(p.cost, 6) for p in run["plans"]],  # cosine distance of the best plan
        "ms_per_step": round(float(np.mean([p.ms for p in run["plans"]])), 2),
        "notes": notes,
    }


SERVO_DEFAULTS = ("reacher-baseline", "reacher-clasp", "reacher-agrawal", "reacher-supervised")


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
        {"row": "Start Position", **_distance_stats([angular_distance(s, g) for s, g in setups])},
        {
            "row": "Random",
            **_distance_stats([angular_distance(s + u, g) for (s, g), u in zip(setups, random_u, strict=True)]),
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
                dist.append(angular_distance(run["angles"][-1], goal))
                ms += [p.ms for p in run["plans"]]
            rows.append(
                {
                    "row": checkpoint_name(path),
                    "kind": _kind(model),
                    "labeled": doc.get("labeled"),
                    "checkpoint": str(path),
                    **_distance_stats(dist),
                    "ms_per_step": round(float(np.mean(ms)), 2),
                }
            )
    if plot is not None:
        efficiency_plot(plot, rows, "final distance to the goal (deg)")
    return {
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


def _distance_stats(d: list[float]) -> dict:
    a = np.asarray(d)
    return {
        "episodes": int(a.size),
        **{k: round(float(f(a)), 4) for k, f in (("mean", np.mean), ("std", np.std), ("median", np.median))},
        "p95": round(float(np.percentile(a, 95)), 4),
        "per_episode": [round(float(v), 3) for v in a],
    }


def _kind(model: CLASP) -> str:
    if model.cfg.labeled:
        return "supervised" if model.cfg.supervised else "agrawal"
    return "clasp" if model.cfg.composable else "baseline"

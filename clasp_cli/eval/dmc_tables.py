"""DeepMind Control's tables on a dataset's held-out episodes (the reacher's or the finger's, as
gen-data recorded): prediction (Table 1's analogue: the fingertip's position error and the driven
joints' in frames predicted from the true torques), transplant (a donor's z onto a body at rest,
against what the simulator does with the donor's torques from there), and what z carries (the
probes, with the momentum a torque does not say).

Every predicted frame is read by the task's ruler (perceive/dmc_rulers.py); the truth is the
dataset's own `observation.state`. Errors are in px of the model's frames and in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clasp_cli.data.dataset import open_dataset
from clasp_cli.data.dmc import dataset_repeat, dataset_task
from clasp_cli.errors import ClaspError
from clasp_cli.eval.latent import FOLDS, linear_r2, posterior_means, probe_report
from clasp_cli.eval.plots import pca_figure
from clasp_cli.eval.pusht_tables import STRIP_CLIPS, clip_strip, error_stats
from clasp_cli.eval.tables import model_row, model_rows
from clasp_cli.media import write_image
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.inference import predict, transplant
from clasp_cli.model.maps import ActionMaps
from clasp_cli.model.store import check_size, checkpoint_name, dmc_checkpoints, load, load_predictor
from clasp_cli.perceive.dmc_rulers import TaskRuler, task_ruler
from clasp_cli.progress import progress_iter
from clasp_cli.sim.dmc import TASKS, DMCWorld

PREDICT_KINDS = ("baseline", "clasp", "supervised")  # the packaged models of the data's task, by default
TRANSPLANT_KINDS = ("baseline", "clasp")
AT_REST = 1e-6  # rad/s: a clip whose first frame's joints move slower than this starts at rest


@dataclass
class DMCClips:
    """Test clips of one task: frames (N, T, S, S, 3) uint8, torques (N, T-1, 2), state (N, T, the
    joint angles, then their velocities; the two driven joints first), and the task's ruler."""

    frames: np.ndarray
    torques: np.ndarray
    state: np.ndarray
    ruler: TaskRuler

    @property
    def size(self) -> int:
        return int(self.frames.shape[2])

    @property
    def velocities(self) -> np.ndarray:
        """The joints' velocities (N, T, joints)."""
        return self.state[..., self.state.shape[-1] // 2 :]

    def tip_px(self, angles: np.ndarray) -> np.ndarray:
        return self.ruler.tip_px(angles, self.size)

    def read(self, frames: np.ndarray) -> np.ndarray:
        """The driven joints' angles (..., 2) the ruler reads in frames (..., S, S, 3)."""
        flat = frames.reshape(-1, *frames.shape[-3:])
        return self.ruler.read(flat).reshape(*frames.shape[:-3], 2)


def open_dmc(data: Path, size: int, n: int | None = None) -> tuple[object, DMCClips]:
    """A dataset gen-data dmc wrote (its task's torques and joint state) and its first n test clips."""
    task = dataset_task(data)
    ruler, spec = task_ruler(task), TASKS[task]
    ds = open_dataset(data, "lerobot", size, labels="action")
    test = ds.split("test")
    state = np.asarray(test.state)
    if ds.action_dim != len(spec.action) or state.shape[-1] != len(spec.state):
        raise ClaspError(
            f"{data}: not DeepMind Control {task} data ({len(spec.action)} torques, a {len(spec.state)}-number "
            "joint state)"
        )
    n = len(test) if n is None else n
    if not 1 <= n <= len(test):
        raise ClaspError(f"--sequences must be between 1 and the {len(test)} test clips, got {n}")
    clips = DMCClips(np.asarray(test.frames[:n]), np.asarray(test.actions[:n]), state[:n].astype(np.float64), ruler)
    return ds, clips


def _joint_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((a - b + np.pi) % (2 * np.pi) - np.pi))


class PredictionTask:
    """Condition on n_cond true frames, predict n_future from the true torques; measure the fingertip
    the ruler reads against the recorded one. A frame where the ruler sees no arm keeps the last
    conditioning frame's reading (it counts as not having moved)."""

    def __init__(self, clips: DMCClips, n_cond: int, n_future: int) -> None:
        if n_cond < 1 or n_cond + n_future > clips.frames.shape[1]:
            raise ClaspError(
                f"{n_cond} conditioning + {n_future} predicted frames do not fit {clips.frames.shape[1]}-frame clips"
            )
        self.clips, self.k, self.f = clips, n_cond, n_future
        self.true_q = clips.state[:, n_cond : n_cond + n_future, :2]
        self.true_tip = clips.tip_px(self.true_q)
        # What a lost frame counts as: the ruler's reading of the last conditioning frame, the
        # recorded angles where the ruler lost that one too.
        last = clips.read(clips.frames[:, n_cond - 1])
        self.last = np.where(np.isfinite(last), last, clips.state[:, n_cond - 1, :2])
        self.shown: list[np.ndarray] = []

    def _row(self, q: np.ndarray) -> dict:
        lost = ~np.isfinite(q).all(-1)
        q = np.where(lost[..., None], self.last[:, None], q)
        tip = error_stats(np.linalg.norm(self.clips.tip_px(q) - self.true_tip, axis=-1), self.clips.size)
        tip.pop("mean_env_px")
        joints = _joint_error_deg(q, self.true_q)
        names = self.clips.ruler.joints
        return {
            **tip,
            "joint_error_deg": {name: round(float(np.nanmean(joints[..., i])), 3) for i, name in enumerate(names)},
            f"{self.clips.ruler.body}_lost": round(float(lost.mean()), 4),
        }

    def start_state(self) -> dict:
        """Nothing moves: every predicted frame is the last conditioning frame."""
        return self._row(np.repeat(self.clips.state[:, self.k - 1 : self.k, :2], self.f, axis=1))

    def ruler(self) -> dict:
        """The ruler read on the true frames: its own error, the floor of every row."""
        return self._row(self.clips.read(self.clips.frames[:, self.k : self.k + self.f]))

    def predicted(self, model: CLASP, maps: ActionMaps | None, batch: int = 50) -> np.ndarray:
        """A model's predicted frames (N, F, S, S, 3) from the clips' true torques (maps: its
        MLP_lat; None for the supervised model)."""
        k, end, c = self.k, self.k + self.f, self.clips
        preds = []
        for lo in progress_iter(range(0, len(c.frames), batch), "predicting"):
            sl = slice(lo, lo + batch)
            preds.append(predict(model, maps, c.frames[sl, :k], c.torques[sl, k - 1 : end - 1], c.torques[sl, : k - 1]))
        return np.concatenate(preds)

    def model(self, model: CLASP, maps: ActionMaps | None, batch: int = 50) -> dict:
        """A model's row (maps: its MLP_lat; None for the supervised model)."""
        pred = self.predicted(model, maps, batch)
        self.shown.append(pred[:STRIP_CLIPS])
        return self._row(self.clips.read(pred))


def markdown(rows: list[dict], ruler: TaskRuler) -> str:
    """The prediction table: fingertip error (px), joint errors (deg), frames the ruler lost."""
    a, b = ruler.joints
    lines = [
        f"| Model | labels | fingertip error (px, mean ± std) | median | {a} (deg) | {b} (deg) | {ruler.body} lost |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r["row"] if "kind" not in r else f"{r['row']} ({r['kind']})"
        labels = "" if r.get("labeled") is None else str(r["labeled"])
        j = r["joint_error_deg"]
        lines.append(
            f"| {name} | {labels} | {r['mean']:.2f} ± {r['std']:.2f} | {r['median']:.2f} | {j[a]:.1f} | "
            f"{j[b]:.1f} | {100 * r[f'{ruler.body}_lost']:.1f}% |"
        )
    return "\n".join(lines)


def gap_closed(rows: list[dict]) -> float | None:
    """How much of the baseline → supervised gap in fingertip error CLASP closes (first row of each kind)."""
    by_kind: dict[str, float] = {}
    for r in rows:
        if "kind" in r:
            by_kind.setdefault(r["kind"], r["mean"])
    if not {"baseline", "clasp", "supervised"} <= set(by_kind):
        return None
    gap = by_kind["baseline"] - by_kind["supervised"]
    return round((by_kind["baseline"] - by_kind["clasp"]) / gap, 4) if gap > 0 else None


def evaluate_predict_dmc(
    data: Path,
    checkpoints: list[str] | None,
    n: int | None,
    n_cond: int,
    n_future: int,
    device: str,
    strip: Path | None = None,
) -> dict:
    """Table 1 in a DeepMind Control task: Start State, the ruler on the true frames, then one row
    per checkpoint (default: the packaged baseline, CLASP and supervised models of the data's task)."""
    specs = dmc_checkpoints(checkpoints, dataset_task(data), PREDICT_KINDS)
    loaded = [load_predictor(spec, device, "video") for spec in specs]
    size = loaded[0][0].cfg.image_size
    for model, _, path, _ in loaded:
        check_size(size, model, path)
    _, clips = open_dmc(data, size, n)
    task = PredictionTask(clips, n_cond, n_future)
    rows = [{"row": "Start State", **task.start_state()}, {"row": "ruler on the true frames", **task.ruler()}]
    rows += model_rows(loaded, task.model)
    if strip is not None:
        names = [f"{r['row']} ({r['kind']})" for r in rows if "kind" in r]
        write_image(
            strip, clip_strip(clips.frames[:STRIP_CLIPS, n_cond : n_cond + n_future], task.shown, names, "truth")
        )
    return {
        "notes": [note for *_, doc in loaded for note in doc["notes"]],
        "data": str(data),
        "split": "test",
        "clips": len(clips.frames),
        "conditioning_frames": n_cond,
        "predicted_frames": n_future,
        "task": dataset_task(data),
        "units": f"px of {size}-px frames; joint errors in degrees",
        "ruler": clips.ruler.source,
        "gap_closed": gap_closed(rows),
        "rows": rows,
        "markdown": markdown(rows, clips.ruler),
        **({"strip": str(strip)} if strip else {}),
    }


def simulate(world: DMCWorld, state: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """The driven joints' angles (T, 2) the simulator reaches applying `torques` (T, 2) from `state`
    (the world's layout: angles, then velocities)."""
    world.set_state(state)
    out = []
    for u in torques:
        world.step(u)
        out.append(world.state[:2])
    return np.stack(out)


def transplant_pairs(clips: DMCClips, n: int, seed: int) -> list[tuple[int, int]]:
    """n (donor, recipient) pairs of different clips, each recipient's body at rest in its first frame
    (one frame shows no velocity: from rest, the donor's torques say what happens)."""
    rest = np.flatnonzero(np.abs(clips.velocities[:, 0]).max(1) < AT_REST)
    if len(rest) == 0:
        raise ClaspError(f"no test clip starts with the {clips.ruler.body} at rest: transplant needs one as recipient")
    rng = np.random.default_rng(seed)
    pairs = []
    while len(pairs) < n:
        d, r = int(rng.integers(0, len(clips.frames))), int(rng.choice(rest))
        if d != r:
            pairs.append((d, r))
    return pairs


def probe_sets(clips: DMCClips, n: int, seed: int) -> dict:
    """n test transitions (frame pairs t−1 → t, t ≥ 2): the torques, the joint change before them
    (momentum), the pose before (cos, sin of each joint)."""
    rng = np.random.default_rng(seed)
    seqs = rng.integers(0, len(clips.frames), n)
    ts = rng.integers(2, clips.frames.shape[1], n)
    q = clips.state[..., :2]
    return {
        "frames": np.stack([clips.frames[s, t - 1 : t + 1] for s, t in zip(seqs, ts, strict=True)]),
        "torques": clips.torques[seqs, ts - 1].astype(np.float64),
        "previous_motion": q[seqs, ts - 1] - q[seqs, ts - 2],
        "motion": q[seqs, ts] - q[seqs, ts - 1],
        "pose": np.concatenate([np.cos(q[seqs, ts - 1]), np.sin(q[seqs, ts - 1])], 1),
    }


def z_r2(x: np.ndarray, mu: np.ndarray) -> float:
    """Two-fold linear R² of z (n, d) from x, pooled over z's dimensions (weighted by their spread,
    as the PCA is: an unused, nearly constant dimension does not count)."""
    xa = np.concatenate([x, np.ones((len(x), 1))], 1)
    res = tot = 0.0
    for tr, te in FOLDS:
        w, *_ = np.linalg.lstsq(xa[tr], mu[tr], rcond=None)
        res += float(((mu[te] - xa[te] @ w) ** 2).sum())
        tot += float(((mu[te] - mu[te].mean(0)) ** 2).sum())
    return 1.0 - res / max(tot, 1e-12)


def momentum_probes(model: CLASP, mu: np.ndarray, probes: dict) -> dict:
    """What z carries besides the probes of probe_report: linear R² of z from the torques, from the
    previous frame's motion and from both (a z that is the torque is explained by the first alone),
    of the torques from a sample of q(z), and of this frame's joint motion from z."""
    frames = probes["frames"]
    sampled = posterior_means(model, frames, batch=len(frames), reading="sample")  # one draw, seed 0
    u, prev = probes["torques"], probes["previous_motion"]
    return {
        "linear_r2_z_from_torques": round(z_r2(u, mu), 4),
        "linear_r2_z_from_previous_motion": round(z_r2(prev, mu), 4),
        "linear_r2_z_from_both": round(z_r2(np.concatenate([u, prev], 1), mu), 4),
        "linear_r2_torques_from_sample": round(linear_r2(sampled, u), 4),
        "linear_r2_motion_from_z": round(linear_r2(mu, probes["motion"]), 4),
    }


def evaluate_transplant_dmc(
    data: Path,
    checkpoints: list[str] | None,
    n: int,
    plot: Path | None,
    device: str,
    n_future: int = 10,
    seed: int = 0,
    strip: Path | None = None,
) -> dict:
    """A donor clip's z onto a body at rest: the fingertip against where the simulator takes that
    body with the donor's torques; and what z carries on the test clips' transitions."""
    loaded = [
        load(spec, device, "latent") for spec in dmc_checkpoints(checkpoints, dataset_task(data), TRANSPLANT_KINDS)
    ]
    size = loaded[0][0].cfg.image_size
    for model, path in loaded:
        check_size(size, model, path)
    _, clips = open_dmc(data, size)
    if n_future + 1 > clips.frames.shape[1]:
        raise ClaspError(f"{n_future} transplanted frames do not fit {clips.frames.shape[1]}-frame clips")
    pairs = transplant_pairs(clips, n, seed)
    donors, recips = np.array([d for d, _ in pairs]), np.array([r for _, r in pairs])
    world = DMCWorld(dataset_task(data), size, dataset_repeat(data))
    truth = np.stack([simulate(world, clips.state[r, 0], clips.torques[d, :n_future]) for d, r in pairs])
    world.close()
    true_tip = clips.tip_px(truth)
    start = np.repeat(clips.state[recips, :1, :2], n_future, axis=1)
    rows = [{"row": "Start State", **_tip_row(clips, start, true_tip, truth)}]
    probes = probe_sets(clips, min(2000, len(clips.frames) * (clips.frames.shape[1] - 2)), seed)
    panels, strips = [], []
    for model, path in loaded:
        out = np.concatenate(
            [
                transplant(
                    model, clips.frames[donors[i : i + 50], : n_future + 1], clips.frames[recips[i : i + 50], :1]
                )
                for i in progress_iter(range(0, len(pairs), 50), "transplanting")
            ]
        )
        q = clips.read(out)
        lost = ~np.isfinite(q).all(-1)
        q = np.where(lost[..., None], start, q)
        name = checkpoint_name(path)
        mu = posterior_means(model, probes["frames"])
        report, pcs = probe_report(mu, probes["torques"], probes["pose"])
        rows.append(
            {
                **model_row(name, model.cfg, None, str(path)),
                **_tip_row(clips, q, true_tip, truth),
                f"{clips.ruler.body}_lost": round(float(lost.mean()), 4),
                "latent": {**report, **momentum_probes(model, mu, probes)},
            }
        )
        panels += [
            (f"{name}: {joint} torque", pcs, probes["torques"][:, i]) for i, joint in enumerate(clips.ruler.joints)
        ]
        strips.append(out[:STRIP_CLIPS])
    if plot is not None:
        pca_figure(plot, panels, (-1.0, 1.0), unit="torque")
    if strip is not None:
        names = [f"{r['row']} ({r['kind']})" for r in rows if "kind" in r]
        write_image(strip, clip_strip(clips.frames[donors[:STRIP_CLIPS], 1 : n_future + 1], strips, names, "donor"))
    return {
        "data": str(data),
        "task": dataset_task(data),
        "pairs": len(pairs),
        "transplanted_frames": n_future,
        "truth": "the simulator: the recipient's state, the donor's torques",
        "units": f"px of {size}-px frames",
        "probe_pairs": int(len(probes["torques"])),
        "probes": "posterior means; u = the torques; pose = cos, sin of both joints before the step",
        # What the truth allows: z is read from two frames, which show the joints' change, not the
        # velocity before it; the torques follow from that change only as far as these say.
        "linear_r2_torques_from_true_motion": round(linear_r2(probes["motion"], probes["torques"]), 4),
        "linear_r2_torques_from_true_motion_and_previous": round(
            linear_r2(np.concatenate([probes["motion"], probes["previous_motion"]], 1), probes["torques"]), 4
        ),
        "rows": rows,
        "markdown": transplant_markdown(rows),
        **({"plot": str(plot)} if plot else {}),
        **({"strip": str(strip)} if strip else {}),
    }


def _tip_row(clips: DMCClips, q: np.ndarray, true_tip: np.ndarray, truth: np.ndarray) -> dict:
    stats = error_stats(np.linalg.norm(clips.tip_px(q) - true_tip, axis=-1), clips.size)
    stats.pop("mean_env_px")
    return {**stats, "joint_error_deg": round(float(_joint_error_deg(q, truth).mean()), 3)}


def transplant_markdown(rows: list[dict]) -> str:
    """Transplant error and the probes of z, one row per checkpoint."""
    lines = [
        "| Model | transplant fingertip error (px) | linear R² torques | from a sample | k-NN R² pose | "
        "R² z from torques | from previous motion |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lat = r.get("latent") or {}
        keys = ("linear_r2_u", "linear_r2_torques_from_sample", "knn_r2_pose", "linear_r2_z_from_torques",
                "linear_r2_z_from_previous_motion")  # fmt: skip
        cells = " | ".join("" if lat.get(k) is None else f"{lat[k]:.2f}" for k in keys)
        name = r["row"] if "kind" not in r else f"{r['row']} ({r['kind']})"
        lines.append(f"| {name} | {r['mean']:.2f} ± {r['std']:.2f} | {cells} |")
    return "\n".join(lines)

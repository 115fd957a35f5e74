"""PushT's tables, the stand-in for the paper's BAIR column, on a dataset's held-out episodes:
prediction (Table 1's relative position error, of the agent), the T block's predicted motion,
transplant, and what z carries. Every predicted frame is measured by the colour detectors of
perceive/pusht.py; the true positions are the dataset's own (`observation.state`).

Errors are in px of the model's frames (64 px across) and in the env's units (512 across).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clasp_cli.data.clips import ClipDataset
from clasp_cli.data.dataset import open_dataset
from clasp_cli.errors import ClaspError
from clasp_cli.eval.latent import frame_pairs, linear_r2, posterior_means, probe_report
from clasp_cli.eval.plots import pca_figure
from clasp_cli.eval.tables import model_row, model_rows
from clasp_cli.media import label_grid, write_image
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.inference import predict, transplant
from clasp_cli.model.maps import ActionMaps
from clasp_cli.model.store import check_size, checkpoint_name, load, load_predictor, packaged
from clasp_cli.perceive.pusht import detect_agent, detect_block, to_px
from clasp_cli.progress import progress_iter
from clasp_cli.sim.pusht import ENV_STATE, WORLD_PX

PREDICT_DEFAULTS = ("pusht-baseline", "pusht-clasp", "pusht-semi", "pusht-supervised")
TRANSPLANT_DEFAULTS = ("pusht-baseline", "pusht-clasp", "pusht-semi")
# gen-data pusht's T pose (x, y, angle) per frame; datasets made before it was named as lerobot names it.
BLOCK_POSE = (f"{ENV_STATE}[0:3]", "observation.block_pose[0:3]")
PUSHED_PX = 1.0  # a clip whose T's centroid moves more than this (model px) over its future is pushed
MARGIN = 40.0  # env px: a transplanted path must stay this far inside the walls (they stop the agent)
STRIP_CLIPS = 3  # clips a strip shows


@dataclass
class PushTClips:
    """The test clips: frames (N, T, S, S, 3) uint8, the agent's moves (N, T-1, 2) and positions
    (N, T, 2), the env's units."""

    frames: np.ndarray
    moves: np.ndarray
    positions: np.ndarray

    @property
    def size(self) -> int:
        return int(self.frames.shape[2])


def open_pusht(data: Path, size: int, n: int | None = None) -> tuple[ClipDataset, PushTClips]:
    """A PushT dataset (gen-data pusht, or any LeRobot one whose state is the agent's position in a
    512-px world) and the first n clips of its test split (None: all)."""
    ds = open_dataset(data, "lerobot", size)
    if ds.action_dim != 2:
        raise ClaspError(f"{data}: the labels have {ds.action_dim} numbers; PushT's moves have 2 (dx, dy)")
    test = ds.split("test")
    n = len(test) if n is None else n
    if not 1 <= n <= len(test):
        raise ClaspError(f"--sequences must be between 1 and the {len(test)} test clips, got {n}")
    clips = PushTClips(np.asarray(test.frames[:n]), np.asarray(test.actions[:n]), np.asarray(test.state[:n]))
    if not (np.isfinite(clips.moves).all() and np.isfinite(clips.positions).all()):
        raise ClaspError(f"{data}: some test clips have no agent position or move")
    return ds, clips


def error_stats(err: np.ndarray, size: int) -> dict:
    """(N, steps) distances in model px → mean ± std, median, p95, per step, and the mean in env px."""
    e = err.ravel()
    return {
        "mean": round(float(e.mean()), 4),
        "std": round(float(e.std()), 4),
        "median": round(float(np.median(e)), 4),
        "p95": round(float(np.percentile(e, 95)), 4),
        "mean_env_px": round(float(e.mean() * WORLD_PX / size), 3),
        "per_step_mean": [round(float(v), 4) for v in err.mean(0)],
    }


def _relative(found: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, float]:
    """Positions (N, F, 2) detected in predicted frames, relative to the start (N, 2); a frame that
    lost what is sought counts as not having moved. Returns the moves and the fraction lost."""
    lost = ~np.isfinite(found).all(-1)
    rel = found - origin[:, None]
    rel[lost] = 0.0
    return rel, float(lost.mean())


def _origin(frames: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Where the agent starts, (N, 2) px: detected in the true frame (so that the detector's own
    bias cancels in a displacement), the recorded position where it is not seen (at a wall)."""
    found = detect_agent(frames)
    missing = ~np.isfinite(found).all(-1)
    found[missing] = to_px(positions[missing], frames.shape[1])
    return found


def _detect(frames: np.ndarray, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    return fn(frames.reshape(-1, *frames.shape[-3:])).reshape(*frames.shape[:-3], 2)


class PredictionTask:
    """Table 1 in PushT: condition on n_cond true frames, predict n_future from the true moves;
    the error is ‖Δp_pred − Δp_true‖ of the agent, Δp its change since the last conditioning frame."""

    def __init__(self, clips: PushTClips, n_cond: int, n_future: int) -> None:
        if n_cond < 1 or n_cond + n_future > clips.frames.shape[1]:
            raise ClaspError(
                f"{n_cond} conditioning + {n_future} predicted frames do not fit {clips.frames.shape[1]}-frame clips"
            )
        self.clips, self.k, self.f = clips, n_cond, n_future
        s, k, end = clips.size, n_cond, n_cond + n_future
        self.true_dp = to_px(clips.positions[:, k:end] - clips.positions[:, k - 1 : k], s)
        self.origin = _origin(clips.frames[:, k - 1], clips.positions[:, k - 1])
        self.true_block = _detect(clips.frames[:, k - 1 : end], detect_block)  # (N, 1 + F, 2)
        # Clips whose true T is seen in every frame (not pushed partly off the frame), and moves.
        seen = np.isfinite(self.true_block).all((1, 2))
        moved = np.linalg.norm(np.nan_to_num(self.true_block[:, -1] - self.true_block[:, 0]), axis=-1)
        self.pushed = seen & (moved > PUSHED_PX)
        self.seen = seen
        self.shown: list[np.ndarray] = []  # each model's first predicted clips, for the strip

    def _row(self, dp: np.ndarray, block: np.ndarray | None, lost: float = 0.0) -> dict:
        s = self.clips.size
        agent = error_stats(np.linalg.norm(dp - self.true_dp, axis=-1), s)
        row = {**agent, "agent_lost": round(lost, 4)}
        if block is not None:
            err = np.linalg.norm(block - self.true_block[:, 1:], axis=-1)
            row["block"] = {
                "pushed_clips": int(self.pushed.sum()),
                **(error_stats(err[self.pushed], s) if self.pushed.any() else {}),
                "seen_clips_mean": round(float(err[self.seen].mean()), 4) if self.seen.any() else None,
            }
        return row

    def start_state(self) -> dict:
        """Nothing moves: every predicted frame is the last conditioning frame."""
        still = np.repeat(self.true_block[:, :1], self.f, axis=1)
        return self._row(np.zeros_like(self.true_dp), still)

    def random_moves(self, seed: int = 0) -> dict:
        """The agent moved exactly by moves drawn from the test clips' own (other clips, other times)."""
        pool = self.clips.moves.reshape(-1, 2)
        u = pool[np.random.default_rng(seed).integers(0, len(pool), (len(self.true_dp), self.f))]
        return self._row(to_px(np.cumsum(u, axis=1), self.clips.size), None)

    def predicted(self, model: CLASP, maps: ActionMaps | None, batch: int = 50) -> np.ndarray:
        """A model's predicted frames (N, F, S, S, 3) from the true moves (maps: its MLP_lat; None
        for the supervised model)."""
        k, end, c = self.k, self.k + self.f, self.clips
        preds = []
        for lo in progress_iter(range(0, len(c.frames), batch), "predicting"):
            sl = slice(lo, lo + batch)
            preds.append(predict(model, maps, c.frames[sl, :k], c.moves[sl, k - 1 : end - 1], c.moves[sl, : k - 1]))
        return np.concatenate(preds)

    def model(self, model: CLASP, maps: ActionMaps | None) -> dict:
        """A model's row (maps: its MLP_lat; None for the supervised model)."""
        pred = self.predicted(model, maps)
        self.shown.append(pred[:STRIP_CLIPS])
        dp, lost = _relative(_detect(pred, detect_agent), self.origin)
        block = _detect(pred, detect_block)
        gone = ~np.isfinite(block).all(-1)
        block[gone] = np.repeat(self.true_block[:, :1], self.f, axis=1)[gone]
        return self._row(dp, block, lost)


def markdown(rows: list[dict]) -> str:
    """The prediction table: agent error (model px and env px), the T's error on pushed clips."""
    lines = [
        "| Model | labels | agent error (px, mean ± std) | env px | T error, pushed clips (px) | agent lost |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r["row"] if "kind" not in r else f"{r['row']} ({r['kind']})"
        labels = "" if r.get("labeled") is None else str(r["labeled"])
        b = r.get("block") or {}
        block = f"{b['mean']:.2f} ± {b['std']:.2f}" if "mean" in b else ""
        lost = f"{100 * r['agent_lost']:.1f}%" if "agent_lost" in r else ""
        lines.append(
            f"| {name} | {labels} | {r['mean']:.2f} ± {r['std']:.2f} | {r['mean_env_px']:.1f} | {block} | {lost} |"
        )
    return "\n".join(lines)


def evaluate_predict_pusht(
    data: Path,
    checkpoints: list[str] | None,
    n: int,
    n_cond: int,
    n_future: int,
    device: str,
    seed: int = 0,
    strip: Path | None = None,
) -> dict:
    """Table 1 on PushT: Start State, Random, then one row per checkpoint (default: the packaged
    PushT baseline, CLASP and supervised models); with `strip`, the first clips' true frames above
    each model's predictions."""
    loaded = [load_predictor(spec, device, "video") for spec in checkpoints or packaged(PREDICT_DEFAULTS)]
    size = loaded[0][0].cfg.image_size
    for model, _, path, _ in loaded:
        check_size(size, model, path)
    _, clips = open_pusht(data, size, n)
    task = PredictionTask(clips, n_cond, n_future)
    rows = [{"row": "Start State", **task.start_state()}, {"row": "Random", **task.random_moves(seed)}]
    rows += model_rows(loaded, task.model)
    if strip is not None:
        names = [f"{r['row']} ({r['kind']})" for r in rows if "kind" in r]
        truth = clips.frames[:STRIP_CLIPS, n_cond : n_cond + n_future]
        write_image(strip, clip_strip(truth, task.shown, names, "truth"))
    return {
        "notes": [note for *_, doc in loaded for note in doc["notes"]],
        "data": str(data),
        "split": "test",
        "clips": len(clips.frames),
        "conditioning_frames": n_cond,
        "predicted_frames": n_future,
        "units": f"px of {size}-px frames (env px: of the 512-px world)",
        "detector": "colour (perceive/pusht.py)",
        "rows": rows,
        "markdown": markdown(rows),
        **({"strip": str(strip)} if strip else {}),
    }


def transplant_pairs(clips: PushTClips, n_future: int, n: int, seed: int) -> list[tuple[int, int]]:
    """n (donor, recipient) pairs of different clips whose donor path, from the recipient's start,
    stays MARGIN inside the walls (which would stop the agent, whatever the model)."""
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(50 * n):
        d, r = (int(v) for v in rng.integers(0, len(clips.frames), 2))
        path = clips.positions[r, 0] + clips.positions[d, 1 : n_future + 1] - clips.positions[d, 0]
        if d != r and ((path > MARGIN) & (path < WORLD_PX - MARGIN)).all():
            pairs.append((d, r))
            if len(pairs) == n:
                break
    return pairs


def evaluate_transplant_pusht(
    data: Path,
    checkpoints: list[str] | None,
    n: int,
    plot: Path | None,
    device: str,
    n_future: int = 10,
    seed: int = 0,
    strip: Path | None = None,
) -> dict:
    """A donor clip's motion onto another clip's first frame: the agent's displacement error per
    step against the donor's; and what z carries (probes, PCA) on the test clips' transitions."""
    # A transplant reads z from the donor's frames: no map is needed.
    loaded = [load(spec, device, "latent") for spec in checkpoints or packaged(TRANSPLANT_DEFAULTS)]
    size = loaded[0][0].cfg.image_size
    for model, path in loaded:
        check_size(size, model, path)
    ds, clips = open_pusht(data, size)
    pairs = transplant_pairs(clips, n_future, n, seed)
    if not pairs:
        raise ClaspError("no donor/recipient pair keeps the agent inside the walls: the test clips are too few")
    donors = np.array([d for d, _ in pairs])
    recips = np.array([r for _, r in pairs])
    true_dp = to_px(clips.positions[donors, 1 : n_future + 1] - clips.positions[donors, :1], size)
    origin = _origin(clips.frames[recips, 0], clips.positions[recips, 0])
    start = error_stats(np.linalg.norm(true_dp, axis=-1), size)
    rows, panels, strips = [{"row": "Start State", **start}], [], []
    probes = probe_sets(ds, data, size, seed)
    for model, path in loaded:
        out = np.concatenate(
            [
                transplant(
                    model, clips.frames[donors[i : i + 50], : n_future + 1], clips.frames[recips[i : i + 50], :1]
                )
                for i in range(0, len(pairs), 50)
            ]
        )
        dp, lost = _relative(_detect(out, detect_agent), origin)
        name = checkpoint_name(path)
        mu = posterior_means(model, probes["frames"])
        report, pcs = probe_report(mu, probes["moves"], probes["agent"])
        block = probe_report(mu, probes["moves"], probes["block"])[0]
        report = {**report, "knn_r2_block_pose": block["knn_r2_pose"], "linear_r2_block_pose": block["linear_r2_pose"]}
        sampled = posterior_means(model, probes["frames"], reading="sample")
        report["linear_r2_u_from_sample"] = round(linear_r2(sampled, probes["moves"]), 4)
        rows.append(
            {
                **model_row(name, model.cfg, None, str(path)),
                **error_stats(np.linalg.norm(dp - true_dp, axis=-1), size),
                "agent_lost": round(lost, 4),
                "latent": report,
            }
        )
        panels += [(f"{name}: dx", pcs, probes["moves"][:, 0]), (f"{name}: dy", pcs, probes["moves"][:, 1])]
        strips.append(out[:STRIP_CLIPS])
    if plot is not None:
        lim = float(np.abs(probes["moves"]).max())
        pca_figure(plot, panels, (-lim, lim), unit="env px")
    if strip is not None:
        names = [f"{r['row']} ({r['kind']})" for r in rows if "kind" in r]
        write_image(strip, clip_strip(clips.frames[donors[:STRIP_CLIPS], 1 : n_future + 1], strips, names, "donor"))
    return {
        "data": str(data),
        "pairs": len(pairs),
        "transplanted_frames": n_future,
        "units": f"px of {size}-px frames (env px: of the 512-px world)",
        "probe_pairs": int(len(probes["moves"])),
        "probes": "posterior means (from_sample: one draw of q(z)); agent = absolute agent position; "
        "block_pose = the T's x, y, cos, sin",
        "rows": rows,
        "markdown": transplant_markdown(rows),
        **({"plot": str(plot)} if plot else {}),
        **({"strip": str(strip)} if strip else {}),
    }


def probe_sets(ds: ClipDataset, data: Path, size: int, seed: int, n: int = 2000) -> dict:
    """n random test transitions: frame pairs, the agent's move, its position before it, and the
    T's pose (x, y, cos θ, sin θ) where the dataset records it (gen-data pusht does)."""
    test = ds.split("test")
    n = min(n, len(test) * (test.frames.shape[1] - 1))
    frames, moves, agent = frame_pairs(test, n, seed)
    block = np.full((n, 0), np.nan)  # a LeRobot dataset without the T's pose
    for labels in BLOCK_POSE:
        try:
            pose = frame_pairs(open_dataset(data, "lerobot", size, labels=labels).split("test"), n, seed)[1]
        except ClaspError:
            continue
        block = np.concatenate([pose[:, :2], np.cos(pose[:, 2:]), np.sin(pose[:, 2:])], axis=1)
        break
    return {"frames": frames, "moves": moves, "agent": agent, "block": block}


def clip_strip(first: np.ndarray, results: list[np.ndarray], names: list[str], what: str) -> np.ndarray:
    """Rows per clip: the frames to compare with (`what`: the donor's, the true ones), then each
    model's (a transplant onto the recipient, a prediction), each row labelled, each column its step."""
    blocks = []
    for i in range(len(first)):
        rows = [np.concatenate(list(frames), axis=1) for frames in [first[i], *(r[i] for r in results)]]
        labels = [f"clip {i + 1}: {what}", *names]
        cols = [f"t+{k + 1}" for k in range(first.shape[1])] if i == 0 else None
        blocks.append(label_grid(np.concatenate(rows, axis=0), labels, cols, scale=2))
    width = max(b.shape[1] for b in blocks)
    gap = np.full((8, width, 3), 255, np.uint8)
    out = [np.pad(b, ((0, 0), (0, width - b.shape[1]), (0, 0)), constant_values=255) for b in blocks]
    return np.concatenate([x for b in out for x in (b, gap)][:-1], axis=0)


def transplant_markdown(rows: list[dict]) -> str:
    """Transplant error and the probes of z, one row per checkpoint."""
    lines = [
        "| Model | transplant error (px, mean ± std) | env px | k-NN R² move | linear R² move | from a sample "
        "| k-NN R² agent pos | k-NN R² T pose |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lat = r.get("latent") or {}
        keys = ("knn_r2_u", "linear_r2_u", "linear_r2_u_from_sample", "knn_r2_pose", "knn_r2_block_pose")
        cells = [lat.get(k) for k in keys]
        probes = " | ".join("" if v is None else f"{v:.2f}" for v in cells)
        name = r["row"] if "kind" not in r else f"{r['row']} ({r['kind']})"
        lines.append(f"| {name} | {r['mean']:.2f} ± {r['std']:.2f} | {r['mean_env_px']:.1f} | {probes} |")
    return "\n".join(lines)

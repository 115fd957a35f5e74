"""`clasp gen-data`: render reacher sequences in parallel into a dataset folder.

Every sequence is a pure function of (seed, split, index), so the dataset does not depend on the
number of workers. The folder is built under a temporary name and renamed when complete.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from clasp_cli import __version__
from clasp_cli.data.bair import write_synthetic
from clasp_cli.data.dataset import (
    FORMAT,
    FORMAT_VERSION,
    SPLITS,
    ReacherDataset,
    array_shapes,
    contents_checksum,
)
from clasp_cli.data.labels import write_labels
from clasp_cli.data.staging import (
    SYNTHETIC_MARK,
    mark_done,
    partial_out,
    render_pool,
    staged_out,
    term_as_interrupt,
)
from clasp_cli.errors import ClaspError
from clasp_cli.files import clasp_home
from clasp_cli.media import write_image, write_video
from clasp_cli.progress import progress_bar
from clasp_cli.sim.backgrounds import BackgroundSource, background_source
from clasp_cli.sim.reacher import HALF_EXTENT, Appearance, Reacher

VARIANTS = ("plain", "backgrounds", "agents")
# The agents variant (Appendix G.2): 9 lengths × 8 half-widths = 72 training arms; the test arm
# is the plain arm (0.9, 0.08), whose length and width both lie between training values.
AGENT_LENGTHS = (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.95)
AGENT_HALF_WIDTHS = (0.04, 0.05, 0.06, 0.07, 0.09, 0.10, 0.11, 0.12)
TEST_AGENT = Appearance()
CHUNK = 25  # sequences per worker task: small enough for a smooth progress bar


@dataclass(frozen=True)
class GenConfig:
    """Everything that determines a dataset's contents."""

    variant: str = "plain"
    n_train: int = 10000
    n_test: int = 1000
    seq_len: int = 20
    size: int = 64
    seed: int = 0
    action_min: float = 0.0
    action_max: float = 40.0
    supersample: int = 3
    backgrounds: str = "procedural"

    def validate(self) -> None:
        """Refuse settings that cannot make a dataset, with one clear message."""
        if self.variant not in VARIANTS:
            raise ClaspError(f"unknown variant {self.variant!r}: choose one of {', '.join(VARIANTS)}")
        if self.n_train <= 0 or self.n_test <= 0:
            raise ClaspError(f"--train and --test must be > 0 (got {self.n_train} and {self.n_test})")
        if self.seq_len < 2:
            raise ClaspError(f"--seq-len must be >= 2, got {self.seq_len}")
        if self.size < 16:
            raise ClaspError(f"--size must be >= 16, got {self.size}")
        if not 0 <= self.action_min <= self.action_max < 360:
            raise ClaspError(
                f"action range must satisfy 0 <= min <= max < 360, got [{self.action_min}, {self.action_max}]"
            )
        if self.supersample < 1:
            raise ClaspError(f"--supersample must be >= 1, got {self.supersample}")

    def count(self, split: str) -> int:
        return self.n_train if split == "train" else self.n_test


def sample_sequence(cfg: GenConfig, split: str, index: int, bg_pool: int) -> tuple:
    """The random draws of one sequence: start angle, actions, appearance, background index."""
    rng = np.random.default_rng([cfg.seed, SPLITS.index(split), index])
    start = rng.uniform(0.0, 360.0)
    actions = rng.uniform(cfg.action_min, cfg.action_max, size=cfg.seq_len - 1)
    if cfg.variant == "agents" and split == "train":
        appearance = Appearance(float(rng.choice(AGENT_LENGTHS)), float(rng.choice(AGENT_HALF_WIDTHS)))
    else:
        appearance = TEST_AGENT
    background = int(rng.integers(bg_pool)) if cfg.variant == "backgrounds" else -1
    return start, actions, appearance, background


# --- worker process state (one pybullet client per worker) ---
_W: dict = {}


def _worker_init(cfg: GenConfig, root: str, source: BackgroundSource | None, pooled: bool = False) -> None:
    if pooled:  # Ctrl-C reaches the whole process group: the parent alone answers it
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _W["cfg"], _W["source"] = cfg, source
    _W["reacher"] = Reacher(size=cfg.size, supersample=cfg.supersample)
    _W["arrays"] = {
        split: {key: np.load(Path(root) / split / f"{key}.npy", mmap_mode="r+") for key in array_shapes(1, 2, 2)}
        for split in SPLITS
    }


def _render_chunk(task: tuple[str, int, int]) -> tuple[str, int, int]:
    """Render sequences lo..hi of a split into the arrays; returns (split, lo, frames rendered)
    once they are on disk."""
    split, lo, hi = task
    cfg: GenConfig = _W["cfg"]
    reacher: Reacher = _W["reacher"]
    source: BackgroundSource | None = _W["source"]
    arr = _W["arrays"][split]
    pool = source.pool_size(split) if source is not None else 0
    for i in range(lo, hi):
        start, actions, appearance, bg = sample_sequence(cfg, split, i, pool)
        if appearance != reacher.appearance:
            reacher.set_appearance(appearance)
        reacher.set_background(source.get(split, bg, cfg.size) if bg >= 0 else None)
        reacher.reset(start)
        angles = np.empty(cfg.seq_len, np.float64)
        angles[0] = reacher.angle
        arr["frames"][i, 0] = reacher.render()
        for t, u in enumerate(actions, start=1):
            angles[t] = reacher.step(u)
            arr["frames"][i, t] = reacher.render()
        arr["actions"][i] = actions
        arr["angles"][i] = angles
        arr["arm_length"][i] = appearance.arm_length
        arr["arm_half_width"][i] = appearance.arm_half_width
        arr["background"][i] = bg
    for a in arr.values():
        a.flush()
    return split, lo, (hi - lo) * cfg.seq_len


def generate(
    cfg: GenConfig, out: Path, workers: int = 0, preview: int = 0, overwrite: bool = False, show_progress: bool = True
) -> dict:
    """Render a dataset into `out`; returns the manifest plus throughput figures."""
    cfg.validate()
    if preview < 0:
        raise ClaspError(f"--preview must be >= 0, got {preview}")
    workers = workers or min(os.cpu_count() or 1, 8)
    source = background_source(cfg.backgrounds) if cfg.variant == "backgrounds" else None
    key = {"format_version": FORMAT_VERSION, **asdict(cfg)}
    with partial_out(out, overwrite, key) as (tmp, done):
        shapes = {s: array_shapes(cfg.count(s), cfg.seq_len, cfg.size) for s in SPLITS}
        size = sum(
            int(np.prod(shape)) * np.dtype(dtype).itemsize for a in shapes.values() for shape, dtype in a.values()
        )
        for split in SPLITS:
            (tmp / split).mkdir(exist_ok=True)
            for name, (shape, dtype) in shapes[split].items():
                if not done or not (tmp / split / f"{name}.npy").is_file():
                    done.clear()  # the arrays are made anew: nothing in them is finished
                    np.lib.format.open_memmap(tmp / split / f"{name}.npy", mode="w+", dtype=dtype, shape=shape).flush()
        chunks = [(s, lo, min(lo + CHUNK, cfg.count(s))) for s in SPLITS for lo in range(0, cfg.count(s), CHUNK)]
        tasks = [c for c in chunks if c[:2] not in done]
        total = sum(cfg.count(s) for s in SPLITS) * cfg.seq_len
        kept = sum((hi - lo) * cfg.seq_len for s, lo, hi in chunks if (s, lo) in done)
        going_on = f", going on from {len(done)} of {len(chunks)} chunks kept there" if done else ""
        print(f"clasp: rendering {total:,} frames ({size / 1e9:.2f} GB) in {tmp}{going_on}", file=sys.stderr)
        t0 = time.perf_counter()
        with progress_bar("rendering", total, unit="frames", enabled=show_progress) as bar, term_as_interrupt():
            bar.advance(kept)
            try:
                for split, lo, n in _render(cfg, tmp, source, tasks, workers):
                    done.add((split, lo))
                    mark_done(tmp, key, done)
                    bar.advance(n)
            except KeyboardInterrupt:
                print(
                    f"clasp: interrupted: {len(done)} of {len(chunks)} chunks are kept in {tmp}; "
                    "the same command goes on from them",
                    file=sys.stderr,
                )
                raise
        seconds = max(time.perf_counter() - t0, 1e-9)
        manifest = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "generator": f"clasp {__version__}",
            "dataset": "reacher",
            "variant": cfg.variant,
            "seed": cfg.seed,
            "image_size": cfg.size,
            "seq_len": cfg.seq_len,
            "counts": {s: cfg.count(s) for s in SPLITS},
            "action_range_deg": [cfg.action_min, cfg.action_max],
            "supersample": cfg.supersample,
            "half_extent": HALF_EXTENT,
            "angle_convention": "degrees, counter-clockwise as displayed, 0 = pointing right, pivot at image centre",
            "appearance": _appearance_manifest(cfg),
            "backgrounds": source.describe() if source is not None else None,
            "checksums": contents_checksum(tmp, {s: cfg.count(s) for s in SPLITS}),
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        if preview:
            write_preview(ReacherDataset(tmp), tmp / "preview", preview)
    return {
        "out": str(out),
        "manifest": manifest,
        "frames": total,
        "frames_rendered_now": total - kept,
        "seconds": round(seconds, 3),
        "frames_per_second": round((total - kept) / seconds, 1),
        "workers": workers,
    }


def _render(
    cfg: GenConfig, root: Path, source: BackgroundSource | None, tasks: list, workers: int
) -> Iterator[tuple[str, int, int]]:
    """Render the chunks, in this process or a pool of `workers`, yielding each as it is done."""
    if workers == 1:
        _worker_init(cfg, str(root), source)
        try:
            yield from map(_render_chunk, tasks)
        finally:
            _W.clear()
        return
    with render_pool(workers, __name__, _worker_init, (cfg, str(root), source, True)) as pool:
        yield from pool.imap_unordered(_render_chunk, tasks)


def generate_bair_synthetic(out: Path, n_train: int, n_test: int, seed: int = 0, overwrite: bool = False) -> dict:
    """Small synthetic files in the BAIR archive's exact format (train/ and test/ TFRecords), to try
    the BAIR pipeline without the 30 GB download; written under a temporary name, then renamed."""
    if n_train <= 0 or n_test <= 0:
        raise ClaspError(f"--train and --test must be > 0 (got {n_train} and {n_test})")
    with staged_out(out, overwrite) as tmp:
        counts = write_synthetic(tmp, n_train, n_test, seed=seed)
        (tmp / SYNTHETIC_MARK).write_text(json.dumps({"format": "clasp-bair-synthetic", "seed": seed}) + "\n")
    return {"out": str(out), "dataset": "bair (synthetic)", "counts": counts}


def _appearance_manifest(cfg: GenConfig) -> dict:
    if cfg.variant == "agents":
        return {
            "train_lengths": list(AGENT_LENGTHS),
            "train_half_widths": list(AGENT_HALF_WIDTHS),
            "test": TEST_AGENT.to_dict(),
        }
    return {"train": TEST_AGENT.to_dict(), "test": TEST_AGENT.to_dict()}


def write_preview(ds: ReacherDataset, folder: Path, k: int) -> None:
    """The first k test sequences as MP4 and PNG frames, with a labels JSON of their truth."""
    split = ds.split("test")
    folder.mkdir(parents=True, exist_ok=True)
    items = {}
    for i in range(min(k, len(split))):
        name = f"seq_{i:03d}"
        frames = np.asarray(split.frames[i])
        write_video(folder / f"{name}.mp4", frames)
        (folder / name).mkdir()
        for t, f in enumerate(frames):
            write_image(folder / name / f"frame_{t:02d}.png", f)
        label = {
            "angles": [round(float(a), 4) for a in split.angles[i]],
            "actions": [round(float(a), 4) for a in split.actions[i]],
            "arm_length_px": round(float(split.arm_length_px()[i]), 4),
        }
        items[f"{name}.mp4"] = label
        items[name] = label
        for t, a in enumerate(label["angles"]):
            items[f"{name}/frame_{t:02d}.png"] = {"angles": [a], "arm_length_px": label["arm_length_px"]}
    write_labels(folder / "labels.json", items, ds.image_size)


# `clasp train --dataset reacher` with no --data trains on this dataset: gen-data's defaults.
DEFAULT_DATASET = GenConfig()


def default_dataset_path() -> Path:
    """Where the default reacher dataset lives."""
    cfg = DEFAULT_DATASET
    return clasp_home() / "datasets" / f"reacher-{cfg.variant}-seed{cfg.seed}"


def default_dataset(show_progress: bool = True) -> Path:
    """The default reacher dataset's folder, rendered on first use (about 3 minutes on 2 cores)."""
    folder = default_dataset_path()
    if not (folder / "manifest.json").is_file():
        folder.parent.mkdir(parents=True, exist_ok=True)
        generate(DEFAULT_DATASET, folder, show_progress=show_progress)
    return folder

"""Episodes of any length from video clasp did not make, decoded once into a cache of clips.

A source (a LeRobot dataset, a folder of videos) lists its episodes with their labels and state;
each episode's video is decoded once, letterboxed to the model's square size (the aspect kept,
black bars), into one memory-mapped array of frames. Training then reads fixed-length
clips from it as it reads the reacher's sequences: an episode is cut into non-overlapping clips of
CLIP_LEN frames (a clip never crosses an episode boundary; an episode's last frames that do not
fill a clip are left out, an episode shorter than a clip is skipped and counted). Episodes are split
in their order: every TEST_EVERY-th kept one is a test episode (the last one where there are fewer).

```
CACHE/manifest.json   format "clasp-clips", the source, counts, decode speed, size in bytes
CACHE/frames.npy      (F, S, S, 3) uint8, every kept episode's frames, one after another
CACHE/clips.npz       per clip its first frame, episode and split; per kept episode its offset
```
The cache's folder name is a digest of the files the frames come from (paths, sizes, modification
times) and of the options that shape them (camera, size), so a changed dataset is decoded anew,
never read stale. Labels and state are not cached: they are read from the source's tables at every
open (cheap), so another `--labels` needs no new decode.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from clasp_cli.errors import ClaspError
from clasp_cli.files import atomic_folder
from clasp_cli.progress import progress_bar

FORMAT = "clasp-clips"
FORMAT_VERSION = 1
CLIP_LEN = 20  # frames per clip, as the reacher's sequences: the model trains on 15-frame windows in it
TEST_EVERY = 10  # every 10th episode (by index) is held out


@dataclass
class Episode:
    """One episode of a source: its frames are decoded only when the cache is built."""

    index: int
    name: str  # how errors name it: "episode 12 of videos/.../file-000.mp4", a file name
    length: int
    labels: np.ndarray | None  # (length, d): the label of the transition from frame t (last row unused)
    state: np.ndarray | None  # (length, k)


@dataclass
class Source:
    """What a reader hands over: its episodes, a decoder that yields (episode, frames) for each,
    and what to record about it."""

    kind: str
    root: Path
    files: list[Path]  # every file the frames depend on
    episodes: list[Episode]
    decode: Callable[[int], Iterator[tuple[Episode, np.ndarray]]]  # size → (episode, (T, S, S, 3))
    describe: dict  # camera, labels spec, fps, ...
    frame_options: tuple[str, ...] = ("camera",)  # the keys of `describe` that shape the frames
    test: frozenset[int] | None = None  # the source's own held-out episodes (LeRobot's "splits")


def test_episodes(kept: list[Episode], named: frozenset[int] | None = None) -> list[Episode]:
    """The source's own test episodes where it names them; else every TEST_EVERY-th episode, or the
    last one where there are fewer (none of a single one)."""
    if named:
        return [e for e in kept if e.index in named]
    if len(kept) >= TEST_EVERY:
        return kept[TEST_EVERY - 1 :: TEST_EVERY]
    return kept[-1:] if len(kept) > 1 else []


def cache_key(source: Source, size: int) -> str:
    """A digest of the source's files and the options that shape the cache."""
    options = {k: source.describe.get(k) for k in source.frame_options}
    h = hashlib.sha256(json.dumps([FORMAT_VERSION, source.kind, size, CLIP_LEN, options], sort_keys=True).encode())
    for f in sorted(source.files):
        st = f.stat()
        h.update(f"{f.relative_to(source.root)}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()


def build_cache(source: Source, folder: Path, size: int, show_progress: bool = True) -> None:
    """Decode every long enough episode once into `folder` (atomically: a failure leaves nothing)."""
    kept = [e for e in source.episodes if e.length >= CLIP_LEN]
    if not kept:
        longest = max((e.length for e in source.episodes), default=0)
        raise ClaspError(
            f"{source.root}: no episode is long enough for a {CLIP_LEN}-frame clip (the longest has {longest} frames)"
        )
    total = sum(e.length for e in kept)
    test = {e.index for e in test_episodes(kept, source.test)}
    with atomic_folder(folder) as tmp:
        frames = np.lib.format.open_memmap(tmp / "frames.npy", mode="w+", dtype=np.uint8, shape=(total, size, size, 3))
        first, episode, split, offsets = [], [], [], {}
        offset, t0 = 0, time.perf_counter()
        wanted = {e.index for e in kept}
        with progress_bar("decoding", total, unit="frames", enabled=show_progress) as bar:
            for ep, video in source.decode(size):
                if ep.index not in wanted:
                    continue
                if len(video) != ep.length:
                    raise ClaspError(f"{ep.name}: {len(video)} frames decoded, its table has {ep.length}")
                frames[offset : offset + ep.length] = video
                offsets[ep.index] = offset
                for start in range(0, ep.length - CLIP_LEN + 1, CLIP_LEN):
                    first.append(offset + start)
                    episode.append(ep.index)
                    split.append(1 if ep.index in test else 0)
                offset += ep.length
                bar.advance(ep.length)
        if offset != total:
            raise ClaspError(f"{source.root}: {total - offset} frames of the episode table were never decoded")
        frames.flush()
        del frames
        seconds = time.perf_counter() - t0
        index = np.array(sorted(offsets))
        np.savez(
            tmp / "clips.npz",
            first=np.array(first),
            episode=np.array(episode),
            split=np.array(split),
            episode_index=index,
            episode_offset=np.array([offsets[i] for i in index]),
        )
        manifest = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            # what shaped the frames (the labels are read anew at every open)
            "source": {
                "kind": source.kind,
                "root": str(source.root.resolve()),
                **{k: v for k, v in source.describe.items() if k != "labels"},
            },  # fmt: skip
            "image_size": size,
            "clip_len": CLIP_LEN,
            "episodes": {
                "kept": len(kept),
                "skipped_shorter_than_a_clip": len(source.episodes) - len(kept),
                "test": len(test),
            },
            "frames": total,
            "decode_frames_per_s": round(total / max(seconds, 1e-9), 1),
            "bytes": sum(f.stat().st_size for f in tmp.iterdir()),
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


def _per_frame(source: Source, index: np.ndarray, offset: np.ndarray, n: int, field: str) -> np.ndarray:
    """A source's per-episode labels or state laid out as the cache's frames: (F, d), NaN where none."""
    rows = {e.index: getattr(e, field) for e in source.episodes}
    dim = next((a.shape[1] for a in rows.values() if a is not None), 0)
    out = np.full((n, dim), np.nan, np.float32)
    for i, o in zip(index.tolist(), offset.tolist(), strict=True):
        a = rows.get(i)
        if a is not None:
            out[o : o + len(a)] = a
            if field == "labels":
                out[o + len(a) - 1] = np.nan  # an episode's last frame has no next frame
    return out


class ClipArray:
    """Fixed-length windows of a flat per-frame array, indexed like the reacher's (N, T, ...) arrays:
    `a[seqs, t0:t1]`, `a[i]`, `a[:n]`; nothing is copied until indexed."""

    def __init__(self, flat: np.ndarray, first: np.ndarray, length: int) -> None:
        self.flat, self.first, self.length = flat, first, length
        self.shape = (len(first), length, *flat.shape[1:])
        self.dtype = flat.dtype

    def __len__(self) -> int:
        return len(self.first)

    def __getitem__(self, key: object) -> np.ndarray:
        rows, cols = key if isinstance(key, tuple) else (key, slice(None))
        first = self.first[rows]
        t = np.arange(self.length)[cols]
        return self.flat[np.asarray(first)[..., None] + t] if np.ndim(first) else self.flat[first + t]

    def __array__(self, dtype: object = None, copy: object = None) -> np.ndarray:
        out = self[:]
        return out if dtype is None else out.astype(dtype)


@dataclass
class ClipSplit:
    """One split of a clip cache: frames (N, CLIP_LEN, S, S, 3), actions (N, CLIP_LEN-1, d) — the
    labels, NaN where the source has none — and state (N, CLIP_LEN, k)."""

    name: str
    frames: ClipArray
    actions: ClipArray
    state: ClipArray
    image_size: int
    variant: str

    def __len__(self) -> int:
        return len(self.frames)

    def select(self, keep: np.ndarray) -> ClipSplit:
        """The clips where `keep` (N,) is true."""
        return replace(
            self,
            frames=ClipArray(self.frames.flat, self.frames.first[keep], self.frames.length),
            actions=ClipArray(self.actions.flat, self.actions.first[keep], self.actions.length),
            state=ClipArray(self.state.flat, self.state.first[keep], self.state.length),
        )


class ClipDataset:
    """A clip cache opened for training, grounding and evaluation, with the source's labels and state."""

    def __init__(self, folder: Path, source: Source) -> None:
        self.folder, self.root, self.source = Path(folder), source.root, source
        self.manifest = json.loads((self.folder / "manifest.json").read_text())
        clips = np.load(self.folder / "clips.npz")
        self._first, self._split = clips["first"], clips["split"]
        self.frames = np.load(self.folder / "frames.npy", mmap_mode="r")
        index, offset = clips["episode_index"], clips["episode_offset"]
        self.labels = _per_frame(source, index, offset, len(self.frames), "labels")
        self.state = _per_frame(source, index, offset, len(self.frames), "state")

    @property
    def image_size(self) -> int:
        return int(self.manifest["image_size"])

    @property
    def seq_len(self) -> int:
        return int(self.manifest["clip_len"])

    @property
    def variant(self) -> str:
        return str(self.manifest["source"]["kind"])

    @property
    def action_dim(self) -> int:
        """Numbers per label (0: the source has none)."""
        return int(self.labels.shape[1])

    def label_units(self, limit: int) -> tuple[dict, dict]:
        """A labeled model's action size and scale (model fields) from the labels of the clips it
        trains on (the first `limit`, 0: all), and their range (for planning)."""
        u = np.asarray(self.split("train").actions[: limit or None])
        if u.shape[-1] == 0 or not np.isfinite(u).all():
            missing = (
                "none (see --labels)"
                if u.shape[-1] == 0
                else "clips without them (pass --labeled N for the labeled ones)"
            )
            raise ClaspError(
                f"a labeled model needs a label for every transition it trains on; {self.root} has {missing}"
            )
        u = u.reshape(-1, u.shape[-1])
        units = {"action_dim": int(u.shape[-1]), "action_scale": float(np.abs(u).max()) or 1.0}
        bounds = [u.min(0).astype(np.float64).round(6).tolist(), u.max(0).astype(np.float64).round(6).tolist()]
        return units, {"action_range": bounds}

    def describe(self) -> dict:
        """What a checkpoint records about the data it was trained on (and fit-map reopens it with)."""
        src = self.manifest["source"]
        return {
            "root": str(self.root.resolve()),
            "dataset": src["kind"],
            "variant": src["kind"],
            "sha256": self.folder.name,
            "image_size": self.image_size,
            "counts": {s: int((self._split == i).sum()) for i, s in enumerate(("train", "test"))},
            "action_dim": int(self.action_dim),  # 0: unlabeled (a map needs labeled data)
            **{k: self.source.describe[k] for k in ("camera", "labels", "fps") if k in self.source.describe},
            "cache": str(self.folder),
            "episodes": self.manifest["episodes"],
        }

    def split(self, name: str) -> ClipSplit:
        """The clips of the train or test episodes."""
        if name not in ("train", "test"):
            raise ClaspError(f"unknown split {name!r}: choose train or test")
        first = self._first[self._split == (name == "test")]
        return ClipSplit(
            name,
            ClipArray(self.frames, first, self.seq_len),
            ClipArray(self.labels, first, self.seq_len - 1),
            ClipArray(self.state, first, self.seq_len),
            self.image_size,
            self.variant,
        )


def open_clips(source: Source, size: int, cache_root: Path, show_progress: bool = True) -> ClipDataset:
    """The cache of a source at a size, decoded now if it is not there yet."""
    folder = cache_root / f"{source.kind}-{cache_key(source, size)[:20]}"
    if not (folder / "manifest.json").is_file():
        folder.parent.mkdir(parents=True, exist_ok=True)
        build_cache(source, folder, size, show_progress)
    return ClipDataset(folder, source)

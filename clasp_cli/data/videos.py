"""A folder of videos as a clip source (data/clips.py): each file, or each folder of frames, is an
episode, of any size and length, unlabeled — "learn what it can do from watching it", any camera.

Optional labels for `fit-map` lie beside them in `labels.json`:
```
{"format": "clasp-video-labels", "episodes": {"push_01.mp4": [[dx, dy], [dx, dy], ...], ...}}
```
one action vector per frame (the move from that frame to the next; a list one shorter is read the
same way), for any of the files; the others count as unlabeled.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import av
import numpy as np

from clasp_cli.data.clips import Episode, Source
from clasp_cli.errors import ClaspError, checked_numbers
from clasp_cli.files import read_json
from clasp_cli.media import IMAGE_SUFFIXES, VIDEO_SUFFIXES, letterbox, read_frames

LABELS_FILE = "labels.json"
LABELS_FORMAT = "clasp-video-labels"


def _episode_files(root: Path) -> list[Path]:
    """The folder's videos and frame folders, sorted by name."""
    if not root.is_dir():
        raise ClaspError(f"--data {root} is not a folder of videos")
    found = []
    for p in sorted(root.iterdir()):
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            found.append(p)
        elif p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir()):
            found.append(p)
    if not found:
        raise ClaspError(f"{root} holds no videos ({', '.join(sorted(VIDEO_SUFFIXES))}) or folders of frames")
    return found


def count_frames(path: Path) -> int:
    """Frames of a video without decoding it (one packet a frame), or images of a frame folder."""
    if path.is_dir():
        return sum(1 for q in path.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise ClaspError(f"{path} holds no video stream")
            return sum(1 for p in container.demux(video=0) if p.size)
    except (av.FFmpegError, ValueError, OSError) as e:
        raise ClaspError(f"{path} is not a readable video ({str(e).splitlines()[0]})") from None


def _labels(root: Path, files: list[Path], lengths: list[int]) -> list[np.ndarray | None]:
    path = root / LABELS_FILE
    if not path.is_file():
        return [None] * len(files)
    doc = read_json(path, "video labels")
    if not isinstance(doc, dict) or doc.get("format") != LABELS_FORMAT or not isinstance(doc.get("episodes"), dict):
        raise ClaspError(f'{path} is not a clasp video labels file ({{"format": "{LABELS_FORMAT}", "episodes": ...}})')
    names = {f.name for f in files}
    unknown = sorted(set(doc["episodes"]) - names)
    if unknown:
        raise ClaspError(f"{path} labels {unknown[0]!r}, which is not a video of {root}")
    out = []
    for f, n in zip(files, lengths, strict=True):
        if f.name not in doc["episodes"]:
            out.append(None)
            continue
        a = checked_numbers(doc["episodes"][f.name], f"{path}: labels of {f.name}")
        a = a.reshape(len(a), -1) if a.ndim < 2 else a
        if len(a) not in (n, n - 1) or a.ndim != 2:
            raise ClaspError(f"{path}: {f.name} has {n} frames but {len(a)} label vectors (give {n - 1} or {n})")
        out.append(np.concatenate([a, np.full((n - len(a), a.shape[1]), np.nan)]) if len(a) < n else a)
    dims = {a.shape[1] for a in out if a is not None}
    if len(dims) > 1:
        raise ClaspError(f"{path}: the label vectors have different lengths {sorted(dims)}")
    return out


def videos_source(root: Path) -> Source:
    """The episodes of a folder of videos, with the labels of labels.json where it has them."""
    root = Path(root)
    files = _episode_files(root)
    lengths = [count_frames(f) for f in files]
    labels = _labels(root, files, lengths)
    episodes = [
        Episode(i, f.name, n, lab, None) for i, (f, n, lab) in enumerate(zip(files, lengths, labels, strict=True))
    ]

    def decode(size: int) -> Iterator[tuple[Episode, np.ndarray]]:
        for ep, f in zip(episodes, files, strict=True):
            yield ep, np.stack([letterbox(frame, size) for frame in read_frames(f)])

    deps = [q for f in files for q in (sorted(f.iterdir()) if f.is_dir() else [f])]
    labelled = sum(lab is not None for lab in labels)
    describe = {"labels": LABELS_FILE if labelled else None, "labeled_episodes": labelled}
    return Source("videos", root, deps, episodes, decode, describe, frame_options=())

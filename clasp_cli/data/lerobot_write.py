"""A LeRobot v3.0 dataset written as lerobot itself writes one, without the lerobot package: what
`LeRobotDataset` reads (task text from `meta/tasks.parquet`'s index, normalisation stats for every
feature, the camera's included) and what its editing tools (`delete_episodes`, `merge_datasets`)
rely on (the episodes table's own file indices and its per-episode `stats/*` columns, stats with
their `count`). The video is encoded as lerobot encodes it: a keyframe every 2 frames, so that one
frame is decoded without the 160 before it.
"""

from __future__ import annotations

import json
import os
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from clasp_cli.data.lerobot import EPISODES_DIR, INFO_PATH

V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
CODECS = {"av1": "libsvtav1", "h264": "libx264"}  # LeRobot encodes AV1 by default
# lerobot's encoder settings: a keyframe every 2 frames (random access), its quality.
ENCODER_OPTIONS = {"g": "2", "crf": "30"}
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # the quantiles lerobot's stats carry (q01 … q99)
INDEX_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
IMAGE_SAMPLES = 100  # frames an episode's camera stats are taken from (lerobot's floor)


def _feature(values: np.ndarray, names: list[str] | None) -> dict:
    dtype = "bool" if values.dtype == np.bool_ else "float32"
    return {"dtype": dtype, "shape": [1 if values.ndim == 1 else int(values.shape[1])], "names": names}


def _column(values: list[np.ndarray]) -> pa.Array:
    """A feature's parquet column: a scalar column for shape [1] (reward, success), else lists."""
    v = np.concatenate(values)
    if v.ndim == 1:
        return pa.array(v, pa.bool_() if v.dtype == np.bool_ else pa.float32())
    return pa.array([list(map(float, r)) for r in v], pa.list_(pa.float32()))


def _sorted_quantile(counts: np.ndarray, q: float) -> float:
    """np.quantile's linear method on the values 0…255 held as a histogram: the order statistics
    around (n − 1)·q, found from the cumulative counts instead of a sort."""
    cum = np.cumsum(counts)
    h = (cum[-1] - 1) * q
    lo, hi = np.searchsorted(cum, [np.floor(h) + 1, np.ceil(h) + 1])
    return float(lo + (h - np.floor(h)) * (hi - lo))


def feature_stats(values: np.ndarray, image: bool = False) -> dict[str, np.ndarray]:
    """lerobot's stats of one feature over one episode: min, max, mean, std, count and the
    quantiles, per component; a camera's per channel over uint8 frames (N, H, W, 3), scaled to
    [0, 1], each of shape (3, 1, 1)."""
    count = len(values)
    if image:
        # Exact from each channel's histogram of its 256 values: a sort of every pixel is minutes.
        hist = np.stack([np.bincount(values[..., c].ravel(), minlength=256) for c in range(3)]).astype(np.float64)
        levels = np.arange(256.0)
        n = hist.sum(1)
        mean = hist @ levels / n
        seen = [np.flatnonzero(h) for h in hist]
        stats = {
            "min": np.array([s[0] for s in seen], np.float64),
            "max": np.array([s[-1] for s in seen], np.float64),
            "mean": mean,
            "std": np.sqrt(np.maximum(hist @ levels**2 / n - mean**2, 0.0)),
            **{f"q{round(q * 100):02d}": np.array([_sorted_quantile(h, q) for h in hist]) for q in QUANTILES},
        }
        return {**{k: (v / 255.0).reshape(3, 1, 1) for k, v in stats.items()}, "count": np.array([count])}
    x = values.astype(np.float64).reshape(count, -1)
    stats = {
        "min": x.min(0),
        "max": x.max(0),
        "mean": x.mean(0),
        "std": x.std(0),
        **{f"q{round(q * 100):02d}": np.quantile(x, q, axis=0) for q in QUANTILES},
    }
    return {**{k: v.reshape(x.shape[1]) for k, v in stats.items()}, "count": np.array([count])}


def aggregate_stats(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The dataset's stats from its episodes' as lerobot aggregates them: count-weighted means,
    variances by the parallel formula, count-weighted quantiles."""
    counts = np.stack([s["count"] for s in per_episode]).astype(np.float64)
    total = counts.sum(0)
    w = counts.reshape(len(per_episode), *([1] * per_episode[0]["mean"].ndim))
    means = np.stack([s["mean"] for s in per_episode])
    mean = (means * w).sum(0) / total
    var = ((np.stack([s["std"] for s in per_episode]) ** 2 + (means - mean) ** 2) * w).sum(0) / total
    out = {
        "min": np.min([s["min"] for s in per_episode], axis=0),
        "max": np.max([s["max"] for s in per_episode], axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": total.astype(np.int64),
    }
    for key in per_episode[0]:
        if key.startswith("q"):
            out[key] = (np.stack([s[key] for s in per_episode]) * w).sum(0) / total
    return out


def _listed(stats: dict[str, np.ndarray]) -> dict[str, list]:
    return {
        k: np.round(np.asarray(v, np.float64), 6).tolist() if k != "count" else v.tolist() for k, v in stats.items()
    }


def _image_sample(frames: np.ndarray) -> np.ndarray:
    idx = np.round(np.linspace(0, len(frames) - 1, min(IMAGE_SAMPLES, len(frames)))).astype(int)
    return frames[idx]


def _tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet as pandas writes lerobot's DataFrame: the task text is the index, with
    the pandas metadata that makes it the index again when read."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],  # fmt: skip
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "__index_level_0__": tasks})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def write_v3(
    root: Path,
    episodes: list[dict],
    fps: float,
    video_key: str,
    task: str,
    names: dict[str, list[str]],
    codec: str = "av1",
    splits: dict[str, str] | None = None,
    robot_type: str = "unknown",
    episode_columns: dict[str, list] | None = None,
) -> dict:
    """Write episodes as a LeRobot v3.0 dataset in one data file and one video file (the layout of
    LeRobot's own datasets of this size). Each episode is {"frames": (T, H, W, 3) uint8, and per
    feature name a (T, d) float32 or (T,) float32/bool column}; `names` gives each feature's
    component names; `episode_columns` adds columns of one value an episode to the episodes table
    (an env seed, say). Returns info.json."""
    h, w = episodes[0]["frames"].shape[1:3]
    columns = [k for k in episodes[0] if k != "frames"]
    lengths = [len(e["frames"]) for e in episodes]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)
    info = {
        "codebase_version": "v3.0",
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": int(sum(lengths)),
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": fps,
        "splits": splits or {"train": f"0:{len(episodes)}"},
        "data_path": V3_DATA_PATH,
        "video_path": V3_VIDEO_PATH,
        "features": {
            video_key: {
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channel"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": codec,
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": False,
                },
            },
            **{c: _feature(episodes[0][c], names.get(c)) for c in columns},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            **{k: {"dtype": "int64", "shape": [1], "names": None} for k in INDEX_COLUMNS[1:]},
        },
    }
    index = {
        "timestamp": [np.arange(n, dtype=np.float32) / fps for n in lengths],
        "frame_index": [np.arange(n) for n in lengths],
        "episode_index": [np.full(n, i) for i, n in enumerate(lengths)],
        "index": [np.arange(s, s + n) for s, n in zip(starts, lengths, strict=True)],
        "task_index": [np.zeros(n, np.int64) for n in lengths],
    }
    data = {c: _column([e[c] for e in episodes]) for c in columns}
    data["timestamp"] = pa.array(np.concatenate(index["timestamp"]), pa.float32())
    data.update({k: pa.array(np.concatenate(index[k]), pa.int64()) for k in INDEX_COLUMNS[1:]})
    (root / "data/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(data), root / V3_DATA_PATH.format(chunk_index=0, file_index=0))
    _encode(root / V3_VIDEO_PATH.format(video_key=video_key, chunk_index=0, file_index=0), episodes, fps, codec)

    per_episode = []
    for i, e in enumerate(episodes):
        stats = {c: feature_stats(e[c]) for c in columns}
        stats.update({k: feature_stats(index[k][i]) for k in INDEX_COLUMNS})
        stats[video_key] = feature_stats(_image_sample(e["frames"]), image=True)
        per_episode.append(stats)
    keys = list(per_episode[0])
    table = {
        "episode_index": list(range(len(episodes))),
        "tasks": [[task]] * len(episodes),
        "length": lengths,
        "data/chunk_index": [0] * len(episodes),
        "data/file_index": [0] * len(episodes),
        "dataset_from_index": starts.tolist(),
        "dataset_to_index": (starts + np.array(lengths)).tolist(),
        f"videos/{video_key}/chunk_index": [0] * len(episodes),
        f"videos/{video_key}/file_index": [0] * len(episodes),
        f"videos/{video_key}/from_timestamp": (starts / fps).tolist(),
        f"videos/{video_key}/to_timestamp": ((starts + np.array(lengths)) / fps).tolist(),
        "meta/episodes/chunk_index": [0] * len(episodes),
        "meta/episodes/file_index": [0] * len(episodes),
        **(episode_columns or {}),
    }
    for key in keys:
        for stat in per_episode[0][key]:
            values = [np.asarray(s[key][stat]) for s in per_episode]
            table[f"stats/{key}/{stat}"] = [v.tolist() for v in values]
    (root / EPISODES_DIR / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(table), root / EPISODES_DIR / "chunk-000" / "file-000.parquet")
    pq.write_table(_tasks_table([task]), root / "meta/tasks.parquet")
    stats = {key: _listed(aggregate_stats([s[key] for s in per_episode])) for key in keys}
    (root / "meta/stats.json").write_text(json.dumps(stats, indent=4) + "\n")
    (root / INFO_PATH).write_text(json.dumps(info, indent=4) + "\n")
    return info


def _encode(path: Path, episodes: list[dict], fps: float, codec: str) -> None:
    """Every episode's frames, one after another, into one MP4 (yuv420p, lerobot's settings)."""
    path.parent.mkdir(parents=True)
    h, w = episodes[0]["frames"].shape[1:3]
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's banner of [info] lines: errors only
    with av.open(str(path), "w") as container:
        rate = Fraction(fps).limit_denominator(1000)  # 12.5 fps at an action repeat of 4, say
        stream = container.add_stream(CODECS[codec], rate=rate, options=dict(ENCODER_OPTIONS))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        for e in episodes:
            for f in e["frames"]:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")))
        container.mux(stream.encode())

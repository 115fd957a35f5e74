"""Read and write images and videos (PNG, GIF, MP4) as uint8 RGB arrays, atomically."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from clasp_cli.errors import ClaspError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}
VIDEO_SUFFIXES = {".mp4", ".gif", ".avi", ".mov", ".mkv", ".webm"}
WRITE_SUFFIXES = {".png", ".gif", ".mp4"}


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary sibling of `path` (same suffix) and rename it onto `path` on success.

    A failure leaves no file behind: a reader never sees a half-written output.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_image(path: Path, image: np.ndarray) -> None:
    """Write one uint8 RGB image (format from the suffix)."""
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(image[..., ::-1])):
            raise ClaspError(f"could not write image {path}")


def write_video(path: Path, frames: np.ndarray, fps: float = 5.0) -> None:
    """Write (T, H, W, 3) uint8 RGB frames as .mp4 or .gif; .png writes the frames side by side."""
    path = Path(path)
    suffix = path.suffix.lower()
    frames = np.asarray(frames, np.uint8)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"expected (T, H, W, 3) frames, got {frames.shape}")
    if suffix not in WRITE_SUFFIXES:
        raise ClaspError(f"unsupported output format {suffix!r} for {path}: use .mp4, .gif or .png")
    if not path.parent.is_dir():
        raise ClaspError(f"output folder does not exist: {path.parent}")
    if suffix == ".png":
        write_image(path, np.concatenate(list(frames), axis=1))
        return
    with atomic_path(path) as tmp:
        if suffix == ".gif":
            anim = cv2.Animation()
            anim.frames = [np.ascontiguousarray(f[..., ::-1]) for f in frames]
            anim.durations = [int(round(1000 / fps))] * len(frames)
            # Quality 1 is OpenCV's finest palette (mean error ~6/255 on reacher frames).
            ok = cv2.imwriteanimation(str(tmp), anim, [cv2.IMWRITE_GIF_QUALITY, 1])
        else:
            h, w = frames.shape[1:3]
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            ok = writer.isOpened()
            if ok:
                writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 100)
                for f in frames:
                    writer.write(np.ascontiguousarray(f[..., ::-1]))
            writer.release()
        if not ok or not tmp.exists():
            raise ClaspError(f"could not write video {path}")


def read_image(path: Path) -> np.ndarray:
    """Read one image as (H, W, 3) uint8 RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ClaspError(f"{path} is not a readable image")
    return bgr[..., ::-1].copy()


def read_video(path: Path) -> np.ndarray:
    """Read every frame of a video (.mp4, .gif, ...) as (T, H, W, 3) uint8 RGB."""
    frames = []
    if Path(path).suffix.lower() == ".gif":
        ok, anim = cv2.imreadanimation(str(path))
        frames = [f[..., :3][..., ::-1] for f in anim.frames] if ok else []
    else:
        cap = cv2.VideoCapture(str(path))
        while cap.isOpened():
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(bgr[..., ::-1])
        cap.release()
    if not frames:
        raise ClaspError(f"{path} is not a readable video (no frames decoded)")
    return np.ascontiguousarray(np.stack(frames))


def read_frames(path: Path) -> np.ndarray:
    """Read an image, a video or a folder of images (sorted by name) as (T, H, W, 3) uint8 RGB."""
    path = Path(path)
    if not path.exists():
        raise ClaspError(f"no such file or folder: {path}")
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise ClaspError(f"folder {path} holds no images")
        frames = [read_image(p) for p in files]
        if len({f.shape for f in frames}) != 1:
            raise ClaspError(f"images in {path} do not all have the same size")
        return np.stack(frames)
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return read_image(path)[None]
    if suffix in VIDEO_SUFFIXES:
        return read_video(path)
    raise ClaspError(f"{path} is not an image or a video (unknown suffix {suffix!r})")

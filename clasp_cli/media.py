"""Read and write images and videos (PNG, GIF, MP4) as uint8 RGB arrays, atomically.

MP4s are written as H.264 (yuv420p), which browsers and players open, by PyAV: its wheel carries
FFmpeg with libx264, so no system ffmpeg is needed. GIFs are encoded here (LZW, one palette): with
at most 256 colours over all their frames, every pixel is exact.
"""

from __future__ import annotations

import io
import math
import struct
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
from PIL import Image

from clasp_cli.errors import ClaspError
from clasp_cli.files import atomic_path

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}
VIDEO_SUFFIXES = {".mp4", ".gif", ".avi", ".mov", ".mkv", ".webm"}
WRITE_SUFFIXES = {".png", ".gif", ".mp4"}
H264_CRF = "12"  # near-transparent for rendered frames; a 64×64, 16-frame clip stays a few KB


def write_image(path: Path, image: np.ndarray) -> None:
    """Write one uint8 RGB image (format from the suffix)."""
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(image[..., ::-1])):
            raise ClaspError(f"could not write image {path}")


FONT = cv2.FONT_HERSHEY_SIMPLEX


def fit_text(text: str, width: int, scale: float = 0.45) -> float:
    """The largest font scale up to `scale` at which `text` fits in `width` pixels."""
    w = cv2.getTextSize(text, FONT, scale, 1)[0][0]
    return scale if w <= width else max(0.25, scale * width / w)


def put_text(img: np.ndarray, text: str, xy: tuple[int, int], width: int, scale: float = 0.45) -> None:
    """Black text on an RGB uint8 image, shrunk to fit `width` pixels from xy (its baseline's left)."""
    cv2.putText(img, text, xy, FONT, fit_text(text, width, scale), (0, 0, 0), 1, cv2.LINE_AA)


def label_grid(grid: np.ndarray, rows: list[str], cols: list[str] | None = None, scale: int = 1) -> np.ndarray:
    """A grid of equal cells (H, W, 3) with a label for each row at its left and, given `cols`,
    one for each column above it; `scale` enlarges the cells first (64-px frames are small to
    read). Rows and columns are taken as evenly spaced."""
    if scale > 1:
        grid = grid.repeat(scale, 0).repeat(scale, 1)
    h, w = grid.shape[:2]
    left = max(cv2.getTextSize(r, FONT, 0.45, 1)[0][0] for r in rows) + 10 if rows else 0
    left = min(left, 170)
    top = 22 if cols else 0
    out = np.full((h + top, w + left, 3), 255, np.uint8)
    out[top:, left:] = grid
    cell_h = h / max(len(rows), 1)
    for i, text in enumerate(rows):
        put_text(out, text, (4, int(top + (i + 0.5) * cell_h) + 5), left - 6)
    if cols:
        cell_w = w / len(cols)
        for j, text in enumerate(cols):
            tw = cv2.getTextSize(text, FONT, fit_text(text, int(cell_w) - 4), 1)[0][0]
            put_text(out, text, (int(left + (j + 0.5) * cell_w - tw / 2), 16), int(cell_w) - 4)
    return out


def _even(frames: np.ndarray) -> np.ndarray:
    """yuv420p needs even sides: repeat the last row/column where one is odd."""
    h, w = frames.shape[1:3]
    return np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def _write_mp4(path: Path, frames: np.ndarray, fps: float) -> None:
    frames = _even(frames)
    with av.open(str(path), "w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height = frames.shape[2], frames.shape[1]
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": H264_CRF}
        for f in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")))
        container.mux(stream.encode())


def _gif_frame(index: np.ndarray, palette: np.ndarray) -> bytes:
    """One frame of palette indices (H, W) as GIF image bytes: the descriptor's packed byte, a local
    colour table, the LZW minimum code size and the code's sub-blocks. Coded by Pillow's C encoder
    (a single-frame GIF, cut apart), whose table is kept with its code: Pillow may reorder a
    palette it writes."""
    img = Image.frombytes("P", index.shape[::-1], np.ascontiguousarray(index).tobytes())
    img.putpalette(palette.tobytes())
    buf = io.BytesIO()
    img.save(buf, "GIF", optimize=False, interlace=False)
    gif = buf.getvalue()
    flags = gif[10]
    table = gif[13 : 13 + (3 << ((flags & 0x07) + 1) if flags & 0x80 else 0)]
    pos = 13 + len(table)
    while gif[pos] == 0x21:  # extensions: label, then sub-blocks up to a zero
        pos += 2
        while gif[pos]:
            pos += gif[pos] + 1
        pos += 1
    if gif[pos + 9] & 0x80:  # Pillow wrote a local table: that one is the frame's
        table = gif[pos + 10 : pos + 10 + (3 << ((gif[pos + 9] & 0x07) + 1))]
        flags = gif[pos + 9]
    start = pos + 10 + (3 << ((gif[pos + 9] & 0x07) + 1) if gif[pos + 9] & 0x80 else 0)
    pos = start + 1
    while gif[pos]:
        pos += gif[pos] + 1
    return bytes([0x80 | (flags & 0x07)]) + table + gif[start : pos + 1]


def _write_gif(path: Path, frames: np.ndarray, fps: float) -> None:
    """A looping GIF89a with one global palette: the frames' own colours when there are at most
    256 (every pixel exact), else a median-cut palette without dithering. Every frame is kept,
    a repeated one too (GIF writers that merge them change a video's length)."""
    rgb = frames.reshape(-1, 3).astype(np.uint32)  # one int a colour: a 1-D sort, not np.unique's rows
    keys, index = np.unique((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2], return_inverse=True)
    colours = np.stack([keys >> 16, (keys >> 8) & 0xFF, keys & 0xFF], axis=1).astype(np.uint8)
    if len(colours) > 256:
        stacked = Image.fromarray(frames.reshape(-1, *frames.shape[2:]))
        quantised = stacked.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        index = np.asarray(quantised)
        colours = np.asarray(quantised.getpalette()[: 3 * 256], np.uint8).reshape(-1, 3)
    index = index.reshape(frames.shape[:3]).astype(np.uint8)
    bits = max(1, math.ceil(math.log2(max(len(colours), 2))))
    palette = np.zeros((1 << bits, 3), np.uint8)
    palette[: len(colours)] = colours[: 1 << bits]
    h, w = frames.shape[1:3]
    out = bytearray(b"GIF89a" + struct.pack("<HHBBB", w, h, 0x80 | (bits - 1), 0, 0) + palette.tobytes())
    out += b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop for ever
    delay = max(1, round(100 / fps))  # hundredths of a second
    for f in index:
        out += b"\x21\xf9\x04\x00" + struct.pack("<H", delay) + b"\x00\x00"
        out += b"\x2c" + struct.pack("<HHHH", 0, 0, w, h) + _gif_frame(f, palette)
    Path(path).write_bytes(bytes(out + b"\x3b"))


def write_video(path: Path, frames: np.ndarray, fps: float = 5.0) -> None:
    """Write (T, H, W, 3) uint8 RGB frames as .mp4 (H.264) or .gif; .png writes them side by side."""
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
        try:
            (_write_gif if suffix == ".gif" else _write_mp4)(tmp, frames, fps)
        except (OSError, ValueError, av.FFmpegError) as e:
            raise ClaspError(f"could not write video {path} ({e})") from None


def letterbox(frame: np.ndarray, size: int) -> np.ndarray:
    """Resize (H, W, 3) to (size, size, 3), the aspect kept: the longer side fits, black bars pad
    the shorter one (centred). Area interpolation when shrinking."""
    h, w = frame.shape[:2]
    if (h, w) == (size, size):
        return frame
    scale = size / max(h, w)
    nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    small = cv2.resize(np.ascontiguousarray(frame), (nw, nh), interpolation=interp)
    out = np.zeros((size, size, 3), np.uint8)
    top, left = (size - nh) // 2, (size - nw) // 2
    out[top : top + nh, left : left + nw] = small
    return out


def fit_size(frames: np.ndarray, size: int, what: str, notes: list[str]) -> np.ndarray:
    """Frames letterboxed to a model's square size, noting it for the user."""
    h, w = frames.shape[1:3]
    if (h, w) == (size, size):
        return frames
    notes.append(f"{what} resized from {w}x{h} to {size}x{size}" + (" (the aspect kept: black bars)" if h != w else ""))
    return np.stack([letterbox(f, size) for f in frames])


def read_image(path: Path) -> np.ndarray:
    """Read one image as (H, W, 3) uint8 RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ClaspError(f"{path} is not a readable image")
    return bgr[..., ::-1].copy()


def _decode(path: Path) -> list[np.ndarray]:
    """Every frame of a video, by FFmpeg (PyAV), whose own messages stay silent."""
    if path.stat().st_size == 0:
        return []
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                return []
            return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except (av.FFmpegError, ValueError, OSError):
        return []


def read_video(path: Path) -> np.ndarray:
    """Read every frame of a video (.mp4, .gif, ...) as (T, H, W, 3) uint8 RGB."""
    path = Path(path)
    if path.suffix.lower() == ".gif":
        ok, anim = cv2.imreadanimation(str(path))
        frames = [f[..., :3][..., ::-1] for f in anim.frames] if ok else []
    else:
        frames = _decode(path)
    if not frames:
        raise ClaspError(f"{path} is not a readable video (no frames decoded)")
    if len({f.shape for f in frames}) != 1:
        raise ClaspError(f"{path}: its frames change size mid-video")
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

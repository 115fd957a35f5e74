"""Sources of static background images for the `backgrounds` variant (paper Appendix G.1).

Each source gives two disjoint pools, train and test, and returns background `i` of a pool as a
(size, size, 3) uint8 image. Sources: `procedural` (built in, no download), a folder of images,
and `cifar10:PATH` (the CIFAR-10 python batches, the paper's choice).
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import cv2
import numpy as np

from clasp_cli.errors import ClaspError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}
# CIFAR-10: the last 5,000 training images are held out as the test pool, as in the paper.
CIFAR_TEST_POOL = 5000


class BackgroundSource:
    """Two disjoint pools of background images, train and test."""

    name: str = ""

    def pool_size(self, split: str) -> int:
        """Number of images in a split's pool."""
        raise NotImplementedError

    def get(self, split: str, index: int, size: int) -> np.ndarray:
        """Background `index` of the split's pool as a (size, size, 3) uint8 RGB image."""
        raise NotImplementedError

    def describe(self) -> dict:
        """What goes into the dataset manifest."""
        return {"source": self.name, "train_pool": self.pool_size("train"), "test_pool": self.pool_size("test")}


class ProceduralBackgrounds(BackgroundSource):
    """Smooth colour noise mixed with stripes and blobs, a pure function of (split, index).

    Textures have edges and colours everywhere, as photos do, so the variant tests the same
    thing as CIFAR: the model must carry the static scene without z, and the edge detector fails.
    """

    name = "procedural"
    POOLS = {"train": 100_000, "test": 10_000}

    def pool_size(self, split: str) -> int:
        return self.POOLS[split]

    def get(self, split: str, index: int, size: int) -> np.ndarray:
        # Disjoint seeds per split: the test pool can never repeat a training texture.
        rng = np.random.default_rng([7919, 0 if split == "train" else 1, index])
        cells = int(rng.integers(2, 9))
        noise = rng.random((cells, cells, 3)).astype(np.float32)
        img = cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC)
        yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
        theta = rng.uniform(0, np.pi)
        freq = rng.uniform(2, 10)
        stripes = 0.5 + 0.5 * np.sin(2 * np.pi * freq * (np.cos(theta) * xx + np.sin(theta) * yy))
        color = rng.random(3).astype(np.float32)
        mix = rng.uniform(0.0, 0.6)
        img = (1 - mix) * img + mix * stripes[..., None] * color
        for _ in range(int(rng.integers(0, 4))):
            cx, cy, rad = rng.random(), rng.random(), rng.uniform(0.05, 0.25)
            blob = ((xx - cx) ** 2 + (yy - cy) ** 2) < rad**2
            img[blob] = rng.random(3)
        return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


class FolderBackgrounds(BackgroundSource):
    """Images from a folder: every fifth file (sorted by name) is in the test pool."""

    name = "folder"

    def __init__(self, folder: Path) -> None:
        if not folder.is_dir():
            raise ClaspError(f"background folder not found: {folder}")
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        readable = [p for p in files if cv2.imread(str(p), cv2.IMREAD_COLOR) is not None]
        if len(readable) < 2:
            raise ClaspError(f"background folder {folder} needs at least 2 readable images, found {len(readable)}")
        self.folder = folder
        self.pools = {
            "train": [p for i, p in enumerate(readable) if i % 5 != 4],
            "test": [p for i, p in enumerate(readable) if i % 5 == 4],
        }
        self._cache: dict[tuple[str, int, int], np.ndarray] = {}

    def pool_size(self, split: str) -> int:
        return len(self.pools[split])

    def get(self, split: str, index: int, size: int) -> np.ndarray:
        key = (split, index, size)
        if key not in self._cache:
            bgr = cv2.imread(str(self.pools[split][index]), cv2.IMREAD_COLOR)
            self._cache[key] = _square_resize(bgr[..., ::-1], size)
        return self._cache[key]

    def describe(self) -> dict:
        return {**super().describe(), "folder": str(self.folder.resolve())}


class _NumpyOnlyUnpickler(pickle.Unpickler):
    """Reads the CIFAR-10 python batches without executing arbitrary code: only the classes
    that a pickled dict of numpy arrays and lists needs are allowed."""

    ALLOWED = {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("_codecs", "encode"),
    }

    def find_class(self, module: str, name: str) -> object:
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a CIFAR batch")


class Cifar10Backgrounds(BackgroundSource):
    """The CIFAR-10 training images (python batches); the last 5,000 form the test pool."""

    name = "cifar10"

    def __init__(self, path: Path) -> None:
        folder = path / "cifar-10-batches-py" if (path / "cifar-10-batches-py").is_dir() else path
        batches = [folder / f"data_batch_{i}" for i in range(1, 6)]
        missing = [b.name for b in batches if not b.is_file()]
        if missing:
            raise ClaspError(f"{path} is not the CIFAR-10 python batches (missing {', '.join(missing)})")
        chunks = []
        for b in batches:
            try:
                with open(b, "rb") as fh:
                    d = _NumpyOnlyUnpickler(io.BytesIO(fh.read()), encoding="bytes").load()
                data = np.asarray(d[b"data"], np.uint8)
            except (pickle.UnpicklingError, KeyError, TypeError, ValueError, EOFError) as e:
                raise ClaspError(f"{b} is not a CIFAR-10 python batch ({e})") from None
            if data.ndim != 2 or data.shape[1] != 3072:
                raise ClaspError(f"{b} is not a CIFAR-10 python batch (data shape {data.shape})")
            chunks.append(data.reshape(-1, 3, 32, 32).transpose(0, 2, 3, 1))
        self.images = np.concatenate(chunks)
        self.path = path
        self.split_at = len(self.images) - CIFAR_TEST_POOL

    def pool_size(self, split: str) -> int:
        return self.split_at if split == "train" else len(self.images) - self.split_at

    def get(self, split: str, index: int, size: int) -> np.ndarray:
        img = self.images[index if split == "train" else self.split_at + index]
        return cv2.resize(img, (size, size), interpolation=cv2.INTER_LINEAR)

    def describe(self) -> dict:
        return {**super().describe(), "path": str(self.path.resolve())}


def _square_resize(img: np.ndarray, size: int) -> np.ndarray:
    """Centre-crop to a square, then resize to size×size."""
    h, w = img.shape[:2]
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    crop = np.ascontiguousarray(img[y0 : y0 + s, x0 : x0 + s])
    return cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)


def source_from_manifest(desc: dict) -> BackgroundSource:
    """The source a dataset manifest describes (its `backgrounds` entry), to draw held-out scenes."""
    kind = desc.get("source")
    if kind == "procedural":
        return ProceduralBackgrounds()
    if kind == "cifar10":
        return Cifar10Backgrounds(Path(desc["path"]))
    if kind == "folder":
        return FolderBackgrounds(Path(desc["folder"]))
    raise ClaspError(f"unknown background source {kind!r} in the checkpoint's data manifest")


def background_source(spec: str) -> BackgroundSource:
    """Parse `--backgrounds`: 'procedural', 'cifar10:PATH', or a folder path."""
    if spec == "procedural":
        return ProceduralBackgrounds()
    if spec.startswith("cifar10:"):
        return Cifar10Backgrounds(Path(spec[len("cifar10:") :]))
    return FolderBackgrounds(Path(spec))

import pickle
from pathlib import Path

import numpy as np
import pytest

from clasp_cli.errors import ClaspError
from clasp_cli.sim.backgrounds import Cifar10Backgrounds, FolderBackgrounds, background_source


def write_cifar(folder: Path, n: int = 1200) -> None:
    folder.mkdir()
    for i in range(1, 6):
        data = np.full((n, 3072), i * 40, np.uint8)
        with open(folder / f"data_batch_{i}", "wb") as fh:
            pickle.dump({b"data": data, b"labels": [0] * n}, fh)


def test_cifar_batches_give_disjoint_pools(tmp_path: Path) -> None:
    write_cifar(tmp_path / "cifar-10-batches-py")
    src = background_source(f"cifar10:{tmp_path}")
    assert isinstance(src, Cifar10Backgrounds)
    assert src.pool_size("train") == 6000 - 5000 and src.pool_size("test") == 5000
    img = src.get("train", 0, 64)
    assert img.shape == (64, 64, 3) and img[0, 0, 0] == 40
    assert src.get("test", 4999, 64)[0, 0, 0] == 200


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned",))


def test_cifar_loader_refuses_code_in_pickles(tmp_path: Path) -> None:
    write_cifar(tmp_path / "c")
    with open(tmp_path / "c" / "data_batch_3", "wb") as fh:
        pickle.dump({b"data": _Evil()}, fh)
    with pytest.raises(ClaspError, match="not a CIFAR-10 python batch"):
        Cifar10Backgrounds(tmp_path / "c")


def test_not_cifar_and_empty_folders_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ClaspError, match="not the CIFAR-10 python batches"):
        background_source(f"cifar10:{tmp_path}")
    (tmp_path / "junk.png").write_text("no image")
    with pytest.raises(ClaspError, match="at least 2 readable images"):
        FolderBackgrounds(tmp_path)

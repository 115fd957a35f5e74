"""Shared fixtures: a tiny dataset rendered once per test session."""

# The imports below come after the thread counts, which must be set before numpy loads.
# ruff: noqa: E402
import functools
import os

# numpy's OpenBLAS (and OpenMP) start a thread per core that spin-waits between the tests' tiny
# products; beside another job that spin took about 8 CPU-s of the suite. Set before numpy loads
# (torch imports it), and inherited by the tests' subprocesses.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import shutil
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import typer.testing
from typer.testing import CliRunner, Result

from clasp_cli.cli import app
from clasp_cli.data.generate import GenConfig, generate
from clasp_cli.model.config import TrainConfig

# typer's CliRunner builds the click command from the app on every invoke: ~60 ms, more than most
# refusals take. The app does not change during a session (tests patch what its commands call,
# never the commands), so it is built once.
typer.testing._get_command = functools.cache(typer.testing._get_command)

# The tests' models are tiny: one thread each, so that the suite does not spin-wait beside another job
# (the product chooses its own thread counts by the size of the work: clasp_cli.device.threads).
torch.set_num_threads(1)

# A model small enough to train in a test: 64×64 frames, every width tiny.
TINY = {
    "widths": (4, 8, 8, 16),
    "g_dim": 16,
    "lstm_hidden": 16,
    "lstm_layers": 1,
    "infer_hidden": (16,),
    "n_cond": 2,
    "n_future": 3,
    "comp_len": 2,
}
TINY_TRAIN = TrainConfig(steps=2, batch_size=2, eval_every=1000, sample_every=1000)


@pytest.fixture(scope="session")
def tiny_plain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 train + 4 test sequences of 6 frames, with a 2-sequence preview."""
    out = tmp_path_factory.mktemp("data") / "plain"
    generate(GenConfig(n_train=6, n_test=4, seq_len=6, seed=3), out, workers=1, preview=2, show_progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_plain: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step CLASP run of a tiny model on the tiny dataset: its last/ checkpoint."""
    from clasp_cli.model.config import ModelConfig
    from clasp_cli.train import train

    out = tmp_path_factory.mktemp("runs") / "tiny"
    train(tiny_plain, out, ModelConfig(**TINY), TINY_TRAIN, device="cpu", show_progress=False)
    return out / "last"


@pytest.fixture(scope="session")
def tiny_mapped(tiny_checkpoint: Path, tiny_plain: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of tiny_checkpoint with action maps fit on 4 labeled sequences."""
    from clasp_cli.commands.fit_map import fit_map_files
    from clasp_cli.model.maps import MapFit

    out = tmp_path_factory.mktemp("maps") / "tiny-mapped"
    fit_map_files(str(tiny_checkpoint), tiny_plain, 4, out, 2, MapFit(steps=50), "cpu")
    return out


def _tiny_labeled_run(data: Path, out: Path, kind: str) -> Path:
    from clasp_cli.model.config import ModelConfig
    from clasp_cli.train import train

    train(data, out, ModelConfig(**TINY, kind=kind), replace(TINY_TRAIN, labeled=4), device="cpu", show_progress=False)
    return out / "last"


@pytest.fixture(scope="session")
def tiny_supervised(tiny_plain: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step supervised (Oh et al.) run on 4 labeled sequences: its last/ checkpoint."""
    return _tiny_labeled_run(tiny_plain, tmp_path_factory.mktemp("runs") / "tiny-sup", kind="supervised")


@pytest.fixture(scope="session")
def tiny_agrawal(tiny_plain: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step forward/inverse (Agrawal et al.) run on 4 labeled sequences: its last/ checkpoint."""
    return _tiny_labeled_run(tiny_plain, tmp_path_factory.mktemp("runs") / "tiny-agrawal", kind="agrawal")


def run_cli(*args: object) -> Result:
    """Invoke the clasp command line in-process, every argument as a string."""
    return CliRunner().invoke(app, [str(a) for a in args])


def one_line_error(res: Result, needle: str) -> None:
    """The CLI failed on bad input as it must: exit 2, one line on stderr naming the problem."""
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "Traceback" not in res.output


@pytest.fixture
def packaged(tiny_mapped: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the mapped tiny checkpoint on a shelf of its own, read as a packaged checkpoint
    (`tiny-packaged`); returns its folder."""
    shelf = tmp_path / "shelf"
    shutil.copytree(tiny_mapped, shelf / "tiny-packaged")
    monkeypatch.setenv("CLASP_CHECKPOINTS", str(shelf))
    return shelf / "tiny-packaged"

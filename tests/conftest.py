"""Shared fixtures: a tiny dataset rendered once per test session."""

from pathlib import Path

import pytest

from clasp_cli.data.generate import GenConfig, generate


@pytest.fixture(scope="session")
def tiny_plain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 train + 4 test sequences of 6 frames, with a 2-sequence preview."""
    out = tmp_path_factory.mktemp("data") / "plain"
    generate(GenConfig(n_train=6, n_test=4, seq_len=6, seed=3), out, workers=1, preview=2, show_progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_plain: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step CLASP run of a tiny model on the tiny dataset: its last/ checkpoint."""
    from clasp_cli.model.config import ModelConfig, TrainConfig
    from clasp_cli.train import train

    out = tmp_path_factory.mktemp("runs") / "tiny"
    cfg = ModelConfig(
        widths=(4, 8, 8, 16),
        g_dim=16,
        lstm_hidden=16,
        lstm_layers=1,
        infer_hidden=(16,),
        n_cond=2,
        n_future=3,
        comp_len=2,
    )
    train(
        tiny_plain,
        out,
        cfg,
        TrainConfig(steps=2, batch_size=2, eval_every=1000, sample_every=1000),
        device="cpu",
        show_progress=False,
    )
    return out / "last"

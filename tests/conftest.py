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

"""The field's probes of a latent action space (eval/probes.py) and the readings of q(z)."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY, one_line_error
from conftest import run_cli as run

from clasp_cli.errors import ClaspError
from clasp_cli.eval.probes import knn_probe, linear_probe, mlp_probe
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import ModelConfig
from clasp_cli.model.inference import ACTIVE_STD, read_latents


def test_probes_read_an_action_code_and_not_the_pose_it_leaves_out() -> None:
    rng = np.random.default_rng(0)
    n = 2000
    seq = np.repeat(np.arange(n // 10), 10)
    u = rng.uniform(0, 40, (n, 1))
    pose = rng.uniform(-1, 1, (n, 2))
    z = np.concatenate([(u - 20) / 10, 0.01 * rng.standard_normal((n, 3))], 1)
    assert linear_probe(z, u, seq)["r2"] > 0.99 and linear_probe(z, u, seq)["mse"] < 0.5
    assert knn_probe(z, u, seq) > 0.95 and mlp_probe(z, u, seq)["r2"] > 0.95
    assert abs(linear_probe(z, pose, seq)["r2"]) < 0.05 and knn_probe(z, pose, seq) < 0.05


def test_probes_are_scored_on_sequences_they_were_not_fit_on() -> None:
    """A code that names its sequence, with a label constant within it: interleaved folds would
    find every label by its neighbours; fit and scored on different sequences, nothing is found."""
    rng = np.random.default_rng(1)
    seq = np.repeat(np.arange(200), 10)
    code = rng.standard_normal((200, 4))[seq] + 1e-3 * rng.standard_normal((2000, 4))
    y = rng.standard_normal((200, 1))[seq]
    assert knn_probe(code, y, seq) < 0.1 and mlp_probe(code, y, seq)["r2"] < 0.1


def test_readings_of_the_posterior() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY)).eval()
    x = torch.rand(2, 4, 3, 64, 64)
    mu, logvar = m.infer(x, m.encode(x)[0])
    with torch.no_grad():
        mean, active = read_latents(m, x, "mean"), read_latents(m, x, "active")
        a, b = read_latents(m, x, "sample", seed=3), read_latents(m, x, "sample", seed=3)
    torch.testing.assert_close(mean, mu)
    wide = (0.5 * logvar).exp() >= ACTIVE_STD
    assert wide.any() and (active[wide] == 0).all() and torch.equal(active[~wide], mu[~wide])
    assert torch.equal(a, b) and not torch.allclose(a, mean)
    with pytest.raises(ClaspError, match="unknown reading"):
        read_latents(m, x, "median")


def test_the_evaluation_reports_probes_composability_and_the_reading(
    tiny_plain: Path, tiny_checkpoint: Path, tmp_path: Path
) -> None:
    res = run(
        "transplant", "--data", tiny_plain, "--checkpoint", tiny_checkpoint, "--sequences", 4, "--reading", "active"
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    model = next(iter(doc["models"].values()))
    assert doc["reading"] == "active" and model["transplant"]["frames"] == 4 * 5
    probes = model["probes"]
    assert {"mean", "sample", "encoder_state", "active_dims"} <= probes.keys()
    assert {"u_linear", "u_knn_r2", "pose_linear", "pose_knn_r2"} <= probes["mean"].keys()
    assert {"r2", "mse"} == probes["sample"]["u_linear"].keys()
    comp = model["composability"]
    assert comp["steps"] == 2 and comp["latent_rel_error_mean"] >= 0
    assert comp["composed_vs_parts_deg"] is None or comp["composed_vs_parts_deg"] >= 0  # an untrained model's arm
    one_line_error(
        run("transplant", "--data", tiny_plain, "--checkpoint", tiny_checkpoint, "--reading", "median"),
        "'median' is not one of 'mean', 'active', 'sample'",
    )

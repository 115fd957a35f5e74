from pathlib import Path

import numpy as np
import pytest
import torch

from clasp_cli.errors import ClaspError
from clasp_cli.model.maps import MapFit, fit_maps, load_maps, map_errors, save_maps


def synthetic(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A latent that encodes u non-linearly in two of four dimensions, plus small noise."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(0, 40, n)
    r = np.radians(u * 4)
    z = np.stack([np.cos(r), np.sin(r), 0.01 * rng.normal(size=n), 0.01 * rng.normal(size=n)], 1)
    return z.astype(np.float32), u


def test_maps_learn_both_directions_and_survive_a_round_trip(tmp_path: Path) -> None:
    z, u = synthetic(2000, 0)
    maps = fit_maps(z, u, MapFit(steps=800))
    z_te, u_te = synthetic(500, 1)
    err = map_errors(maps, z_te, u_te)
    assert err["act_mean_abs_err_deg"] < 1.5
    assert err["lat_r2"] > 0.95
    save_maps(tmp_path, maps, {"labeled": 7})
    loaded, doc = load_maps(tmp_path)
    assert doc["labeled"] == 7 and doc["kind"] == "clasp-map"
    u_t = torch.tensor(u_te[:10], dtype=torch.float32)
    assert torch.allclose(loaded.latent(u_t), maps.latent(u_t))
    assert torch.allclose(loaded.action(torch.tensor(z_te[:10])), maps.action(torch.tensor(z_te[:10])))


def test_a_checkpoint_without_a_map_says_to_run_fit_map(tmp_path: Path) -> None:
    with pytest.raises(ClaspError, match="clasp fit-map"):
        load_maps(tmp_path)
    (tmp_path / "map.json").write_text("{")
    (tmp_path / "map.safetensors").write_bytes(b"junk")
    with pytest.raises(ClaspError, match="corrupt"):
        load_maps(tmp_path)


def test_a_one_number_vector_action_fits_as_a_scalar() -> None:
    """A LeRobot `action` of shape [1] (one joint, a gripper) arrives as (n, 1)."""
    from clasp_cli.data.actions import check_vector_range

    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (300, 1)).astype(np.float32)
    z = np.concatenate([u * 2, rng.normal(0, 0.01, (300, 3))], axis=1).astype(np.float32)
    maps = fit_maps(z, u, MapFit(steps=300))
    assert maps.u_dim == 1
    errs = map_errors(maps, z, u)
    assert errs["pairs"] == 300 and errs["act_mean_abs_err_deg"] < 0.2
    check_vector_range(np.array([0.5, -0.2]), [-1.0], [1.0])  # one number a step, the range as lists
    with pytest.raises(ClaspError, match="action 2"):
        check_vector_range(np.array([0.5, 1.5]), [-1.0], [1.0])

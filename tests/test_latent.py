import numpy as np

from clasp_cli.eval.latent import knn_r2, linear_r2, probe_report


def synthetic(n: int = 1000):
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 40, n)
    prev = rng.uniform(0, 360, n)
    return u, prev, rng


def features(angle_deg: np.ndarray) -> np.ndarray:
    rad = np.radians(angle_deg)
    return np.stack([np.cos(rad), np.sin(rad)], 1)


def test_an_action_code_passes_every_probe() -> None:
    u, prev, rng = synthetic()
    mu = np.zeros((len(u), 10))
    mu[:, 0] = (u - 20) / 10
    mu[:, 1:] = 0.01 * rng.standard_normal((len(u), 9))  # unused dimensions: tiny noise
    rep, pcs = probe_report(mu, u, features(prev))
    assert rep["pca_var_ratio"][0] > 0.95 and rep["pc1_pearson_u"] > 0.99
    assert rep["knn_r2_u"] > 0.95 and rep["knn_r2_z_from_u"] > 0.95
    assert rep["linear_r2_pose"] < 0.05 and pcs.shape == (len(u), 2)


def test_pose_and_winding_codes_fail_the_z_from_u_probe() -> None:
    u, prev, _ = synthetic()
    nxt = np.radians(prev + u)
    pose_code = np.stack([np.cos(nxt), np.sin(nxt)], 1)
    winding = np.stack([np.cos(3 * nxt), np.sin(3 * nxt), (u - 20) / 40], 1)
    for mu in (pose_code, winding):
        rep, _ = probe_report(mu, u, features(prev))
        assert rep["knn_r2_z_from_u"] < 0.3 and rep["pc1_pearson_u"] < 0.5
    # the pose probe sees the plain pose code, and is fooled by the winding one
    assert probe_report(pose_code, u, features(prev))[0]["knn_r2_pose"] > 0.9


def test_probes_agree_with_known_relations() -> None:
    x = np.linspace(0, 1, 400)[:, None]
    assert linear_r2(x, 3 * x[:, 0] + 1) > 0.99
    assert knn_r2(x, np.sin(12 * x[:, 0])) > 0.9 > linear_r2(x, np.sin(12 * x[:, 0]))


def test_a_two_dimensional_move_code_is_told_from_a_position_code() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1, 1, (1000, 3))
    move = rng.uniform(-0.1, 0.1, (1000, 2))
    mu = np.concatenate([move * 10, 0.01 * rng.standard_normal((1000, 8))], 1)
    rep, _ = probe_report(mu, move, pos)
    assert rep["knn_r2_u"] > 0.9 and rep["knn_r2_z_from_u"] > 0.9 and rep["knn_r2_pose"] < 0.1
    rep, _ = probe_report(np.concatenate([pos, move], 1), move, pos)
    assert rep["knn_r2_z_from_u"] < 0.5 and rep["knn_r2_pose"] > 0.5

import numpy as np

from clasp_cli.eval.latent import knn_r2, linear_r2, probe_report


def synthetic(n: int = 1000):
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 40, n)
    prev = rng.uniform(0, 360, n)
    return u, prev, rng


def test_an_action_code_passes_every_probe() -> None:
    u, prev, rng = synthetic()
    mu = np.zeros((len(u), 10))
    mu[:, 0] = (u - 20) / 10
    mu[:, 1:] = 0.01 * rng.standard_normal((len(u), 9))  # unused dimensions: tiny noise
    rep, pcs = probe_report(mu, u, prev)
    assert rep["pca_var_ratio"][0] > 0.95 and rep["pc1_pearson_u"] > 0.99
    assert rep["knn_r2_u"] > 0.95 and rep["knn_r2_z_from_u"] > 0.95
    assert rep["linear_r2_pose"] < 0.05 and pcs.shape == (len(u), 2)


def test_pose_and_winding_codes_fail_the_z_from_u_probe() -> None:
    u, prev, _ = synthetic()
    nxt = np.radians(prev + u)
    pose_code = np.stack([np.cos(nxt), np.sin(nxt)], 1)
    winding = np.stack([np.cos(3 * nxt), np.sin(3 * nxt), (u - 20) / 40], 1)
    for mu in (pose_code, winding):
        rep, _ = probe_report(mu, u, prev)
        assert rep["knn_r2_z_from_u"] < 0.3 and rep["pc1_pearson_u"] < 0.5
    # the pose probe sees the plain pose code, and is fooled by the winding one
    assert probe_report(pose_code, u, prev)[0]["knn_r2_pose"] > 0.9


def test_probes_agree_with_known_relations() -> None:
    x = np.linspace(0, 1, 400)[:, None]
    assert linear_r2(x, 3 * x[:, 0] + 1) > 0.99
    assert knn_r2(x, np.sin(12 * x[:, 0])) > 0.9 > linear_r2(x, np.sin(12 * x[:, 0]))

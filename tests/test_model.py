import math

import pytest
import torch

from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import ModelConfig
from clasp_cli.model.networks import kernel_alignment, kl_std_normal

TINY = dict(widths=(4, 8, 8, 16), g_dim=16, lstm_hidden=16, lstm_layers=1, infer_hidden=(16,), n_cond=2, n_future=3)


def frames(b: int = 2, t: int = 5) -> torch.Tensor:
    return torch.rand(b, t, 3, 64, 64)


@pytest.mark.parametrize("composable", [True, False])
def test_loss_is_finite_and_reports_its_parts(composable: bool) -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, composable=composable, comp_len=2))
    loss, logs = m.loss(frames())
    assert math.isfinite(loss.item())
    assert ("kl_nu" in logs) == composable and ("rec_comp" in logs) == composable
    loss.backward()
    assert all(p.grad is not None for n, p in m.named_parameters() if not n.startswith("adversary"))


def test_prefix_composition_decodes_every_cth_latent_from_frame_0() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, comp_len=2, comp_prefix=True))
    z = torch.randn(3, 4, 10)
    qs = m.compose_prefix(z, 2, 2)
    assert len(qs) == 2 and qs[0][0].shape == (3, 10)
    loss, logs = m.loss(frames(3))
    assert math.isfinite(loss.item()) and "rec_comp" in logs


def test_teacher_posterior_keeps_rollout_gradients_out_of_the_posterior() -> None:
    torch.manual_seed(0)
    x = frames(2)
    grads = {}
    for flag in (False, True):
        torch.manual_seed(0)
        m = CLASP(ModelConfig(**TINY, composable=False, teacher_posterior=flag))
        loss, _ = m.loss(x, n_cond=1)  # one conditioning frame: every step is a rollout step
        (loss - m.cfg.beta_z * 0).backward()
        grads[flag] = m.posterior.net[0].weight.grad.abs().sum().item()
    assert grads[False] > 0
    # only the KL term reaches q(z) now, which is far smaller than the reconstruction's pull
    assert grads[True] < grads[False]


def test_baseline_is_the_same_class_without_the_composer() -> None:
    clasp, base = CLASP(ModelConfig(**TINY)), CLASP(ModelConfig(**TINY, composable=False))
    assert hasattr(clasp, "composer") and not hasattr(base, "composer")
    assert type(clasp) is type(base)


def test_generator_never_sees_frames_after_conditioning() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY)).eval()
    x = frames(1, 5)
    z = torch.randn(1, 4, 10)
    a = m.generate(x[:, :1], z)
    x2 = x.clone()
    x2[:, 1:] = torch.rand_like(x2[:, 1:])  # other future frames: the rollout must not change
    b = m.generate(x2[:, :1], z)
    torch.testing.assert_close(a, b)
    assert a.shape == (1, 4, 3, 64, 64)
    # a different latent gives a different rollout
    assert not torch.allclose(m.generate(x[:, :1], z + 1.0), a)


def test_independence_penalty_is_reported_and_differentiable() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, independence=5.0))
    loss, logs = m.loss(frames(4))
    assert 0.0 <= logs["dep"] <= 1.0
    loss.backward()


def test_kernel_alignment_separates_dependence_from_independence() -> None:
    torch.manual_seed(0)
    a = torch.randn(300, 3)
    assert kernel_alignment(a, torch.randn(300, 5)) < 0.05
    assert kernel_alignment(a, torch.cat([a.sin(), 10 * a], dim=1)) > 0.5
    assert kernel_alignment(a, 100 * a) == pytest.approx(1.0, abs=1e-4)


def test_kl_of_standard_normal_is_zero() -> None:
    mu, logvar = torch.zeros(3, 10), torch.zeros(3, 10)
    assert torch.allclose(kl_std_normal(mu, logvar), torch.zeros(3))
    assert (kl_std_normal(mu + 1, logvar) > 0).all()


def test_supervised_model_learns_from_actions_and_needs_them() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, supervised=True))
    x, u = frames(), torch.rand(2, 4) * 40
    assert not hasattr(m, "posterior") and not hasattr(m, "composer")
    with pytest.raises(ValueError, match="action labels"):
        m.loss(x)
    loss, logs = m.loss(x, actions=u)
    loss.backward()
    assert logs["kl_z"] == 0.0 and all(p.grad is not None for p in m.parameters())
    m.eval()
    with pytest.raises(ValueError, match="actions between its conditioning frames"):
        m.generate(x[:, :2], m.embed_actions(u[:, 1:]))
    a = m.generate(x[:, :2], m.embed_actions(u[:, 1:]), m.embed_actions(u[:, :1]))
    b = m.generate(x[:, :2], m.embed_actions(u[:, 1:] + 20), m.embed_actions(u[:, :1]))
    assert a.shape == (2, 3, 3, 64, 64) and (a - b).abs().max() > 0  # the action changes the prediction


def test_beta_warmup_ramps_the_kl_weight_from_zero() -> None:
    m = CLASP(ModelConfig(**TINY, composable=False, beta_z=1.0, beta_warmup=100)).eval()
    x = frames()
    for step, weight in ((0, 0.0), (50, 0.5), (100, 1.0), (400, 1.0)):
        torch.manual_seed(0)
        loss, logs = m.loss(x, step=step, n_cond=2)
        assert loss.item() == pytest.approx(logs["rec"] + weight * logs["kl_z"], rel=1e-5)


def test_median_skips_come_from_the_conditioning_frames_median() -> None:
    m = CLASP(ModelConfig(**TINY, skips=True, skip_source="median")).eval()
    x = frames(2, 5)
    with torch.no_grad():
        _, skips = m.encode(x, n_cond=3)
        want = m.encoder(x[:, :3].median(dim=1).values)[1]
        for got, ref in zip(skips, want, strict=True):
            torch.testing.assert_close(got, ref)
        # the frames after the conditioning ones do not change the skips
        y = x.clone()
        y[:, 3:] = 0.0
        assert all(torch.equal(a, b) for a, b in zip(m.encode(y, n_cond=3)[1], skips, strict=True))
    loss, _ = m.train().loss(x, n_cond=3)
    loss.backward()

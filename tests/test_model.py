import math

import pytest
import torch

from clasp_cli.model.adversary import PatchCritic
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.composition import compose, composed, composed_mean, composition_targets
from clasp_cli.model.config import ModelConfig, _upgrade, build_config
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.motion import (
    SHIFT_TEMPERATURE,
    VOTE_TIE,
    changed_pixels,
    colour_kinds,
    kind_moves,
    kinds_by_motion,
    motion_weights,
    reconstruction,
    shift_costs,
    shift_votes,
)
from clasp_cli.model.networks import GaussianMLP, PixelMover, frozen, kl_std_normal

TINY = dict(widths=(4, 8, 8, 16), g_dim=16, lstm_hidden=16, lstm_layers=1, infer_hidden=(16,), n_cond=2, n_future=3)


def frames(b: int = 2, t: int = 5) -> torch.Tensor:
    return torch.rand(b, t, 3, 64, 64)


@pytest.mark.parametrize("kind", ["clasp", "baseline"])
def test_loss_is_finite_and_reports_its_parts(kind: str) -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, kind=kind, comp_len=2))
    loss, logs = m.loss(frames())
    assert math.isfinite(loss.item())
    assert ("kl_nu" in logs) == (kind == "clasp") and ("rec_comp" in logs) == (kind == "clasp")
    loss.backward()
    assert all(p.grad is not None for p in m.parameters())


def test_composition_decodes_frame_jC_from_frame_0() -> None:
    """L_comp compares the composition of z_1..z_jC, decoded in one step from frame 0, with frame jC."""
    cfg = ModelConfig(**TINY, comp_len=4)
    assert composition_targets(cfg, 15) == [4, 8, 12]
    assert composition_targets(cfg, 13) == [4, 8, 12]
    assert composition_targets(cfg, 12) == [4, 8]
    assert composition_targets(ModelConfig(**TINY, kind="baseline"), 15) == []
    assert composition_targets(ModelConfig(**TINY, comp_len=2, comp_frames=1), 15) == [2]  # in a carry's reach
    assert composition_targets(ModelConfig(**TINY, comp_len=2, comp_frames=3), 15) == [2, 4, 6]
    # frame 0 is the one it decodes from: changing frame jC changes L_comp, changing frame 1 does not
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, comp_len=2)).eval()
    x = frames(2, 5)
    with torch.no_grad():
        g, skips = m.encode(x)
        q_z = m.infer(x, g)
        z = q_z[0]

        def comp(frames_: torch.Tensor, g_: torch.Tensor) -> float:
            torch.manual_seed(1)
            return m.composition_term(frames_, g_, skips, z, q_z)[0].item()

        base = comp(x, g)
        moved_target, moved_other = x.clone(), x.clone()
        moved_target[:, 2] = 0.0  # frame jC = 2 is compared
        moved_other[:, 1] = 0.0
        assert comp(moved_target, g) != base and comp(moved_other, g) == base
        g_from, g_other = g.clone(), g.clone()
        g_from[:, 0] += 1.0  # the encoding of frame 0 is decoded from
        g_other[:, 1:] += 1.0
        assert comp(x, g_from) != base and comp(x, g_other) == base
        # and the ν that decodes it composes exactly the C latents before it
        assert len(compose(m.composer, z, [2, 4])) == 2 and compose(m.composer, z, [2, 4])[0][0].shape == (2, 10)


def test_a_summed_composition_is_the_sum_of_its_latents() -> None:
    """--comp-sum: no MLP_comp; ν_j is z_1 + … + z_jC, and q(ν_j) is the sum's of independent Gaussians."""
    m = CLASP(ModelConfig(**TINY, comp_len=2, comp_sum=True))
    assert not hasattr(m, "composer")
    mu, logvar = torch.randn(3, 6, 10), torch.randn(3, 6, 10)
    z = torch.randn(3, 6, 10)
    nu, q = composed(None, z, (mu, logvar), [2, 4])
    assert torch.allclose(nu[:, 1], z[:, :4].sum(1))
    assert torch.allclose(q[0][0], mu[:, 0] + mu[:, 1])
    assert torch.allclose(q[0][1].exp(), logvar[:, 0].exp() + logvar[:, 1].exp())
    assert torch.allclose(composed_mean(None, mu[:, :3]), mu[:, :3].sum(1))
    x = frames(2, 5)
    loss, logs = m.loss(x)
    loss.backward()  # the composed frame trains q(z) through the sum
    assert torch.isfinite(loss) and "rec_comp" in logs
    with pytest.raises(ValueError, match="comp_sum"):
        ModelConfig(**TINY, kind="baseline", comp_sum=True).check()


def test_a_composition_that_trains_the_latents_only() -> None:
    """--comp-latents-only: L_comp's gradient reaches q(z) and MLP_comp, not the generator or decoder (the
    encoder only where q(z) reads its encodings, as here)."""
    torch.manual_seed(0)
    x = frames(2, 5)
    for only in (False, True):
        m = CLASP(ModelConfig(**TINY, comp_len=2, comp_latents_only=only))
        g, skips = m.encode(x)
        q_z = m.infer(x, g)
        m.composition_term(x, g, skips, q_z[0], q_z)[0].backward()
        grads = {n: p.grad is not None and bool(p.grad.abs().sum() > 0) for n, p in m.named_parameters()}
        assert any(v for n, v in grads.items() if n.startswith("posterior."))
        assert any(v for n, v in grads.items() if n.startswith("composer."))
        for part in ("generator.", "decoder."):
            assert any(v for n, v in grads.items() if n.startswith(part)) is not only, part
    with pytest.raises(ValueError, match="comp_latents_only"):
        ModelConfig(**TINY, kind="baseline", comp_latents_only=True).check()


def test_the_loss_is_its_named_terms() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, comp_len=2)).eval()
    x = frames(2, 5)
    torch.manual_seed(3)
    loss, logs = m.loss(x, n_cond=2)
    want = float(logs["rec"] + m.cfg.beta_z * logs["kl_z"] + logs["rec_comp"] + m.cfg.beta_nu * logs["kl_nu"])
    assert loss.item() == pytest.approx(want, rel=1e-5)
    assert reconstruction(x, x).item() == 0.0


def test_teacher_posterior_keeps_rollout_gradients_out_of_the_posterior() -> None:
    x = frames(2, 6)
    grads = {}
    for flag in (False, True):
        torch.manual_seed(0)
        # β_z 0: what reaches q(z) is the reconstruction's pull alone
        m = CLASP(ModelConfig(**TINY, kind="baseline", teacher_posterior=flag, beta_z=0.0))
        infer, seen = m.infer, {}

        def kept(frames: torch.Tensor, g: torch.Tensor, infer=infer, seen=seen) -> tuple:
            mu, logvar = infer(frames, g)
            mu.retain_grad()
            seen["mu"] = mu
            return mu, logvar

        m.infer = kept
        loss, _ = m.loss(x, n_cond=2)  # z_1, z_2 drive teacher-forced steps, z_3.. the rollout's
        loss.backward()
        grads[flag] = seen["mu"].grad.abs().sum(dim=(0, 2))  # each step's z
    assert (grads[False] > 0).all()
    assert (grads[True][:2] > 0).all() and (grads[True][2:] == 0).all()


def test_baseline_is_the_same_class_without_the_composer() -> None:
    clasp, base = CLASP(ModelConfig(**TINY)), CLASP(ModelConfig(**TINY, kind="baseline"))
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


def test_kl_of_standard_normal_is_zero() -> None:
    mu, logvar = torch.zeros(3, 10), torch.zeros(3, 10)
    assert torch.allclose(kl_std_normal(mu, logvar), torch.zeros(3))
    assert (kl_std_normal(mu + 1, logvar) > 0).all()
    # bf16 inputs (autocast's Linear outputs): the KL still in fp32, as from fp32 inputs
    mu, logvar = torch.full((3, 10), 0.3), torch.full((3, 10), -0.01)
    kl = kl_std_normal(mu.bfloat16(), logvar.bfloat16())
    assert kl.dtype == torch.float32
    torch.testing.assert_close(kl, kl_std_normal(mu.bfloat16().float(), logvar.bfloat16().float()))


def test_supervised_model_learns_from_actions_and_needs_them() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, kind="supervised"))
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


def test_both_model_families_implement_the_planning_interface() -> None:
    torch.manual_seed(0)
    x = frames(1, 2)
    for model, drive in (
        (CLASP(ModelConfig(**TINY)).eval(), torch.randn(6, 3, 10)),
        (ForwardInverse(ModelConfig(**TINY, kind="agrawal")).eval(), torch.rand(6, 3) * 40),
    ):
        state = model.observe(x)
        last, decode = model.imagine(state, drive)
        phi = model.encoder(last)[0] if model.imagines_frames else last
        assert phi.shape == (6, 16) and (last.shape == (6, 3, 64, 64)) is model.imagines_frames
        if decode is not None:
            assert decode(2).shape == (3, 3, 64, 64)


def test_the_defaults_are_the_shipped_objective_and_the_paper_is_a_named_one() -> None:
    shipped, _ = build_config()
    assert shipped == ModelConfig() and shipped.beta_z == 1.0 and shipped.teacher_posterior
    paper, _ = build_config(objective="paper")
    assert paper.beta_z == 1e-2 and paper.comp_indicator and not paper.teacher_posterior
    _, train = build_config("paper", steps=7)
    assert train.steps == 7 and train.lr == 2e-4
    with pytest.raises(ValueError, match="unknown model"):
        build_config(kind="vae")


def test_older_configs_are_read_and_removed_experiments_refused() -> None:
    old = {"composable": False, "supervised": False, "forward_inverse": False, "comp_prefix": True, "independence": 0.0}
    assert _upgrade(dict(old)) == {"kind": "baseline"}
    assert _upgrade({"supervised": True})["kind"] == "supervised"
    with pytest.raises(ValueError, match="independence"):
        ModelConfig.from_dict({"independence": 0.5})
    assert ModelConfig.from_dict({"posterior_sigma": 1.0, "hard_masks": False}) == ModelConfig()
    for name, on in (
        ("posterior_sigma", 0.05),
        ("hard_masks", True),
        ("posterior_history", True),
        ("carry_from_context", True),
        ("mask_coherence", 1.0),
        ("tolerance", 1),
        ("residual_latent", True),
        ("coords", True),
        ("transport_weight", 5.0),
    ):
        with pytest.raises(ValueError, match=name):
            ModelConfig.from_dict({name: on})
    with pytest.raises(ValueError, match="z_dim"):
        ModelConfig.from_dict({"z_dim": 0})
    with pytest.raises(ValueError, match="beta_z"):
        ModelConfig.from_dict({"beta_z": float("nan")})


@pytest.mark.parametrize("reencode", [False, True])
@pytest.mark.parametrize("kind", ["clasp", "supervised"])
@pytest.mark.parametrize("output", ["draw", "move", "carry", "carry-rigid"])
def test_rollouts_from_a_shared_conditioning_equal_the_full_unroll(kind: str, output: str, reencode: bool) -> None:
    """The conditioning transitions are read once (Conditioning.state); every rollout from them
    must predict what unrolling the whole sequence would, and what the planner scores and keeps."""
    torch.manual_seed(0)
    rigid = output == "carry-rigid"
    cfg = ModelConfig(**TINY, kind=kind, output="carry" if rigid else output, rigid_carry=rigid, reencode=reencode)
    m = CLASP(cfg).eval()
    cond = frames(1, 3)
    z_cond = torch.randn(1, 2, 10)
    latents = torch.randn(4, 3, 10)
    with torch.no_grad():
        g, skips = m.encode(cond)
        feats = None if skips is None else [f.expand(4, *f.shape[1:]) for f in skips]
        z = torch.cat([z_cond.expand(4, -1, -1), latents], dim=1)
        full = m.unroll_frames(g.expand(4, -1, -1), z, cond.expand(4, -1, -1, -1, -1), feats)[:, 2:]
        c = m.condition(cond, z_cond)
        made = m.rollout(c, latents)
        torch.testing.assert_close(made, full, rtol=1e-5, atol=1e-5)
        # Each rollout's frames, made alone, are the batch's (the planner decodes the one it keeps).
        torch.testing.assert_close(m.rollout(c, latents[2:3])[0], made[2], rtol=1e-5, atol=1e-5)
        last, keep = m.imagine(c, latents)
        torch.testing.assert_close(last, made[:, -1], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(keep(1), made[1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("reencode", [False, True])
@pytest.mark.parametrize("output", ["draw", "carry"])
def test_reencode_reads_the_predicted_frame_in_place_of_the_generators_output(output: str, reencode: bool) -> None:
    """After the given frame, the generator's input is the encoding of the frame it predicted
    (reencode), or its own previous output (the paper's recurrence)."""
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, output=output, reencode=reencode)).eval()
    inputs, outputs = [], []

    def record(module: torch.nn.Module, inp: tuple, out: tuple) -> None:
        inputs.append(inp[0])
        outputs.append(out[0])

    m.generator.register_forward_hook(record)
    with torch.no_grad():
        x = m.generate(frames(1, 1), torch.randn(1, 2, 10))
        read = m.encoder(x[:, 0])[0] if reencode else outputs[0]
    torch.testing.assert_close(inputs[1][:, : m.cfg.g_dim], read)


def test_the_pixel_mover_moves_a_pixel_by_its_kernels_offset_and_copies_where_the_mask_says() -> None:
    mover = PixelMover(g_dim=8, kernels=2, size=9, image_size=16)
    prev = torch.zeros(1, 3, 16, 16)
    prev[0, :, 5, 5] = 1.0
    with torch.no_grad():
        mover.head.weight.zero_()
        taps = torch.full((2, 2, 9), -30.0)  # (x|y, kernel, tap)
        taps[0, :, 6] = 30.0  # along x, tap 6 of 0..8 reads two pixels to the right: a move 2 px left
        taps[1, :, 3] = 30.0  # along y, tap 3 reads one pixel up: a move 1 px down
        mover.head.bias.copy_(taps.flatten())
    pick = torch.zeros(1, 3 + len(mover.mask_bias), 16, 16)
    pick[:, 3 + 1] = 50.0  # the first kernel's mask everywhere
    moved = mover(pick, torch.zeros(1, 8), prev)
    assert (moved[0, 0] > 0.5).nonzero().tolist() == [[6, 3]]
    pick = torch.zeros(1, 3 + len(mover.mask_bias), 16, 16)
    pick[:, 3] = 50.0  # the copy mask: the previous frame as it was
    torch.testing.assert_close(mover(pick, torch.zeros(1, 8), prev), prev, atol=1e-6, rtol=0)


def move_left_2_down_1(mover: PixelMover) -> None:
    """One 9-tap kernel that moves every pixel 2 px left and 1 px down, whatever g says."""
    with torch.no_grad():
        mover.head.weight.zero_()
        taps = torch.full((2, 1, 9), -30.0)
        taps[0, :, 6] = 30.0  # along x, tap 6 of 0..8 reads two pixels to the right: 2 px left
        taps[1, :, 3] = 30.0  # along y, tap 3 reads one pixel up: 1 px down
        mover.head.bias.copy_(taps.flatten())


def test_carried_pixels_move_with_their_mask_and_the_drawing_fills_where_they_were() -> None:
    mover = PixelMover(g_dim=8, kernels=1, size=9, image_size=16, carry=True)
    prev = torch.full((1, 3, 16, 16), 0.5)
    prev[0, :, 5, 5] = 1.0
    move_left_2_down_1(mover)
    assert mover.mask_bias == (-4.0, -4.0)
    decoded = torch.zeros(1, 3 + 2, 16, 16)
    decoded[:, :3] = 0.25  # what the decoder draws: a floor darker than the frame's
    decoded[:, 3] = -50.0
    decoded[:, 3, 5, 5] = 50.0  # pick up the bright pixel only
    decoded[:, 4] = -50.0  # draw over nothing
    with torch.no_grad():
        out = mover(decoded, torch.zeros(1, 8), prev)[0, 0]
    assert float(out[6, 3]) == pytest.approx(1.0)  # carried
    assert float(out[5, 5]) == pytest.approx(0.25)  # its old place: drawn anew
    assert float(out[10, 10]) == pytest.approx(0.5)  # the rest: the frame as it was
    decoded[:, 3] = -50.0  # nothing picked up: the previous frame as it was
    torch.testing.assert_close(mover(decoded, torch.zeros(1, 8), prev), prev, atol=1e-6, rtol=0)


def test_a_pixel_carried_in_from_the_frames_edge_leaves_no_streak_behind() -> None:
    mover = PixelMover(g_dim=8, kernels=1, size=9, image_size=16, carry=True)
    prev = torch.full((1, 3, 16, 16), 0.5)
    prev[0, :, 0, 8] = 1.0  # an agent's pixel on the top row, carried 2 px left and 1 px down
    move_left_2_down_1(mover)
    decoded = torch.zeros(1, 3 + 2, 16, 16)
    decoded[:, :3] = 0.25
    decoded[:, 3] = -50.0
    decoded[:, 3, 0, 8] = 50.0  # pick it up
    decoded[:, 4] = -50.0
    with torch.no_grad():
        out = mover(decoded, torch.zeros(1, 8), prev)[0, 0]
    assert float(out[1, 6]) == pytest.approx(1.0)  # carried
    assert float(out[0, 6]) == pytest.approx(0.5)  # nothing carried in from above the frame


def test_a_rigid_carry_turns_a_link_about_its_joint_whole_and_starts_as_no_move() -> None:
    s = 32
    mover = PixelMover(g_dim=8, kernels=1, size=9, image_size=s, carry=True, rounded=True, rigid=True)
    prev = torch.full((1, 3, s, s), 0.5)
    prev[0, :, 16, 16:28] = 1.0  # a bright link from the frame's centre to the right
    decoded = torch.zeros(1, 3 + 2, s, s)
    decoded[:, :3] = 0.25  # the drawing: a darker floor
    decoded[:, 3] = -50.0
    decoded[:, 3, 16, 16:28] = 50.0  # pick the link up
    decoded[:, 4] = -50.0  # draw over nothing
    g = torch.randn(1, 8)
    with torch.no_grad():
        still = mover.eval()(decoded, g, prev)  # untrained: no motion, whatever g says
    torch.testing.assert_close(still, prev.expand_as(still), atol=1e-5, rtol=0)
    with torch.no_grad():
        mover.head.weight.zero_()  # the output at q reads R(a)·q: a quarter turn, so the link turns up
        mover.head.bias.copy_(torch.tensor([math.pi / 2, 0.0, 0.0]))
        out = mover.eval()(decoded, g, prev)[0, 0]
        soft = mover.train()(decoded, g, prev)[0, 0]
    bright = sorted(map(tuple, (out > 0.9).nonzero().tolist()))
    assert bright == [(y, 16) for y in range(4, 16)]  # all 12 pixels, standing straight up from the joint
    assert float(out[16, 20:28].max()) == pytest.approx(0.25)  # where it was: drawn anew
    assert float(out[28, 28]) == pytest.approx(0.5)  # the rest: the frame as it was
    assert float((soft - out).abs().max()) < 0.6  # trained bilinearly, to the same place
    with pytest.raises(ValueError, match="rigid_carry .* needs output carry"):
        ModelConfig(**TINY, rigid_carry=True).check()


def test_a_composed_frame_per_frame_weighs_as_one_predicted_frame() -> None:
    x = frames(2, 7)  # six predicted frames, one composed (frame 4)
    parts = {}
    for per_frame in (False, True):
        torch.manual_seed(0)
        m = CLASP(ModelConfig(**TINY, comp_len=4, comp_per_frame=per_frame))
        torch.manual_seed(1)
        loss, logs = m.loss(x, n_cond=2)
        parts[per_frame] = (float(loss.detach()), float(logs["rec_comp"]))
    (as_all, comp), (per_frame, comp_again) = parts[False], parts[True]
    assert comp == pytest.approx(comp_again) and comp > 1.0
    assert as_all - per_frame == pytest.approx(comp * (1 - 1 / 6), rel=1e-4)


@pytest.mark.parametrize("carry", [False, True])
def test_rounded_masks_move_a_pixel_whole_and_leave_no_ghost_when_predicting_only(carry: bool) -> None:
    prev = torch.full((1, 3, 16, 16), 0.5)
    prev[0, :, 5, 5] = 1.0
    mover = PixelMover(g_dim=8, kernels=1, size=9, image_size=16, carry=carry, rounded=True)
    move_left_2_down_1(mover)
    decoded = torch.zeros(1, 3 + len(mover.mask_bias), 16, 16)
    decoded[:, :3] = 0.5  # the drawing: the floor
    if carry:
        decoded[:, 3] = -50.0
        decoded[:, 3, 5, 5] = 0.4  # the bright pixel picked up at 0.6 only
        decoded[:, 4] = -50.0  # draw over nothing
    else:
        decoded[:, 3] = 50.0  # the copy everywhere ...
        decoded[:, 3, 6, 3] = 0.0
        decoded[:, 4, 6, 3] = 0.4  # ... but where the pixel lands: moved at 0.4, copied at 0.3
    with torch.no_grad():
        soft = mover.train()(decoded, torch.zeros(1, 8), prev)[0, 0]
        rounded = mover.eval()(decoded, torch.zeros(1, 8), prev)[0, 0]
    assert 0.55 < float(soft[6, 3]) < 0.95  # training: part of the pixel arrives ...
    assert float(rounded[6, 3]) == pytest.approx(1.0)  # predicting: all of it
    if carry:
        assert float(soft[5, 5]) > 0.55  # ... and a ghost stays behind
        assert float(rounded[5, 5]) == pytest.approx(0.5)


def test_a_posterior_that_reads_the_frames_sees_each_pair_and_trains() -> None:
    torch.manual_seed(0)
    m = CLASP(ModelConfig(**TINY, output="carry", posterior_frames=True))
    x = frames(2, 4)
    with torch.no_grad():
        m.eval()  # batch norm's running statistics: each pair read on its own
        g = m.encode(x)[0]
        before = m.infer(x, g)[0]
        moved = x.clone()
        moved[:, 3] = 1.0 - moved[:, 3]  # frame 3 changes: only the pair (2, 3) may read otherwise
        after = m.infer(moved, g)[0]  # the same encodings: what changes is read from the pixels
    assert not torch.allclose(before[:, 2], after[:, 2]) and torch.allclose(before[:, :2], after[:, :2])
    loss, _ = m.train().loss(x, n_cond=2)
    loss.backward()
    assert m.pair_encoder.stages[0][0].weight.grad.abs().sum() > 0


def test_the_warm_up_scales_the_kl_of_z_and_its_noise() -> None:
    m = CLASP(ModelConfig(**TINY, kind="baseline", beta_z=2.0, beta_warmup=10))
    x = frames(2, 4)
    logs = {}
    for scale in (1.0, 0.0):
        m.beta_scale.fill_(scale)
        for seed in (0, 1):
            torch.manual_seed(seed)
            loss, log = m.loss(x, n_cond=2)
            logs[scale, seed] = (loss.item(), float(log["rec"]), float(log["kl_z"]))
    full, rec, kl = logs[1.0, 0]
    assert full == pytest.approx(rec + 2.0 * kl)
    assert logs[1.0, 1][1] != pytest.approx(rec)  # z sampled
    warm, rec0, _ = logs[0.0, 0]
    assert warm == pytest.approx(rec0) and logs[0.0, 1][1] == pytest.approx(rec0)  # z = μ, no KL


def test_sample_noise_scales_what_the_generator_trains_on_and_not_the_kl() -> None:
    """At 0 the generator trains on z = μ (the same reconstruction whatever the draw) while the KL
    of q(z) still counts; at 0.5 the draw matters again."""
    x = frames(2, 4)
    recs = {}
    for noise in (0.0, 0.5):
        torch.manual_seed(0)
        m = CLASP(ModelConfig(**TINY, kind="baseline", beta_z=2.0, sample_noise=noise))
        for seed in (0, 1):
            torch.manual_seed(seed)
            loss, log = m.loss(x, n_cond=2)
            recs[noise, seed] = float(log["rec"])
            assert loss.item() == pytest.approx(float(log["rec"]) + 2.0 * float(log["kl_z"]))
    assert recs[0.0, 0] == pytest.approx(recs[0.0, 1])
    assert recs[0.5, 0] != pytest.approx(recs[0.5, 1])


def test_free_nats_send_no_kl_gradient_below_them_and_the_papers_above() -> None:
    x = frames(2, 4)
    grads = []
    for free, beta_z in ((1e3, 1.0), (0.0, 0.0), (0.0, 1.0)):
        torch.manual_seed(0)
        m = CLASP(ModelConfig(**TINY, kind="baseline", kl_free=free, beta_z=beta_z))
        torch.manual_seed(1)
        loss, logs = m.loss(x, n_cond=2)
        assert float(logs["kl_z"]) < 1e3
        assert loss.item() == pytest.approx(float(logs["rec"]) + beta_z * max(free, float(logs["kl_z"])))
        loss.backward()
        grads.append(torch.cat([p.grad.flatten() for n, p in m.named_parameters() if n.startswith("posterior.")]))
    free_grad, no_kl_grad, paper_grad = grads
    assert torch.allclose(free_grad, no_kl_grad)  # below the free nats: the reconstruction's gradient only
    assert not torch.allclose(free_grad, paper_grad)


@pytest.mark.parametrize("kind", ["clasp", "baseline"])
def test_with_the_latent_transform_z_multiplies_the_generators_output(kind: str) -> None:
    """latent_transform: the generator's output is W_dec((W_enc h) ⊙ (W_a z)), as the supervised
    model's is with its action: z = 0 then gives the output of a zero product, whatever h is."""
    torch.manual_seed(0)
    plain = CLASP(ModelConfig(**TINY, kind=kind))
    m = CLASP(ModelConfig(**TINY, kind=kind, latent_transform=True))
    assert not hasattr(plain, "transform") and hasattr(m, "transform")
    g = torch.rand(3, 2, TINY["g_dim"]) * 2 - 1
    zero = m.unroll(g, torch.zeros(3, 2, m.cfg.z_dim))
    assert torch.allclose(zero, m.transform.dec(torch.zeros(m.cfg.factors)).expand_as(zero))
    loss, _ = m.loss(frames(), n_cond=2)
    loss.backward()
    assert m.transform.act.weight.grad.abs().sum() > 0 and m.posterior.net[0].weight.grad.abs().sum() > 0
    assert CLASP(ModelConfig(**TINY, kind="supervised", latent_transform=False)).cfg.transforms


def test_shift_costs_are_the_softmin_of_each_shifts_error_on_the_changed_pixels() -> None:
    torch.manual_seed(0)
    b, s, r = 2, 16, 3
    prev, cur = torch.rand(b, 3, s, s), torch.rand(b, 3, s, s)
    changed = (torch.rand(b, 1, s, s) > 0.7).float()
    padded = torch.nn.functional.pad(prev, (r, r, r, r))  # zeros beyond the frame
    err = torch.zeros(b, 2 * r + 1, 2 * r + 1)
    for i, dy in enumerate(range(-r, r + 1)):
        for j, dx in enumerate(range(-r, r + 1)):
            shifted = padded[:, :, r - dy : r - dy + s, r - dx : r - dx + s]  # prev(p − d)
            err[:, i, j] = (changed * (cur - shifted).pow(2)).flatten(1).sum(-1) / changed.flatten(1).sum(-1)
    expected = (-err.flatten(1) / SHIFT_TEMPERATURE).softmax(-1) * (2 * r + 1)  # a peak at unit scale
    assert torch.allclose(shift_costs(cur, prev, changed, r), expected, atol=1e-5)
    still = shift_costs(cur, prev, torch.zeros(b, 1, s, s), r)
    assert torch.allclose(still, torch.full_like(still, 1 / (2 * r + 1)))  # nothing changed: no shift preferred


def test_shift_votes_count_each_changed_pixels_best_shift_of_its_neighbourhood() -> None:
    torch.manual_seed(0)
    b, s, r = 2, 10, 2
    prev, cur = torch.rand(b, 3, s, s), torch.rand(b, 3, s, s)
    changed = (torch.rand(b, 1, s, s) > 0.8).float()
    padded = torch.nn.functional.pad(prev, (r, r, r, r), mode="replicate")  # the frame's edge replicated
    shifts = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)]
    expected = torch.zeros(b, len(shifts))
    for f, y, x in changed[:, 0].nonzero().tolist():
        err = []
        for dy, dx in shifts:
            near = [(y + oy, x + ox) for oy in (-1, 0, 1) for ox in (-1, 0, 1) if 0 <= y + oy < s and 0 <= x + ox < s]
            err.append(
                sum(float((cur[f, :, qy, qx] - padded[f, :, qy - dy + r, qx - dx + r]).pow(2).sum()) for qy, qx in near)
            )
        tied = torch.tensor(err) <= min(err) + VOTE_TIE  # shifts as good as the best share the vote
        expected[f] += tied / tied.sum()
    expected = expected / expected.sum(-1, keepdim=True) * (2 * r + 1)  # shift_costs' scale
    torch.testing.assert_close(shift_votes(cur, prev, changed, r), expected)
    still = shift_votes(cur, prev, torch.zeros(b, 1, s, s), r)
    assert torch.allclose(still, torch.full_like(still, 1 / (2 * r + 1)))  # nothing changed: no shift preferred


def test_shift_votes_keep_a_small_discs_move_where_a_larger_body_moves_otherwise() -> None:
    """A 4-px disc pushes a textured 12-px block: the block's changed pixels outnumber the disc's, so
    the frame-wide costs peak at the block's move alone; the votes keep a peak at the disc's as well."""
    prev = torch.full((1, 3, 64, 64), 0.9)
    block = 0.3 + 0.4 * torch.rand(3, 12, 12, generator=torch.Generator().manual_seed(0))  # a texture
    cur = prev.clone()
    prev[0, :, 30:42, 30:42] = block
    cur[0, :, 31:43, 30:42] = block  # moved 1 down: nearly every pixel of it changes
    prev[0, :, 24:28, 33:37] = torch.tensor([0.1, 0.1, 0.8])[:, None, None]  # the disc, above it
    cur[0, :, 27:31, 35:39] = torch.tensor([0.1, 0.1, 0.8])[:, None, None]  # moved 3 down, 2 right
    r = 8

    def index(dy: int, dx: int) -> int:
        return (dy + r) * (2 * r + 1) + dx + r

    votes = shift_votes(cur, prev, changed_pixels(cur, prev, dilate=False), r)[0]
    costs = shift_costs(cur, prev, changed_pixels(cur, prev), r)[0]
    top = set(votes.topk(2).indices.tolist())
    assert top == {index(1, 0), index(3, 2)}
    assert int(costs.argmax()) == index(1, 0) and costs[index(3, 2)] < 0.01 * costs.max()


def test_colour_kinds_find_a_small_discs_colour_and_its_centre_follows_it() -> None:
    """A 4-px blue disc moves over a grey floor while it pushes a larger red block another way: the
    kinds fitted on the changed pixels include the disc's colour, and that kind's centre reads the
    disc's move to a tenth of a pixel, unmoved by the block and the floor; a kind not in view reads
    no move."""
    blue, red = torch.tensor([0.2, 0.3, 0.9]), torch.tensor([0.9, 0.2, 0.2])

    def frame(disc: tuple[int, int], block: tuple[int, int]) -> torch.Tensor:
        f = torch.full((3, 48, 48), 0.85)
        f[:, block[0] : block[0] + 12, block[1] : block[1] + 12] = red[:, None, None]
        f[:, disc[0] : disc[0] + 4, disc[1] : disc[1] + 4] = blue[:, None, None]
        return f

    discs, blocks = [(8, 8), (10, 11), (13, 13)], [(30, 20), (29, 22), (27, 25)]
    clip = torch.stack([frame(d, b) for d, b in zip(discs, blocks, strict=True)])[None]
    kinds = colour_kinds(clip, 3)
    assert torch.cdist(kinds, blue[None]).min() < 0.02
    moves = kind_moves(clip, kinds).view(1, 2, 3, 3)  # (B, pairs, kind, (Δx·p, Δy·p, p))
    k = int(torch.cdist(kinds, blue[None]).argmin())
    step = moves[0, :, k]
    true = torch.tensor([[3.0, 2.0], [2.0, 3.0]]) / 4.0  # (Δx, Δy) in units of 4 px
    torch.testing.assert_close(step[:, :2] / step[:, 2:], true, atol=0.1 / 4, rtol=0)
    assert (step[:, 2] > 0.7).all()
    green = torch.tensor([[0.0, 1.0, 0.0]])  # nowhere in the frames
    absent = kind_moves(clip, torch.cat([kinds, green])).view(2, 4, 3)[:, 3]
    assert absent.abs().max() < 0.01


def test_colour_kinds_are_read_beside_the_shift_costs_or_alone() -> None:
    """q(z) reads the kinds' moves beside the shift costs, or in place of the encodings; the loss
    is finite and a checkpoint's config rebuilds the same colours."""
    kinds = dict(colour_kinds=2, kind_colours=(50, 80, 230, 240, 240, 240))
    alone = CLASP(ModelConfig(**TINY, **kinds))
    beside = CLASP(ModelConfig(**TINY, **kinds, posterior_shifts=True))
    assert alone.posterior.net[0].in_features == 6
    assert beside.posterior.net[0].in_features == 17**2 + 6
    loss, _ = alone.loss(frames())
    assert math.isfinite(loss.item())
    again = CLASP(ModelConfig.from_dict(alone.cfg.to_dict()))
    torch.testing.assert_close(again.kind_colours, torch.tensor([[50, 80, 230], [240, 240, 240]]) / 255.0)
    with pytest.raises(ValueError, match="kind_colours must be 2 RGB colours"):
        ModelConfig(**TINY, colour_kinds=2, kind_colours=(1, 2, 3)).check()


def test_the_kind_that_moves_in_every_frame_comes_first_and_q_z_can_read_it_alone() -> None:
    """A blue disc moves in every frame, a red block in one pair of four, the floor never: the disc's
    kind is first, the floor's last. With posterior_kinds 1 q(z) reads that kind's three numbers
    only; more kinds than there are is refused."""
    blue, red = torch.tensor([0.2, 0.3, 0.9]), torch.tensor([0.9, 0.2, 0.2])
    clip = torch.full((1, 5, 3, 48, 48), 0.85)
    for t, (disc, block) in enumerate([(4, 20), (9, 20), (14, 26), (19, 26), (24, 26)]):
        clip[0, t, :, 30:42, block : block + 12] = red[:, None, None]
        clip[0, t, :, disc : disc + 4, 8:12] = blue[:, None, None]
    kinds = torch.stack([torch.tensor([0.85, 0.85, 0.85]), red, blue])
    assert kinds_by_motion(clip, kinds).tolist() == [2, 1, 0]
    cfg = dict(colour_kinds=2, kind_colours=(50, 80, 230, 240, 240, 240))
    one = CLASP(ModelConfig(**TINY, **cfg, posterior_kinds=1))
    assert one.posterior.net[0].in_features == 3
    assert math.isfinite(one.loss(frames())[0].item())
    with pytest.raises(ValueError, match="posterior_kinds"):
        ModelConfig(**TINY, **cfg, posterior_kinds=3).check()


def test_weighted_votes_count_each_pixel_by_its_weight() -> None:
    """Weights of one change nothing; a block's pixels weighed near zero leave only the disc's move;
    the gradient reaches the weights."""
    torch.manual_seed(0)
    prev = torch.full((1, 3, 32, 32), 0.9)
    cur = prev.clone()
    prev[0, :, 10:20, 10:20] = 0.5
    cur[0, :, 11:21, 10:20] = 0.5  # the block, moved 1 down
    prev[0, :, 4:7, 12:15] = torch.tensor([0.1, 0.1, 0.8])[:, None, None]
    cur[0, :, 6:9, 13:16] = torch.tensor([0.1, 0.1, 0.8])[:, None, None]  # the disc, 2 down and 1 right
    changed, r = changed_pixels(cur, prev, dilate=False), 4
    plain = shift_votes(cur, prev, changed, r)
    torch.testing.assert_close(shift_votes(cur, prev, changed, r, torch.ones(1, 1, 32, 32)), plain)
    blue = (cur[:, 2:] - cur[:, :1] > 0.5).float()  # the disc where it is now
    weights = (1e-6 + blue).requires_grad_()
    votes = shift_votes(cur, prev, changed, r, weights)[0]
    assert int(votes.argmax()) == (2 + r) * (2 * r + 1) + 1 + r and votes.max() > 0.9 * (2 * r + 1)
    votes[(1 + r) * (2 * r + 1) + r].backward()  # the block's shift
    assert weights.grad.abs().sum() > 0


def test_vote_weights_start_at_one_and_learn_in_training() -> None:
    torch.manual_seed(0)
    cfg = ModelConfig(**TINY, output="carry", posterior_shifts=True, shift_votes=True, vote_weights=True)
    m = CLASP(cfg)
    x = torch.rand(2, cfg.seq_len, 3, 64, 64)
    assert torch.all(m.vote_weigher(torch.cat([x[:, 1], x[:, 0]], 1)) == 0)  # exp(0): every vote counts 1
    m.loss(x)[0].backward()
    assert m.vote_weigher[-1].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="vote_weights .* needs shift_votes"):
        ModelConfig(**TINY, posterior_shifts=True, vote_weights=True).check()


def test_shift_votes_need_the_posterior_to_read_shifts() -> None:
    with pytest.raises(ValueError, match="shift_votes .* needs posterior_shifts"):
        ModelConfig(**TINY, shift_votes=True).check()
    assert ModelConfig(**TINY, posterior_shifts=True, shift_votes=True).check() is None


@pytest.mark.parametrize("votes", [False, True])
def test_a_posterior_that_reads_shift_costs_finds_a_discs_move(votes: bool) -> None:
    """q(z)'s shift input (costs or votes) peaks at the move of a 4-px disc on a floor, from the two
    frames alone."""
    x = torch.ones(1, 2, 3, 64, 64)
    x[0, 0, :2, 20:24, 30:34] = 0.2
    x[0, 1, :2, 22:26, 33:37] = 0.2  # moved 2 down, 3 right
    cfg = ModelConfig(**TINY, output="carry", posterior_frames=True, posterior_shifts=True, shift_votes=votes)
    m = CLASP(cfg)
    seen = {}
    m.posterior.register_forward_pre_hook(lambda _, args: seen.setdefault("input", args[0]))
    m.eval().infer(x, m.encode(x)[0])
    costs = seen["input"][0, 0, TINY["g_dim"] :].view(17, 17)  # the default kernel's 17×17 shifts
    best = int(costs.argmax())
    # the peak holds a third of the input or more (votes: the erased pixels spread theirs thin)
    assert (best // 17 - 8, best % 17 - 8) == (2, 3) and costs.max() > 17 / 3


def test_a_unit_posterior_starts_with_a_mean_at_its_inputs_scale_and_one_sigma_for_all() -> None:
    torch.manual_seed(0)
    x = torch.randn(512, 64)
    default, unit = GaussianMLP(64, (32, 16), 4), GaussianMLP(64, (32, 16), 4, unit=True)
    with torch.no_grad():
        (mu_d, _), (mu_u, logvar_u) = default(x), unit(x)
    assert mu_d.std(0).mean() < 0.2 < 0.5 < mu_u.std(0).mean() < 2.0  # the default's mean is near a constant
    assert torch.allclose(logvar_u, torch.zeros_like(logvar_u))


def test_motion_weights_favour_what_changes_and_keep_the_terms_scale() -> None:
    source = torch.zeros(2, 3, 3, 16, 16)
    target = source.clone()
    target[:, :, :, 4, 4] = 1.0  # one pixel appears in every frame
    w = motion_weights(target, source, 10.0)
    torch.testing.assert_close(w.mean(dim=(-2, -1)), torch.ones(2, 3, 1))
    assert w[0, 0, 0, 4, 4] > 5 and w[0, 0, 0, 5, 5] == w[0, 0, 0, 4, 4]  # dilated by a pixel
    assert w[0, 0, 0, 10, 10] < 1
    torch.testing.assert_close(motion_weights(source, source, 10.0), torch.ones(2, 3, 1, 16, 16))
    # The weighted term is the plain one where nothing moves, and is logged beside it.
    m = CLASP(ModelConfig(**TINY, motion_weight=10.0, output="move"))
    dot = torch.zeros(2, 5, 3, 64, 64)
    for t in range(5):
        dot[:, t, :, 30, 10 + 4 * t] = 1.0  # a pixel that moves, on a floor that does not
    _, logs = m.loss(dot, n_cond=2)
    assert "rec_plain" in logs and float(logs["rec"]) != float(logs["rec_plain"])


def test_kind_weights_give_a_small_disc_what_a_larger_body_gets() -> None:
    """A 2×2 disc and a 10×10 block move on a floor: with the weight shared among the colour kinds,
    the disc's changed pixels weigh more than the block's, where plainly they weigh the same; the
    changed pixels keep their total weight, and still frames weigh 1 everywhere."""
    floor, disc, block = (0.9, 0.9, 0.9), (0.1, 0.1, 0.8), (0.8, 0.1, 0.1)
    source = torch.tensor(floor)[:, None, None].repeat(1, 32, 32)[None, None].clone()
    target = source.clone()
    source[..., 4:6, 4:6] = torch.tensor(disc)[:, None, None]
    target[..., 4:6, 7:9] = torch.tensor(disc)[:, None, None]
    source[..., 15:25, 15:25] = torch.tensor(block)[:, None, None]
    target[..., 16:26, 15:25] = torch.tensor(block)[:, None, None]
    colours = torch.tensor([floor, disc, block])
    plain, shared = motion_weights(target, source, 10.0), motion_weights(target, source, 10.0, colours)
    changed = changed_pixels(target, source).bool()
    frames = torch.cat([target, source], 2)[0, 0]  # the colours of both frames, 6 channels
    on_disc = changed[0, 0, 0] & ((frames[2] > 0.5) & (frames[0] < 0.5) | (frames[5] > 0.5) & (frames[3] < 0.5))
    on_block = changed[0, 0, 0] & ((frames[0] < 0.85) & (frames[1] < 0.5) | (frames[3] < 0.85) & (frames[4] < 0.5))
    on_block &= ~on_disc
    assert plain[0, 0, 0][on_disc].mean() == pytest.approx(float(plain[0, 0, 0][on_block].mean()))
    assert shared[0, 0, 0][on_disc].mean() > 3 * shared[0, 0, 0][on_block].mean()
    torch.testing.assert_close(shared[changed].sum(), plain[changed].sum(), rtol=1e-4, atol=0)
    torch.testing.assert_close(motion_weights(source, source, 10.0, colours), torch.ones_like(plain))


def test_the_adversary_trains_each_player_on_its_own_term() -> None:
    """The critic gives a logit a patch; frozen, it passes the gradient to the frames and takes
    none itself, and is whole again after; in the supervised model's loss both the critic and the
    decoder are trained by the one loss, and a model without the weight has no critic."""
    critic = PatchCritic()
    fake, before = torch.rand(2, 3, 64, 64, requires_grad=True), torch.rand(2, 3, 64, 64)
    assert critic(fake, before).shape == (2, 1, 8, 8)
    with frozen(critic):
        critic(fake, before).sum().backward()
    assert fake.grad.abs().sum() > 0 and all(p.grad is None for p in critic.parameters())
    assert all(isinstance(p, torch.nn.Parameter) for p in critic.parameters())
    cfg = dict(TINY, kind="supervised", action_dim=1)
    assert CLASP(ModelConfig(**cfg)).critic is None
    m = CLASP(ModelConfig(**cfg, adversarial_weight=10.0))
    loss, logs = m.loss(frames(), actions=torch.randn(2, 4))
    assert float(logs["rec"]) > float(logs["rec_plain"])
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in m.critic.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.decoder.parameters())


def test_a_96_px_model_makes_96_px_frames_and_other_sizes_are_refused() -> None:
    m = CLASP(ModelConfig(**TINY, image_size=96, output="move")).eval()
    with torch.no_grad():
        out = m.generate(torch.rand(1, 2, 3, 96, 96), torch.randn(1, 3, 10))
    assert out.shape == (1, 3, 3, 96, 96)
    with pytest.raises(ValueError, match="halve down"):
        ModelConfig(**TINY, image_size=80).check()


def test_a_128_px_run_takes_a_fifth_narrower_width_and_makes_128_px_frames() -> None:
    cfg, _ = build_config(image_size=128)
    assert cfg.widths == (8, *ModelConfig.widths)
    assert build_config(image_size=96)[0].widths == ModelConfig.widths
    with pytest.raises(ValueError, match="halve down"):  # widths given are kept as given
        build_config(image_size=128, widths=(4, 8, 8, 16))
    tiny = {**TINY, "widths": (2, *TINY["widths"])}
    m = CLASP(ModelConfig(**tiny, image_size=128)).eval()
    with torch.no_grad():
        out = m.generate(torch.rand(1, 2, 3, 128, 128), torch.randn(1, 3, 10))
    assert out.shape == (1, 3, 3, 128, 128)

import numpy as np
import pytest

from clasp_cli.sim.reacher import ARM_COLOR, BACKGROUND_RGB, Appearance, Reacher


def arm_pixels(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Display coordinates (x right, y up, origin at the centre) of arm-coloured pixels."""
    d = np.linalg.norm(frame.astype(float) - np.array(ARM_COLOR) * 255, axis=-1)
    ys, xs = np.nonzero(d < 60)
    s = frame.shape[0]
    return xs + 0.5 - s / 2, s / 2 - (ys + 0.5)


@pytest.fixture(scope="module")
def reacher():
    with Reacher(size=64, supersample=2) as r:
        yield r


@pytest.mark.parametrize("angle", [0.0, 90.0, 180.0, 270.0, 33.0])
def test_angle_convention_ccw_as_displayed(reacher: Reacher, angle: float) -> None:
    reacher.reset(angle)
    x, y = arm_pixels(reacher.render())
    assert len(x) > 20
    got = np.degrees(np.arctan2(y.mean(), x.mean())) % 360
    assert abs((got - angle + 180) % 360 - 180) < 1.0


def test_step_rotates_counter_clockwise_and_wraps(reacher: Reacher) -> None:
    reacher.reset(350.0)
    assert reacher.step(20.0) == pytest.approx(10.0)
    assert reacher.step(-15.0) == pytest.approx(355.0)


def test_render_is_uint8_rgb_on_blue(reacher: Reacher) -> None:
    reacher.reset(0.0)
    f = reacher.render()
    assert f.shape == (64, 64, 3) and f.dtype == np.uint8
    assert tuple(f[2, 2]) == BACKGROUND_RGB


def test_appearance_changes_arm_length() -> None:
    with Reacher(Appearance(arm_length=0.5), size=64, supersample=1) as short:
        short.reset(0.0)
        x_short, _ = arm_pixels(short.render())
        short.set_appearance(Appearance(arm_length=1.0))
        x_long, _ = arm_pixels(short.render())
    assert x_long.max() - x_short.max() > 10


def test_background_is_composited_under_the_arm() -> None:
    bg = np.zeros((32, 32, 3), np.uint8)
    bg[..., 1] = 200
    with Reacher(size=32, supersample=1, background=bg) as r:
        r.reset(0.0)
        f = r.render()
    assert tuple(f[0, 0]) == (0, 200, 0)
    with pytest.raises(ValueError):
        Reacher(size=32, background=np.zeros((8, 8, 3), np.uint8))

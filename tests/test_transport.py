import pytest
import torch

from clasp_cli.model.config import build_config
from clasp_cli.model.motion import KIND_PRESENT, reconstruction
from clasp_cli.model.transport import kind_transport

FLOOR, ARM = torch.tensor([0.2, 0.3, 0.2]), torch.tensor([0.9, 0.5, 0.1])
COLOURS = torch.stack([FLOOR, ARM])


def frame(*columns: int, rows: slice = slice(10, 50), size: int = 64) -> torch.Tensor:
    """A floor (1, 3, S, S) with the arm's colour in whole columns of `rows`."""
    f = FLOOR[:, None, None].repeat(1, size, size)
    for c in columns:
        f[:, rows, c] = ARM[:, None]
    return f[None]


def test_a_thin_bar_costs_how_far_it_is_drawn_and_left_out_far_more() -> None:
    """A 2-px bar: drawn where it is it costs nothing, drawn d px off about d times the mean |cos| of
    the projections (0.63; 0.65 on 2-px cells), counted by its presence; left out it costs more than drawn 6 px off, where
    the plain reconstruction prefers it left out to drawn 2 px off."""
    truth = frame(30, 31)
    present = 80 / (80 + KIND_PRESENT)
    assert kind_transport(truth, truth, COLOURS) < 0.01
    for d in (1, 2, 3, 6):
        assert kind_transport(frame(30 + d, 31 + d), truth, COLOURS) == pytest.approx(0.65 * d * present, abs=0.05)
    empty = frame()
    assert reconstruction(empty[:, None], truth[:, None]) < reconstruction(frame(32, 33)[:, None], truth[:, None])
    assert kind_transport(empty, truth, COLOURS) > 5 * kind_transport(frame(36, 37), truth, COLOURS)


def test_under_doubt_the_two_distance_prefers_the_bar_whole_between_the_places() -> None:
    """The true bar at one of two places 12 px apart: drawn whole between them it costs, on average
    over the two, less than half of its pixels at each place under the 2-distance (the default),
    and the same under the 1-distance: why the term is the 2-distance."""
    places = frame(24, 25), frame(36, 37)
    between = frame(30, 31)
    split = frame(24, 25, rows=slice(10, 50, 2)) + frame(36, 37, rows=slice(11, 50, 2)) - frame()

    def expected(drawn: torch.Tensor, power: int) -> float:
        return sum(kind_transport(drawn, p, COLOURS, power).item() for p in places) / 2

    assert expected(between, 2) < 0.95 * expected(split, 2)
    assert expected(between, 1) == pytest.approx(expected(split, 1), rel=0.01)


def test_the_term_reaches_the_frames_in_fp32_under_autocast_and_needs_colour_kinds() -> None:
    """Its gradient reaches the predicted frames and says to move a bar toward its true place (the
    bar at 36–37 px moved by a part of a pixel toward 30, as a carry's linear interpolation moves
    it), it is fp32 under bf16 autocast, frames of 96 px work, and a configuration with the term but
    no colour kinds is refused."""
    truth = frame(30, 31)
    shift = torch.tensor(0.3, requires_grad=True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        cost = kind_transport((1 - shift) * frame(36, 37) + shift * frame(35, 36), truth, COLOURS)
    assert cost.dtype == torch.float32
    cost.backward()
    assert shift.grad is not None and shift.grad < 0
    assert kind_transport(0.4 * frame(36, 37) + 0.6 * frame(35, 36), truth, COLOURS) < cost
    assert kind_transport(frame(30, 31, size=96), frame(33, 34, size=96), COLOURS) > 1
    with pytest.raises(ValueError, match="colour_kinds"):
        build_config(transport_weight=5.0)

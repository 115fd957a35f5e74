from pathlib import Path

import numpy as np
import pytest

from clasp_cli.errors import ClaspError
from clasp_cli.media import read_frames, write_image, write_video


def frames(n: int = 4) -> np.ndarray:
    f = np.zeros((n, 32, 32, 3), np.uint8)
    for i in range(n):
        f[i, :, : 8 * (i + 1)] = (200, 100, 50)
    return f


@pytest.mark.parametrize("suffix, tol", [(".mp4", 20), (".gif", 20)])
def test_video_round_trip(tmp_path: Path, suffix: str, tol: float) -> None:
    path = tmp_path / f"v{suffix}"
    write_video(path, frames())
    back = read_frames(path)
    assert back.shape == (4, 32, 32, 3)
    assert np.abs(back.astype(int) - frames()).mean() < tol
    if suffix == ".gif":  # at most 256 colours: every pixel exact
        np.testing.assert_array_equal(back, frames())
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left


def test_png_and_folder_round_trip(tmp_path: Path) -> None:
    for i, f in enumerate(frames()):
        write_image(tmp_path / f"f{i}.png", f)
    np.testing.assert_array_equal(read_frames(tmp_path), frames())
    np.testing.assert_array_equal(read_frames(tmp_path / "f2.png")[0], frames()[2])


def test_bad_inputs(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "fake.png").write_text("not a png")
    with pytest.raises(ClaspError, match="not an image or a video"):
        read_frames(tmp_path / "notes.txt")
    with pytest.raises(ClaspError, match="not a readable image"):
        read_frames(tmp_path / "fake.png")
    with pytest.raises(ClaspError, match="no such file"):
        read_frames(tmp_path / "missing.mp4")
    with pytest.raises(ClaspError, match="unsupported output format"):
        write_video(tmp_path / "out.avi", frames())


def test_a_line_figure_against_the_step_puts_each_point_where_its_value_is(tmp_path: Path) -> None:
    from clasp_cli.eval.plots import efficiency_figure

    path = tmp_path / "progress.png"
    series = {" ": [(250, 0.0, 0.0), (500, 100.0, 0.0)]}  # no legend text in the colour
    efficiency_figure(path, series, "agent found (%)", "training step", log_x=False, y_max=100.0)
    img = read_frames(path)[0].astype(int)
    blue = (np.abs(img - np.array([31, 119, 180])).sum(-1) < 60).nonzero()  # the first series' colour
    rows, cols = blue
    left, right = cols < img.shape[1] // 2, cols > img.shape[1] // 2
    # 0% at the first step (low, left), 100% at the last (high, right): the line rises left to right
    assert rows[left].mean() > rows[right].mean() + 100

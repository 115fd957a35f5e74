import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_error
from conftest import run_cli as run

from clasp_cli.media import write_image

SUBCOMMANDS = ["gen-data", "train", "fit-map", "transplant", "predict", "servo", "eval-angle"]


def test_help_lists_the_seven_subcommands() -> None:
    res = run("--help")
    assert res.exit_code == 0
    for name in SUBCOMMANDS:
        assert name in res.output


def test_gen_data_and_eval_angle_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "d"
    res = run(
        "gen-data",
        "--out",
        str(out),
        "--train",
        "3",
        "--test",
        "2",
        "--seq-len",
        "5",
        "--preview",
        "1",
        "--workers",
        "1",
        "--json",
        str(tmp_path / "g.json"),
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "g.json").read_text())
    assert summary["frames"] == 25 and summary["frames_per_second"] > 0
    res = run("eval-angle", str(out))
    data = json.loads(res.stdout)
    assert data["kind"] == "dataset" and data["error"]["max"] < 5
    res = run("eval-angle", str(out / "preview" / "seq_000.mp4"), "--truth", str(out / "preview" / "labels.json"))
    data = json.loads(res.stdout)
    assert res.exit_code == 0 and data["frames"] == 5 and data["error"]["median"] < 2
    res = run(
        "eval-angle", str(out / "preview" / "seq_000" / "frame_03.png"), "--truth", str(out / "preview" / "labels.json")
    )
    assert json.loads(res.stdout)["error"]["frames"] == 1


def test_bad_inputs_fail_in_one_line(tmp_path: Path, tiny_plain: Path) -> None:
    one_line_error(run("gen-data", "--out", str(tmp_path / "x"), "--variant", "neon"), "'neon' is not one of")
    one_line_error(
        run("gen-data", "--out", str(tmp_path / "x"), "--train", "0"), "--train must be in [1, 1e+09], got 0"
    )
    one_line_error(run("gen-data", "--out", str(tiny_plain), "--train", "1", "--test", "1"), "not empty")
    assert not (tmp_path / "x").exists()
    (tmp_path / "notes.txt").write_text("hi")
    one_line_error(run("eval-angle", str(tmp_path / "notes.txt")), "not an image or a video")
    video = tiny_plain / "preview" / "seq_000.mp4"
    other = tmp_path / "labels.json"
    other.write_text(json.dumps({"format": "clasp-labels", "version": 1, "items": {"x": {"angles": [1, 2]}}}))
    one_line_error(run("eval-angle", str(video), "--truth", str(other)), "has 2 angles but the input has 6 frames")
    other.write_text("{not json")
    one_line_error(run("eval-angle", str(video), "--truth", str(other)), "not valid JSON")
    one_line_error(run("eval-angle", str(video), "--method", "hough"), "'hough' is not one of")


def test_installed_entry_point_runs_from_any_directory(tmp_path: Path) -> None:
    exe = shutil.which("clasp") or str(Path(sys.executable).with_name("clasp"))
    if not os.path.exists(exe):
        pytest.skip("the clasp console script is not installed")
    res = subprocess.run([exe, "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "eval-angle" in res.stdout


def test_train_options_reach_the_saved_config(tmp_path: Path) -> None:
    data = tmp_path / "d15"
    assert (
        run(
            "gen-data",
            "--out",
            str(data),
            "--train",
            "3",
            "--test",
            "2",
            "--seq-len",
            "15",
            "--workers",
            "1",
            "--size",
            "64",
            "--supersample",
            "1",
            "--json",
            str(tmp_path / "g.json"),
        ).exit_code
        == 0
    )
    out = tmp_path / "run"
    res = run(
        "train",
        "--data",
        str(data),
        "--out",
        str(out),
        "--steps",
        "1",
        "--batch-size",
        "2",
        "--beta-z",
        "0.5",
        "--beta-nu",
        "0.25",
        "--objective",
        "paper",
        "--model",
        "baseline",
        "--lr",
        "0.001",
        "--lr-drop-step",
        "60",
        "--skips",
        "--eval-every",
        "100",
        "--move-kernels",
        "3",
        "--z-dim",
        "4",
        "--posterior-shifts",
        "--shift-votes",
        "--vote-weights",
        "--output",
        "carry",
        "--rigid-carry",
        "--colour-kinds",
        "2",
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "last" / "config.json").read_text())
    m, t = doc["model"], doc["train"]
    assert (m["beta_z"], m["beta_nu"], m["kind"], m["skips"]) == (0.5, 0.25, "baseline", True)
    assert m["comp_indicator"] is True and m["teacher_posterior"] is False  # the paper's objective
    assert (m["move_kernels"], m["posterior_shifts"], m["shift_votes"], m["vote_weights"]) == (3, True, True, True)
    assert (m["output"], m["rigid_carry"], m["z_dim"]) == ("carry", True, 4)
    assert m["colour_kinds"] == 2 and len(m["kind_colours"]) == 6  # fitted on the training frames
    assert all(isinstance(c, int) and 0 <= c <= 255 for c in m["kind_colours"])
    assert (t["steps"], t["batch_size"], t["lr"], t["lr_drop_step"]) == (1, 2, 0.001, 60)
    one_line_error(run("train", "--data", str(data), "--out", str(out), "--steps", "1"), "already holds a run")
    one_line_error(
        run("train", "--data", str(data), "--out", str(tmp_path / "r2"), "--model", "svg"), "'svg' is not one of"
    )
    one_line_error(
        run("train", "--data", str(data), "--out", str(tmp_path / "r3"), "--steps", "0"),
        "--steps must be in [1, 1e+09], got 0",
    )


def test_an_option_a_mode_has_no_use_for_is_refused_by_name(
    tmp_path: Path, tiny_mapped: Path, tiny_plain: Path
) -> None:
    """Evaluation modes and file modes each take their own options; the rest is named, not ignored."""
    start = tmp_path / "s.png"
    write_image(start, np.zeros((64, 64, 3), np.uint8))
    res = run("predict", start, "--actions", "5,5", "--checkpoint", tiny_mapped, "--sequences", 3,
                  "--out", tmp_path / "p.mp4")  # fmt: skip
    assert res.exit_code == 2 and "--sequences does not apply to a prediction from files" in res.stderr
    res = run("transplant", "--data", tiny_plain, "--checkpoint", tiny_mapped, "--side-by-side")
    assert res.exit_code == 2 and "--side-by-side does not apply to the transplant evaluation" in res.stderr
    res = run("servo", "--episodes", 1, "--checkpoint", tiny_mapped, "--start-angle", 10)
    assert res.exit_code == 2 and "--start-angle does not apply to the servo evaluation" in res.stderr
    assert not list(tmp_path.glob("*.mp4"))


def test_the_clis_choices_are_the_librarys() -> None:
    """The CLI names its string choices as types (no torch import to parse a command line); they must
    be the lists the library checks against."""
    from typing import get_args

    from clasp_cli import cli
    from clasp_cli.data.dataset import DATASETS
    from clasp_cli.data.generate import VARIANTS
    from clasp_cli.device import PRECISIONS
    from clasp_cli.model.config import MODEL_KINDS, OBJECTIVES, OUTPUTS, PRESETS
    from clasp_cli.model.inference import READINGS
    from clasp_cli.perceive.reacher import METHODS
    from clasp_cli.sim.dmc import TASKS

    pairs = [
        (cli.VariantChoice, VARIANTS),
        (cli.TrainDatasetChoice, DATASETS),
        (cli.ModelChoice, MODEL_KINDS),
        (cli.PresetChoice, tuple(PRESETS)),
        (cli.ObjectiveChoice, tuple(OBJECTIVES)),
        (cli.OutputChoice, OUTPUTS),
        (cli.PrecisionChoice, PRECISIONS),
        (cli.ReadingChoice, READINGS),
        (cli.MethodChoice, METHODS),
        (cli.DMCTaskChoice, tuple(TASKS)),
    ]
    for choice, library in pairs:
        assert set(get_args(choice)) == set(library), (choice, library)

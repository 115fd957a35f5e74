"""No output path destroys anything: outputs are checked before any work, never replace a
symlink, a device, an input, an existing file without --force or anything of the package, and two
gen-data runs never write one folder at once."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_error
from conftest import run_cli as run

from clasp_cli.data.staging import folder_lock
from clasp_cli.errors import ClaspError

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture
def inputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    """A donor and a recipient of the user's own, in the working directory."""
    monkeypatch.chdir(tmp_path)
    donor, recipient = tmp_path / "donor.mp4", tmp_path / "recipient.png"
    shutil.copy(EXAMPLES / "donor.mp4", donor)
    shutil.copy(EXAMPLES / "recipient.png", recipient)
    return donor, recipient


def transplant(ckpt: Path, donor: Path, recipient: Path, *more: object):
    return run("transplant", donor, recipient, "--checkpoint", ckpt, *more)


def test_json_never_replaces_a_symlink_and_dash_is_stdout(tiny_mapped: Path, inputs: tuple, tmp_path: Path) -> None:
    target = tmp_path / "target.txt"
    target.write_text("mine")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    res = transplant(tiny_mapped, *inputs, "--out", tmp_path / "a.mp4", "--json", link)
    one_line_error(res, "symlink")
    assert link.is_symlink() and target.read_text() == "mine" and not (tmp_path / "a.mp4").exists()
    res = transplant(tiny_mapped, *inputs, "--out", tmp_path / "b.mp4", "--json", "-")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["frames"] > 1 and not (tmp_path / "-").exists()


def test_json_into_a_pipe_is_written_through_and_the_pipe_stays(
    tiny_mapped: Path, inputs: tuple, tmp_path: Path
) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    res = transplant(tiny_mapped, *inputs, "--out", tmp_path / "c.mp4", "--json", fifo)
    reader.join(timeout=60)
    assert res.exit_code == 0, res.output
    assert json.loads(got[0])["frames"] > 1
    assert fifo.exists() and not fifo.is_file()


def test_no_command_writes_inside_a_packaged_checkpoint(packaged: Path, inputs: tuple, tmp_path: Path) -> None:
    pkg = packaged
    (pkg / "metrics.json").write_text('{"keep": true}')
    before = {p: p.read_bytes() for p in pkg.rglob("*") if p.is_file()}
    one_line_error(transplant("tiny-packaged", *inputs, "--out", pkg / "evil.mp4"), "never writes")
    one_line_error(transplant("tiny-packaged", *inputs, "--json", pkg / "metrics.json", "--force"), "never writes")
    one_line_error(run("gen-data", "--out", pkg / "data", "--train", 2, "--test", 1), "never writes")
    assert {p: p.read_bytes() for p in pkg.rglob("*") if p.is_file()} == before


def test_an_input_is_never_the_output_and_an_existing_file_needs_force(
    tiny_mapped: Path, inputs: tuple, tmp_path: Path
) -> None:
    donor, recipient = inputs
    original = donor.read_bytes()
    one_line_error(transplant(tiny_mapped, donor, recipient, "--out", donor, "--force"), "input")
    assert donor.read_bytes() == original
    mine = tmp_path / "mine.mp4"
    mine.write_bytes(b"my own file")
    one_line_error(transplant(tiny_mapped, donor, recipient, "--out", mine), "--force")
    assert mine.read_bytes() == b"my own file"
    assert transplant(tiny_mapped, donor, recipient, "--out", mine, "--force").exit_code == 0
    assert mine.read_bytes() != b"my own file"
    # The default name is never overwritten: the next free one is taken, and said.
    (tmp_path / "transplant.mp4").write_bytes(b"earlier")
    res = transplant(tiny_mapped, donor, recipient)
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["out"] == "transplant-2.mp4" and "transplant-2.mp4" in res.stderr
    assert (tmp_path / "transplant.mp4").read_bytes() == b"earlier"


def test_every_output_path_is_checked_before_any_work(tiny_mapped: Path, inputs: tuple, tmp_path: Path) -> None:
    one_line_error(transplant(tiny_mapped, *inputs, "--out", tmp_path / "d.mp4", "--json", "."), "folder")
    assert not (tmp_path / "d.mp4").exists()
    res = transplant(tiny_mapped, *inputs, "--out", tmp_path / "d.mp4", "--json", tmp_path / "no" / "such.json")
    one_line_error(res, "does not exist")
    assert not (tmp_path / "d.mp4").exists()


def test_a_second_gen_data_into_the_same_folder_is_refused_while_the_first_runs(tmp_path: Path) -> None:
    out = tmp_path / "data"
    with folder_lock(out):  # as a running gen-data holds it
        one_line_error(run("gen-data", "--out", out, "--train", 2, "--test", 1, "--seq-len", 3), "another gen-data")
        with pytest.raises(ClaspError, match="another gen-data"), folder_lock(out):
            pass
    assert not out.exists()
    # A lock left by a process that is gone is taken over.
    (tmp_path / ".data.lock").write_text("999999999")
    res = run("gen-data", "--out", out, "--train", 2, "--test", 1, "--seq-len", 3, "--workers", 1)
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["sha256"] and not (tmp_path / ".data.lock").exists()


def test_gen_data_where_no_folder_can_be_made_is_one_line(tmp_path: Path) -> None:
    one_line_error(run("gen-data", "--out", "/proc/clasp-nowhere/data", "--train", 2, "--test", 1), "cannot")
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    one_line_error(run("gen-data", "--out", blocker / "data", "--train", 2, "--test", 1), "cannot")


def test_an_interrupted_render_keeps_its_chunks_and_the_same_command_goes_on(tmp_path: Path) -> None:
    out = tmp_path / "reacher"
    args = ["--out", str(out), "--train", "100", "--test", "25", "--seq-len", "4", "--workers", "1"]
    cmd = [sys.executable, "-m", "clasp_cli.cli", "gen-data", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    progress = tmp_path / ".reacher.partial" / "progress.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if len(json.loads(progress.read_text())["done"]) >= 2:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "chunks are kept in" in err and "Traceback" not in err and "ForkPoolWorker" not in err
    kept = len(json.loads(progress.read_text())["done"])
    assert kept >= 2 and not out.exists()
    res = run("gen-data", *args[:-2], "--workers", 2)
    assert res.exit_code == 0, res.output
    assert f"going on from {kept} of 5 chunks" in res.stderr and "GB" in res.stderr
    resumed = json.loads(res.stdout)
    assert resumed["frames_rendered_now"] < resumed["frames"]
    assert not (tmp_path / ".reacher.partial").exists()
    straight = run("gen-data", "--out", tmp_path / "straight", *args[2:])
    assert json.loads(straight.stdout)["sha256"] == resumed["sha256"]  # bit for bit the same data


def test_servo_letterboxes_a_goal_of_any_size(tiny_mapped: Path, tmp_path: Path) -> None:
    from clasp_cli.media import read_frames, write_image

    big = tmp_path / "goal_big.png"
    write_image(big, np.kron(read_frames(EXAMPLES / "goal.png")[0], np.ones((5, 5, 1), np.uint8)))  # 320 px
    res = run("servo", "--goal", big, "--start-angle", 140, "--checkpoint", tiny_mapped, "--control-steps", 1,
              "--horizon", 1, "--out", tmp_path / "s.mp4")  # fmt: skip
    assert res.exit_code in (0, 3), res.output
    doc = json.loads(res.stdout)
    assert abs(doc["goal_angle"] - 153.1) < 3 and any("letterboxed" in n or "resized" in n for n in doc["notes"])


def test_the_detector_says_when_it_sees_no_arm(tiny_mapped: Path, tmp_path: Path) -> None:
    from clasp_cli.media import letterbox, read_frames, write_image
    from clasp_cli.perceive.reacher import detect_angle

    pusht = letterbox(read_frames(EXAMPLES / "pusht-goal.png")[0], 64)
    assert np.isfinite(detect_angle(pusht))  # edges of a T and a disc give an angle...
    assert np.isnan(detect_angle(pusht, require_arm=True))  # ...but no arm lies along it
    res = run("servo", "--goal", EXAMPLES / "pusht-goal.png", "--checkpoint", tiny_mapped, "--out", tmp_path / "a.mp4")
    one_line_error(res, "no arm detected in the goal")
    noise = tmp_path / "noise.png"
    write_image(noise, np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8))
    res = run("transplant", EXAMPLES / "donor.mp4", noise, "--checkpoint", tiny_mapped, "--out", tmp_path / "t.mp4")
    doc = json.loads(res.stdout)
    assert res.exit_code == 0 and doc["angles"][0] is None and "no arm detected in the recipient" in res.stderr
    res = run("eval-angle", noise)
    assert json.loads(res.stdout)["angles"] == [None] and "no arm detected" in res.stderr


def test_a_map_hint_on_unlabeled_video_says_where_labels_come_from(tiny_checkpoint: Path, tmp_path: Path) -> None:
    ckpt = tmp_path / "videos-run"
    shutil.copytree(tiny_checkpoint, ckpt)
    doc = json.loads((ckpt / "config.json").read_text())
    doc["data"] = {"root": str(tmp_path / "my_videos"), "dataset": "videos", "variant": "videos", "action_dim": 0}
    (ckpt / "config.json").write_text(json.dumps(doc))
    res = run("predict", EXAMPLES / "start.png", "--actions", "10", "--checkpoint", ckpt, "--out", tmp_path / "p.mp4")
    one_line_error(res, "has no labels")
    assert "LABELED_DIR" in res.stderr and "labels.json" in res.stderr and "--labeled 5" not in res.stderr


def test_transplant_evaluation_prints_its_table(tiny_mapped: Path, tiny_plain: Path) -> None:
    res = run("transplant", "--data", tiny_plain, "--checkpoint", tiny_mapped, "--sequences", 2)
    assert res.exit_code == 0, res.output
    assert "| Model | PC1 variance" in res.stderr and json.loads(res.stdout)["markdown"].startswith("| Model")


def test_trains_refusals_are_one_line(tiny_plain: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    one_line_error(run("train", "--data", tmp_path / "missing"), "missing")
    (tmp_path / "run" / "last").mkdir(parents=True)
    one_line_error(run("train", "--data", tiny_plain, "--out", tmp_path / "run"), "already holds a run")

"""The shipped checkpoints: they load from a fresh install and transplant the example motion."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from clasp_cli.cli import app
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.maps import load_maps
from clasp_cli.model.store import resolve_checkpoint
from clasp_cli.perceive.reacher import angle_diff

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
runner = CliRunner()


@pytest.mark.parametrize(
    "name",
    [
        "reacher-clasp",
        "reacher-baseline",
        "reacher-supervised",
        "reacher-agrawal",
        "reacher-backgrounds-clasp",
        "reacher-agents-clasp",
    ],
)
def test_packaged_checkpoints_load_with_their_bars(name: str) -> None:
    path = resolve_checkpoint(name)
    model, doc = load_model(path)
    assert model.cfg.kind == name.removeprefix("reacher-").split("-")[-1]
    metrics = json.loads((path / "metrics.json").read_text())
    assert metrics["commands"]["train"].startswith("clasp train")
    assert (path / "model.safetensors").stat().st_size < 20 * 2**20
    if not model.cfg.labeled:  # the latent models ship with their 100-sequence map
        maps, info = load_maps(path)
        assert info["labeled"] == 100 and maps.z_dim == model.cfg.z_dim


def test_default_predict_reaches_the_example_goal(tmp_path: Path) -> None:
    labels = json.loads((EXAMPLES / "labels.json").read_text())["items"]
    actions = ",".join(str(a) for a in labels["goal.png"]["actions_from_start"])
    res = runner.invoke(
        app, ["predict", str(EXAMPLES / "start.png"), "--actions", actions, "--out", str(tmp_path / "p.mp4")]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["checkpoint"].endswith("reacher-clasp") and doc["frames"] == 6
    assert abs(angle_diff(doc["angles"][-1], labels["goal.png"]["angles"][0])) < 4.0


def test_default_servo_reaches_the_example_goal(tmp_path: Path) -> None:
    labels = json.loads((EXAMPLES / "labels.json").read_text())["items"]
    res = runner.invoke(
        app,
        [
            "servo",
            "--goal",
            str(EXAMPLES / "goal.png"),
            "--start",
            str(EXAMPLES / "start.png"),
            "--out",
            str(tmp_path / "s.mp4"),
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert (
        abs(angle_diff(doc["final_angle"], labels["goal.png"]["angles"][0])) < 5.0 and doc["final_distance_deg"] < 5.0
    )


def test_default_transplant_follows_the_donor(tmp_path: Path) -> None:
    labels = json.loads((EXAMPLES / "labels.json").read_text())["items"]
    out = tmp_path / "t.mp4"
    res = runner.invoke(
        app, ["transplant", str(EXAMPLES / "donor.mp4"), str(EXAMPLES / "recipient.png"), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["checkpoint"].endswith("reacher-clasp") and doc["frames"] == 11
    target = labels["recipient.png"]["angles"][0] + np.cumsum(labels["donor.mp4"]["actions"])
    got = np.array(doc["angles"][1:], dtype=float)
    err = np.abs(angle_diff(got, target))
    assert np.nanmean(err[:5]) < 5.0, err


@pytest.mark.parametrize("variant", ["backgrounds", "agents"])
def test_variant_transplant_follows_a_donor_of_another_scene(variant: str, tmp_path: Path) -> None:
    """Fig. 11: a donor on another background (or with another arm shape) drives the recipient."""
    folder = EXAMPLES / variant
    labels = json.loads((folder / "labels.json").read_text())["items"]
    res = runner.invoke(
        app,
        [
            "transplant",
            str(folder / "donor.mp4"),
            str(folder / "recipient.png"),
            "--checkpoint",
            f"reacher-{variant}-clasp",
            "--out",
            str(tmp_path / "t.mp4"),
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["detector"] == ("color" if variant == "backgrounds" else "edges")
    target = labels["recipient.png"]["angles"][0] + np.cumsum(labels["donor.mp4"]["actions"])
    err = np.abs(angle_diff(np.array(doc["angles"][1:], dtype=float), target))
    assert np.nanmean(err[:5]) < 5.0, err


def test_servo_on_a_textured_background_reaches_the_goal(tmp_path: Path) -> None:
    folder = EXAMPLES / "backgrounds"
    labels = json.loads((folder / "labels.json").read_text())["items"]
    args = ["servo", "--goal", str(folder / "goal.png"), "--start", str(folder / "start.png")]
    args += ["--background", str(folder / "background.png"), "--checkpoint", "reacher-backgrounds-clasp"]
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "s.mp4")])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert abs(angle_diff(doc["final_angle"], labels["goal.png"]["angles"][0])) < 5.0


def test_packaged_configs_name_their_data_not_a_machines_folders() -> None:
    """A shipped config.json says what its data was (name, digest, counts), not where it lay."""
    shelf = resolve_checkpoint("reacher-clasp").parent
    configs = sorted(shelf.glob("*/config.json"))
    assert len(configs) >= 9
    for path in configs:
        data = json.loads(path.read_text())["data"]
        assert "/" not in data["root"] and "cache" not in data, (path, data["root"])
        assert data.get("sha256"), path


def test_packaged_training_commands_run_as_typed() -> None:
    """Each shipped metrics.json's training command names its own model, once a stage, and no
    command of it says KIND where it could name the checkpoint (a user copies them as typed)."""
    shelf = resolve_checkpoint("reacher-clasp").parent
    for path in sorted(shelf.glob("*/metrics.json")):
        kind = json.loads((path.parent / "config.json").read_text())["model"]["kind"]
        commands = json.loads(path.read_text())["commands"]
        for stage in re.split(r";|then:", commands["train"]):
            models = re.findall(r"--model (\S+)", stage)
            assert models in ([], [kind]), (path.parent.name, stage)
            flags = re.findall(r"(?<!\S)--[a-z][a-z0-9-]*", stage)
            assert len(flags) == len(set(flags)), (path.parent.name, stage)
        assert not [c for c in commands.values() if "KIND" in c], path.parent.name


def test_the_readmes_dmc_servo_runs_as_typed(tmp_path: Path) -> None:
    """`clasp servo --dataset dmc --goal examples/dmc-goal.png --seed 3` with the packaged CLASP:
    its JSON holds the executed torques, the action repeat, the seed and the final joint state."""
    pytest.importorskip("dm_control", reason="DeepMind Control needs the .[dmc] extra")
    res = runner.invoke(app, ["servo", "--dataset", "dmc", "--goal", str(EXAMPLES / "dmc-goal.png"), "--seed", "3",
                              "--out", str(tmp_path / "servo.mp4")])  # fmt: skip
    if res.exit_code == 2 and "cannot render headless" in res.output:
        pytest.skip(res.output)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["checkpoint"].endswith("dmc-reacher-clasp") and doc["seed"] == 3 and doc["action_repeat"] == 5
    assert len(doc["torques"]) >= 1 and len(doc["final_state"]) == 4 and not doc["notes"]
    assert doc["final_distance_px"] < doc["start_distance_px"]  # the example ends nearer its goal


@pytest.mark.parametrize("name", ["pusht-clasp", "pusht-baseline", "pusht-semi", "pusht-supervised"])
def test_every_pusht_checkpoint_predicts_from_a_start_image_with_2d_moves(name: str, tmp_path: Path) -> None:
    """`clasp predict START --actions` with moves as a JSON list of (dx, dy) pairs, in env px; the
    supervised model, and the semi-supervised one whose z holds the move, carry the agent to the
    right as told."""
    from clasp_cli.media import read_frames
    from clasp_cli.perceive.pusht import detect_agent

    pytest.importorskip("gym_pusht", reason="PushT needs the .[pusht] extra")
    out = tmp_path / "p.gif"
    res = runner.invoke(app, ["predict", str(EXAMPLES / "pusht-start.png"), "--actions", "[[30, 0], [30, 0], [30, 0]]",
                              "--checkpoint", name, "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["frames"] == 4 and doc["actions"][0] == pytest.approx([30, 0], abs=1e-3)  # the start, then 3
    if name in ("pusht-supervised", "pusht-semi"):
        made, given = read_frames(out), read_frames(EXAMPLES / "pusht-start.png")
        start = detect_agent(given)[0] * made.shape[1] / given.shape[1]
        last = detect_agent(made[-1:])[0]
        assert 6 < last[0] - start[0] < 16 and abs(last[1] - start[1]) < 3  # 90 env px right: 11 px at 64

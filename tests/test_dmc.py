"""DeepMind Control, a second world clasp did not draw: gen-data writes its reacher as a LeRobot v3.0
dataset whose episodes their env seeds reproduce, the ruler reads the joints back from frames, and
the tables and servo run on it from the CLI."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import run_cli as run

pytest.importorskip("dm_control", reason="DeepMind Control needs the .[dmc] extra (installed by .ci/run)")

from clasp_cli.errors import ClaspError  # noqa: E402
from clasp_cli.model.store import dmc_checkpoints  # noqa: E402
from clasp_cli.perceive.dmc import read_fingertip, read_joints, to_px  # noqa: E402
from clasp_cli.sim.dmc import DMCWorld, fingertip  # noqa: E402


def _world(size: int = 64, repeat: int = 5) -> DMCWorld:
    try:
        return DMCWorld("reacher-easy", size, repeat)
    except ClaspError as e:  # a machine with no headless GL at all: nothing here can render
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def dmc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    _world(8).close()
    out = tmp_path_factory.mktemp("dmc") / "d"
    res = run("gen-data", "--dataset", "dmc", "--out", out, "--train", 3, "--test", 2, "--seq-len", 25,
              "--workers", 1, "--codec", "h264")  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


def test_the_dataset_is_lerobot_v3_with_joints_torques_and_env_seeds(dmc: Path) -> None:
    info = json.loads((dmc / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["robot_type"] == "dm_control"
    f = info["features"]
    assert f["observation.image"]["shape"] == [64, 64, 3] and f["observation.state"]["shape"] == [4]
    assert f["action"]["shape"] == [2] and f["observation.environment_state"]["shape"] == [2]
    table = pq.read_table(dmc / "data/chunk-000/file-000.parquet")
    state = np.array(table.column("observation.state").to_pylist())
    action = np.array(table.column("action").to_pylist())
    assert state.shape == (5 * 25, 4) and np.abs(action).max() <= 1.0
    made = json.loads((dmc / "synthetic.json").read_text())
    assert made["action_repeat"] == 5 and made["fingertip_px_per_frame"]["mean"] > 1.0
    assert made["gl_backend"] in ("egl", "osmesa", "glfw")
    # Each episode's env seed gives its first frame's state, as dm_control's own loader draws it.
    from dm_control import suite

    seeds = pq.read_table(dmc / "meta/episodes/chunk-000/file-000.parquet").column("env_seed").to_pylist()
    env = suite.load("reacher", "easy", task_kwargs={"random": seeds[3]})
    env.reset()
    first = state[table.column("episode_index").to_numpy() == 3][0]
    assert np.allclose(env.physics.data.qpos, first[:2], atol=1e-6) and np.allclose(first[2:], 0.0)


def test_it_is_deterministic_per_seed_and_the_reader_takes_the_torques(dmc: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    res = run("gen-data", "--dataset", "dmc", "--out", again, "--train", 3, "--test", 2, "--seq-len", 25,
              "--workers", 2, "--codec", "h264")  # fmt: skip
    assert res.exit_code == 0, res.output
    a, b = (pq.read_table(d / "data/chunk-000/file-000.parquet") for d in (dmc, again))
    assert a.equals(b)  # two workers or one: the same episodes
    from clasp_cli.data.dataset import open_dataset

    d = open_dataset(dmc, "lerobot", 64, show_progress=False).describe()
    assert d["labels"] == "action" and d["action_dim"] == 2 and d["fps"] == 10


def test_finger_turn_easy_is_written_with_its_three_joints_and_the_spinners_motion(tmp_path: Path) -> None:
    _world(8).close()  # first: it chooses the GL backend before dm_control is imported
    from dm_control import suite

    out = tmp_path / "finger"
    res = run("gen-data", "--dataset", "dmc", "--task", "finger-turn_easy", "--out", out, "--train", 2, "--test", 1,
              "--seq-len", 8, "--workers", 1, "--codec", "h264")  # fmt: skip
    assert res.exit_code == 0, res.output
    info = json.loads((out / "meta/info.json").read_text())
    f = info["features"]
    assert f["observation.state"]["shape"] == [6] and f["action"]["shape"] == [2] and info["fps"] == 25
    assert f["observation.environment_state"]["names"] == ["target_x", "target_z"]
    made = json.loads((out / "synthetic.json").read_text())
    assert made["action_repeat"] == 2 and made["domain_task"] == ["finger", "turn_easy"]
    assert made["fingertip_px_per_frame"]["mean"] > 1.0 and "spinner_tip_px_per_frame" in made
    table = pq.read_table(out / "data/chunk-000/file-000.parquet")
    first = np.array(table.column("observation.state").to_pylist())[8]  # episode 1's first frame
    seed = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").column("env_seed").to_pylist()[1]
    env = suite.load("finger", "turn_easy", task_kwargs={"random": seed})
    env.reset()
    assert np.allclose(env.physics.data.qpos, first[:3], atol=1e-5)
    target = np.array(table.column("observation.environment_state").to_pylist())[8]
    assert np.allclose(env.physics.named.model.site_pos["target", ["x", "z"]], target, atol=1e-6)


def test_lerobot_reads_it_when_it_is_installed(dmc: Path) -> None:
    """Checked against the real lerobot where it is installed (never a dependency of clasp): its
    reader gives the torques, the state and the very pixels clasp's own reader decodes."""
    pytest.importorskip("lerobot")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from clasp_cli.data.lerobot import lerobot_source

    ds = LeRobotDataset("local/dmc", root=dmc, video_backend="pyav")
    item = ds[0]
    assert len(ds) == 5 * 25 and item["action"].shape == (2,) and item["observation.state"].shape == (4,)
    _, frames = next(iter(lerobot_source(dmc).decode(64)))
    theirs = (item["observation.image"].numpy().transpose(1, 2, 0) * 255).round()
    assert np.abs(theirs - frames[0]).max() <= 1.0


def test_the_ruler_reads_the_joints_and_sees_no_arm_where_there_is_none() -> None:
    rng = np.random.default_rng(0)
    frames, angles = [], []
    with _world() as world:
        for i in range(40):
            world.reset(i)
            q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-2.6, 2.6)])
            frames.append(world.set_state(np.array([*q, 0.0, 0.0])))
            angles.append(q)
    frames, angles = np.stack(frames), np.stack(angles)
    truth = to_px(fingertip(angles), 64)
    err = np.linalg.norm(read_fingertip(frames) - truth, axis=1)
    assert np.nanmedian(err) < 0.5 and np.isfinite(err).mean() > 0.95
    floor = np.full((1, 64, 64, 3), (25, 51, 76), np.uint8)
    noise = rng.integers(0, 256, (2, 64, 64, 3)).astype(np.uint8)
    assert np.isnan(read_joints(np.concatenate([floor, noise]))).all()


def test_the_finger_ruler_reads_the_joints_and_the_spinners_axis_and_sees_nothing_where_there_is_nothing() -> None:
    from clasp_cli.perceive.finger import finger_points, half_turn_error, read_state, to_px

    _world(8).close()
    world = DMCWorld("finger-turn_easy", 64)
    rng = np.random.default_rng(3)
    world.reset(3)
    states = [np.r_[rng.uniform(-1.7, 1.7, 2), rng.uniform(-np.pi, np.pi), 0.0, 0.0, 0.0] for _ in range(12)]
    frames = np.stack([world.set_state(st) for st in states])
    world.close()
    q = np.array(states)[:, :3]
    read = read_state(frames)
    tip = np.linalg.norm(
        to_px(finger_points(read[:, :2])["fingertip"], 64) - to_px(finger_points(q[:, :2])["fingertip"], 64), axis=-1
    )
    assert np.median(tip) < 1.0 and np.degrees(np.median(half_turn_error(read[:, 2], q[:, 2]))) < 5.0
    assert np.isnan(read_state(np.zeros((1, 64, 64, 3), np.uint8))).all()  # an empty frame: no guess
    noise = np.random.default_rng(0).integers(0, 256, (1, 64, 64, 3)).astype(np.uint8)
    assert np.isnan(read_state(noise)).all()


def test_options_of_other_worlds_are_refused_and_a_missing_backend_is_one_line(tmp_path: Path, monkeypatch) -> None:
    res = run("gen-data", "--out", tmp_path / "r", "--action-repeat", 3)
    assert res.exit_code == 2 and "--action-repeat does not apply to gen-data --dataset reacher" in res.output
    res = run("servo", "--goal", tmp_path / "g.png", "--task", "reacher-easy")
    assert res.exit_code == 2 and "--task is DeepMind Control's" in res.output
    with pytest.raises(ClaspError, match="no packaged checkpoint learned cartpole-swingup"):
        dmc_checkpoints(None, "cartpole-swingup", ("clasp",))  # a task none of them learned
    monkeypatch.setenv("MUJOCO_GL", "nonexistent")
    res = run("gen-data", "--dataset", "dmc", "--out", tmp_path / "d", "--train", 1, "--test", 1)
    assert res.exit_code == 2 and "MuJoCo cannot render headless here (MUJOCO_GL=nonexistent)" in res.output
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "d").exists()


def _two_models(data: Path, tmp_path: Path) -> dict[str, Path]:
    """CLASP, grounded by a map, and the supervised model, one step each on `data`: their run folders."""
    runs = {}
    for model in ("clasp", "supervised"):
        out = runs[model] = tmp_path / model
        res = run("train", "--dataset", "lerobot", "--data", data, "--out", out, "--model", model, "--output", "draw",
                  "--steps", 1, "--batch-size", 2)  # fmt: skip
        assert res.exit_code == 0, res.output
    res = run("fit-map", "--checkpoint", runs["clasp"] / "last", "--data", data, "--map-steps", 10, "--heldout", 2)
    assert res.exit_code == 0, res.output
    return runs


def test_the_tables_and_servo_run_from_the_cli(dmc: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CLASP_HOME", str(tmp_path / "home"))
    runs = _two_models(dmc, tmp_path)
    ckpts = [a for m in ("clasp", "supervised") for a in ("--checkpoint", runs[m] / "last")]
    res = run("predict", "--dataset", "dmc", "--data", dmc, *ckpts, "--sequences", 2, "--strip", tmp_path / "s.png")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert [r["row"] for r in doc["rows"]] == ["Start State", "ruler on the true frames", "clasp", "supervised"]
    assert doc["rows"][1]["median"] < 1.0 and all(len(r["per_step_mean"]) == 10 for r in doc["rows"])
    res = run("transplant", "--dataset", "dmc", "--data", dmc, "--checkpoint", runs["clasp"] / "last",
              "--sequences", 3, "--plot", tmp_path / "pca.png")  # fmt: skip
    assert res.exit_code == 0, res.output
    lat = json.loads(res.stdout)["rows"][1]["latent"]
    assert {"linear_r2_u", "linear_r2_z_from_torques", "linear_r2_z_from_previous_motion"} <= set(lat)
    res = run("servo", "--dataset", "dmc", "--episodes", 1, "--checkpoint", runs["clasp"] / "last", "--samples", 4,
              "--iterations", 1, "--control-steps", 2)  # fmt: skip
    assert res.exit_code == 0, res.output
    assert [r["row"] for r in json.loads(res.stdout)["rows"]] == ["Start Position", "Random", "clasp"]
    goal = tmp_path / "goal.png"
    from clasp_cli.media import write_image
    from clasp_cli.sim.dmc import explore

    with _world() as world:
        write_image(goal, explore(world, 7, 4)[0]["frames"][-1])
    res = run("servo", "--dataset", "dmc", "--goal", goal, "--seed", 7, "--checkpoint", runs["supervised"] / "last",
              "--out", tmp_path / "servo.mp4", "--samples", 4, "--iterations", 1, "--control-steps", 2)  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["action_repeat"] == 5 and len(doc["torques"]) >= 1 and len(doc["final_state"]) == 4
    assert doc["ended_farther"] is (doc["final_distance_px"] > doc["start_distance_px"])
    blank = tmp_path / "blank.png"
    write_image(blank, np.full((64, 64, 3), (25, 51, 76), np.uint8))
    res = run("servo", "--dataset", "dmc", "--goal", blank, "--checkpoint", runs["clasp"] / "last")
    assert res.exit_code == 2 and "no reacher-easy arm found in the goal" in res.output


def test_the_fingers_tables_and_servo_read_the_finger(tmp_path: Path) -> None:
    """finger-turn_easy data is measured by the finger's ruler: its joints' names, its fingertip, and a
    servo in its own simulator."""
    _world(8).close()
    data = tmp_path / "finger"
    res = run("gen-data", "--dataset", "dmc", "--task", "finger-turn_easy", "--out", data, "--train", 3, "--test", 2,
              "--seq-len", 25, "--workers", 1, "--codec", "h264")  # fmt: skip
    assert res.exit_code == 0, res.output
    runs = _two_models(data, tmp_path)
    ckpts = [a for m in ("clasp", "supervised") for a in ("--checkpoint", runs[m] / "last")]
    res = run("predict", "--dataset", "dmc", "--data", data, *ckpts, "--sequences", 2)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["task"] == "finger-turn_easy" and "perceive/finger.py" in doc["ruler"]
    assert set(doc["rows"][0]["joint_error_deg"]) == {"proximal", "distal"} and "finger_lost" in doc["rows"][0]
    assert doc["rows"][1]["median"] < 1.5  # the ruler on the true frames
    assert "| proximal (deg) | distal (deg) | finger lost |" in doc["markdown"]
    res = run("predict", "--dataset", "dmc", "--data", data, "--sequences", 2)  # the packaged finger models
    assert res.exit_code == 0, res.output
    rows = [r["row"] for r in json.loads(res.stdout)["rows"]][2:]
    assert rows == ["dmc-finger-baseline", "dmc-finger-clasp", "dmc-finger-supervised"]
    res = run("transplant", "--dataset", "dmc", "--data", data, "--checkpoint", runs["clasp"] / "last",
              "--sequences", 3)  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["task"] == "finger-turn_easy"
    res = run("servo", "--dataset", "dmc", "--task", "finger-turn_easy", "--episodes", 1, "--checkpoint",
              runs["supervised"] / "last", "--samples", 4, "--iterations", 1, "--control-steps", 2)  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "the finger at rest" in json.loads(res.stdout)["protocol"]
    goal = tmp_path / "goal.png"
    from clasp_cli.media import write_image
    from clasp_cli.sim.dmc import explore

    with DMCWorld("finger-turn_easy", 64) as world:
        write_image(goal, explore(world, 7, 4)[0]["frames"][-1])
    res = run("servo", "--dataset", "dmc", "--task", "finger-turn_easy", "--goal", goal, "--start", goal, "--seed", 7,
              "--checkpoint", runs["supervised"] / "last", "--out", tmp_path / "servo.mp4", "--samples", 4,
              "--iterations", 1, "--control-steps", 2)  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["action_repeat"] == 2 and len(doc["final_state"]) == 6 and doc["start_distance_px"] < 1.5

"""PushT, a world clasp did not draw: gen-data writes it as a LeRobot v3.0 dataset that the reader
of video clasp did not make reads back; the whole chain runs on it."""

import importlib.metadata
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import run_cli as run

pytest.importorskip("gym_pusht", reason="PushT needs the .[pusht] extra (installed by .ci/run)")

from clasp_cli.data.dataset import open_dataset  # noqa: E402
from clasp_cli.data.pusht import TASK  # noqa: E402
from clasp_cli.sim.pusht import ENV_STATE, STEP_PX, block_moves  # noqa: E402


@pytest.fixture(scope="module")
def pusht(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pusht") / "d"
    res = run("gen-data", "--dataset", "pusht", "--out", out, "--train", 4, "--test", 1, "--seq-len", 41,
              "--workers", 1, "--preview", 1, "--codec", "h264")  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


def test_cv2_is_one_version_beside_gym_pusht() -> None:
    import cv2

    versions = {importlib.metadata.version(d) for d in ("opencv-python", "opencv-python-headless")}
    assert len(versions) == 1 and cv2.__version__ == versions.pop().rsplit(".", 1)[0]
    assert cv2.imencode(".png", np.zeros((4, 4, 3), np.uint8))[0]


def test_the_lerobot_v3_layout_and_pushts_schema(pusht: Path) -> None:
    info = json.loads((pusht / "meta/info.json").read_text())
    assert (
        info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["splits"] == {"train": "0:4", "test": "4:5"}
    )
    f = info["features"]
    assert f["observation.image"]["dtype"] == "video" and f["observation.image"]["shape"] == [96, 96, 3]
    assert (
        f["observation.state"]["shape"] == [2]
        and f["action"]["shape"] == [2]
        and f["observation.environment_state"]["shape"] == [3]  # lerobot's name for the T's state
        and f["next.reward"] == {"dtype": "float32", "shape": [1], "names": None}
        and f["next.success"]["dtype"] == "bool"
    )
    assert info["robot_type"] == "unknown"  # as lerobot's own pusht says
    for rel in ("meta/episodes/chunk-000/file-000.parquet", "data/chunk-000/file-000.parquet", "meta/tasks.parquet",
                "meta/stats.json", "videos/observation.image/chunk-000/file-000.mp4", "preview/episode_000.mp4"):  # fmt: skip
        assert (pusht / rel).is_file(), rel
    table = pq.read_table(pusht / "data/chunk-000/file-000.parquet")
    assert table.num_rows == 5 * 41 and set(table.column("episode_index").to_pylist()) == set(range(5))
    state = np.array(table.column("observation.state").to_pylist())
    steps = np.linalg.norm(np.diff(state, axis=0), axis=1)[np.diff(table.column("episode_index").to_numpy()) == 0]
    assert steps.max() <= STEP_PX  # the exploration's bound
    pose = np.array(table.column("observation.environment_state").to_pylist())
    made = json.loads((pusht / "synthetic.json").read_text())
    assert 0 < made["t_moves_fraction"] <= 1 and made["step_bound_px"]["env_512"] == STEP_PX
    assert block_moves(pose[:41]).shape == (40,)


def test_lerobots_metadata_as_lerobot_writes_it(pusht: Path) -> None:
    """What lerobot's reader and its editing tools read: the task text as tasks.parquet's index,
    stats with count and quantiles for every feature (the camera's per channel), the episodes
    table's own file indices and per-episode stats."""
    tasks = pq.read_table(pusht / "meta/tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]
    assert tasks.column("__index_level_0__").to_pylist() == [TASK] and tasks.column("task_index").to_pylist() == [0]
    stats = json.loads((pusht / "meta/stats.json").read_text())
    info = json.loads((pusht / "meta/info.json").read_text())
    assert set(stats) == set(info["features"])  # every feature, the camera and the index columns included
    fields = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    assert all(set(v) == fields for v in stats.values())
    image = stats["observation.image"]
    assert np.array(image["mean"]).shape == (3, 1, 1) and 0 < np.array(image["mean"]).min() <= 1
    assert stats["action"]["count"] == [5 * 41]
    episodes = pq.read_table(pusht / "meta/episodes/chunk-000/file-000.parquet")
    cols = set(episodes.column_names)
    assert {"meta/episodes/chunk_index", "meta/episodes/file_index", "stats/observation.image/count"} <= cols
    assert episodes.column("stats/action/count").to_pylist() == [[41]] * 5


def test_lerobot_reads_it_when_it_is_installed(pusht: Path) -> None:
    """Checked against the real lerobot where it is installed (never a dependency of clasp)."""
    pytest.importorskip("lerobot")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/pusht", root=pusht, video_backend="pyav")
    assert ds[0]["task"] == TASK and ds.meta.get_task_index(TASK) == 0 and len(ds) == 5 * 41


def test_it_is_deterministic_per_seed(pusht: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    run("gen-data", "--dataset", "pusht", "--out", again, "--train", 4, "--test", 1, "--seq-len", 41, "--workers", 2,
        "--codec", "h264")  # fmt: skip
    a, b = (pq.read_table(d / "data/chunk-000/file-000.parquet") for d in (pusht, again))
    assert a.equals(b)  # two workers or one: the same episodes


def test_the_reader_reads_it_and_the_chain_runs(pusht: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CLASP_HOME", str(tmp_path / "home"))
    ds = open_dataset(pusht, "lerobot", 64, show_progress=False)
    d = ds.describe()
    assert d["labels"] == "delta:observation.state" and d["counts"] == {"train": 8, "test": 2}  # 2 clips an episode
    run_dir = tmp_path / "run"
    res = run("train", "--dataset", "lerobot", "--data", pusht, "--out", run_dir, "--steps", 1, "--batch-size", 2)
    assert res.exit_code == 0, res.output
    res = run("fit-map", "--checkpoint", run_dir / "last", "--data", pusht, "--map-steps", 10, "--heldout", 2)
    assert res.exit_code == 0, res.output
    fit = json.loads(res.stdout)
    assert fit["labeled"] == 8 and len(fit["action_range"][0]) == 2  # 2-D agent moves
    preview = pusht / "preview" / "episode_000.mp4"  # 96×96: letterboxed to the model's 64
    res = run("transplant", preview, preview, "--checkpoint", run_dir / "last", "--out", tmp_path / "t.mp4")
    assert res.exit_code == 0 and "resized from 96x96 to 64x64" in res.stderr, res.output
    mid = (np.array(fit["action_range"][0]) + np.array(fit["action_range"][1])) / 2  # an agent move, px
    moves = ",".join(f"{v:.4f}" for v in np.concatenate([mid, mid]))
    res = run("predict", preview, "--actions", moves, "--checkpoint", run_dir / "last", "--out", tmp_path / "p.mp4")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["frames"] == 3 and "start resized from 96x96" in res.stderr


def test_the_detectors_find_the_agent_and_the_t_to_sub_pixel() -> None:
    from clasp_cli.media import letterbox
    from clasp_cli.perceive.pusht import block_centroid, detect_agent, detect_block, estimate_block_pose, to_px
    from clasp_cli.sim.pusht import explore, make_env

    env = make_env(96)
    ep = explore(env, 7, 30)
    frames = np.stack([letterbox(f, 64) for f in ep["frames"]])  # as training sees them
    agent = np.linalg.norm(detect_agent(frames) - to_px(ep["observation.state"], 64), axis=1)
    block = np.linalg.norm(detect_block(frames) - to_px(block_centroid(ep[ENV_STATE]), 64), axis=1)
    assert np.median(agent) < 0.2 and agent.max() < 0.6, agent
    assert np.median(block) < 0.3 and block.max() < 1.0, block
    pose = estimate_block_pose(frames[0])
    true = ep[ENV_STATE][0]
    assert np.linalg.norm(pose[:2] - true[:2]) < 6 and abs((pose[2] - true[2] + np.pi) % (2 * np.pi) - np.pi) < 0.1
    blank = np.full((2, 64, 64, 3), 255, np.uint8)
    assert np.isnan(detect_agent(blank)).all() and np.isnan(detect_block(blank)).all()  # nothing there: no guess
    assert estimate_block_pose(blank[0]) is None
    blue = np.zeros((1, 64, 64, 3), np.uint8)
    blue[..., 2] = 200  # the reacher's floor is blue: no agent there
    assert np.isnan(detect_agent(blue)).all()


def test_the_world_starts_where_asked_and_moves_by_displacements() -> None:
    from clasp_cli.sim.pusht import PushTWorld

    with PushTWorld(64) as world:
        world.reset_to(np.array([100.0, 120.0]), np.array([300.0, 250.0, 1.0]))
        body = world.env.unwrapped.block
        assert np.allclose(world.state, [100, 120]) and np.allclose([*body.position, body.angle], [300, 250, 1.0])
        before = world.state
        after = world.command(np.array([40.0, 0.0]))
        assert 5 < after[0] - before[0] < 20 and abs(after[1] - before[1]) < 1  # the PD lags behind its target
        for move in ([30.0, -10.0], [-25.0, 15.0]):  # moving now: its velocity carries it on
            before = world.state
            assert np.allclose(world.step(np.array(move)) - before, move, atol=0.01)  # a displacement, as planned
        assert world.render().shape == (64, 64, 3)


def test_pushts_tables_and_servo_run_from_the_cli(pusht: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CLASP_HOME", str(tmp_path / "home"))
    clasp, sup = tmp_path / "clasp", tmp_path / "sup"
    for out, model in ((clasp, "clasp"), (sup, "supervised")):
        res = run("train", "--dataset", "lerobot", "--data", pusht, "--out", out, "--model", model, "--steps", 1,
                  "--batch-size", 2)  # fmt: skip
        assert res.exit_code == 0, res.output
    doc = json.loads((sup / "last/config.json").read_text())
    assert doc["model"]["action_dim"] == 2 and len(doc["data"]["action_range"][0]) == 2  # 2-D moves, their range
    res = run("fit-map", "--checkpoint", clasp / "last", "--data", pusht, "--map-steps", 10, "--heldout", 2)
    assert res.exit_code == 0, res.output
    res = run("predict", "--dataset", "pusht", "--data", pusht, "--checkpoint", clasp / "last", "--checkpoint",
              sup / "last", "--sequences", 2, "--strip", tmp_path / "strip.png")  # fmt: skip
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["rows"]
    assert [r["row"] for r in rows] == ["Start State", "Random", "clasp", "sup"]
    assert all(r["mean"] >= 0 and len(r["per_step_mean"]) == 10 for r in rows) and "T error" in res.stderr
    from clasp_cli.media import read_frames

    strip = read_frames(tmp_path / "strip.png")[0]  # 2 clips × (truth + 2 models) rows of 10 frames, 2× scale
    assert strip.shape[0] > 2 * 3 * 128 and strip.shape[1] > 10 * 128
    goal, start = tmp_path / "goal.png", tmp_path / "start.png"
    from clasp_cli.media import write_image
    from clasp_cli.sim.pusht import PushTWorld

    with PushTWorld(64) as world:
        world.reset(3)
        write_image(start, world.render())
        world.wander(3, 3)
        write_image(goal, world.render())
    res = run("servo", "--dataset", "pusht", "--goal", goal, "--start", start, "--checkpoint", sup / "last",
              "--out", tmp_path / "s.mp4", "--samples", 4, "--iterations", 1)  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert (
        len(doc["positions"]) == len(doc["moves"]) + 1 and doc["start_distance"] > 0 and (tmp_path / "s.mp4").is_file()
    )
    assert all(round(v, 2) == v for move in doc["moves"] for v in move)  # no float32 noise in the JSON
    # A goal where the agent already is: any move ends farther, which the JSON and stderr say.
    res = run("servo", "--dataset", "pusht", "--goal", start, "--start", start, "--checkpoint", sup / "last",
              "--out", tmp_path / "s2.mp4", "--samples", 4, "--iterations", 1, "--control-steps", 1)  # fmt: skip
    doc = json.loads(res.stdout)
    assert res.exit_code == 0 and doc["ended_farther"] is (doc["final_distance"] > doc["start_distance"]), res.output
    assert ("ended farther" in res.stderr) is doc["ended_farther"]
    # The supervised model predicts from 2-D moves, typed as numbers or as JSON pairs, from any size.
    big = tmp_path / "big.png"
    write_image(big, np.kron(read_frames(start)[0], np.ones((3, 3, 1), np.uint8)))
    for actions in ("8,0,0,8", "[[8, 0], [0, 8]]"):
        res = run("predict", big, "--actions", actions, "--checkpoint", sup / "last", "--out", tmp_path / "p.gif",
                  "--force")  # fmt: skip
        assert res.exit_code == 0, res.output
        assert json.loads(res.stdout)["actions"] == [[8.0, 0.0], [0.0, 8.0]]
    res = run("servo", "--dataset", "pusht", "--episodes", 1, "--checkpoint", clasp / "last", "--samples", 4,
              "--iterations", 1, "--control-steps", 2)  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert [r["row"] for r in doc["rows"]] == ["Start Position", "Random", "clasp"]
    assert (doc["cem"]["samples"], doc["cem"]["elites"]) == (4, 3)  # samples given: the reacher's elites
    res = run("servo", "--dataset", "pusht", "--episodes", 1, "--checkpoint", clasp / "last", "--iterations", 1,
              "--control-steps", 1)  # fmt: skip
    assert res.exit_code == 0, res.output
    cem = json.loads(res.stdout)["cem"]
    assert (cem["samples"], cem["elites"]) == (30, 5)  # PushT's own
    res = run("servo", "--dataset", "pusht", "--goal", goal, "--start-angle", 10, "--checkpoint", clasp / "last")
    assert res.exit_code == 2 and "--start-angle is the reacher's" in res.output
    blank = tmp_path / "blank.png"
    write_image(blank, np.full((64, 64, 3), 255, np.uint8))
    res = run("servo", "--dataset", "pusht", "--goal", blank, "--checkpoint", clasp / "last")
    assert res.exit_code == 2 and "no agent" in res.output

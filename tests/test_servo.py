import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import one_line_error
from conftest import run_cli as run

from clasp_cli.errors import ClaspError
from clasp_cli.media import read_frames, write_image
from clasp_cli.model.checkpoint import load_model
from clasp_cli.plan.cem import CEMConfig
from clasp_cli.plan.features import Features, cosine_distance, load_vgg16, vgg16_features
from clasp_cli.plan.servo import angular_distance, episode_setup
from clasp_cli.sim.reacher import Reacher


@pytest.fixture(scope="module")
def goal_png(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("goal") / "goal.png"
    with Reacher() as env:
        env.reset(100.0)
        write_image(path, env.render())
    return path


def test_servo_executes_t_steps_and_writes_video_plan_and_json(
    tiny_mapped: Path, goal_png: Path, tmp_path: Path
) -> None:
    out, plan = tmp_path / "s.mp4", tmp_path / "plan.png"
    res = run(
        "servo",
        "--goal",
        goal_png,
        "--start-angle",
        40,
        "--checkpoint",
        tiny_mapped,
        "--out",
        out,
        "--plot",
        plan,
        "--control-steps",
        3,
        "--horizon",
        2,
        "--json",
        tmp_path / "s.json",
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "s.json").read_text())
    assert len(doc["actions"]) == 3 and len(doc["angles"]) == 4 and doc["start_angle"] == 40.0
    assert all(0.0 <= u <= 40.0 for u in doc["actions"])  # executed actions stay in the trained range
    assert doc["angles"][-1] == pytest.approx((40 + sum(doc["actions"])) % 360, abs=0.01)  # JSON rounds to 1e-3
    assert doc["goal_angle"] == pytest.approx(100.0, abs=1.0)
    assert doc["final_distance_deg"] == pytest.approx(angular_distance(doc["final_angle"], doc["goal_angle"]), abs=1e-3)
    video = read_frames(out)
    assert video.shape == (4, 22 + 128, 260, 3)  # each frame beside the goal, at twice the size, labels above
    assert (video[:, :22].min(axis=(1, 2, 3)) < 100).all()  # every frame labelled (black text on white)
    goal_cell = video[:, 22:, 132:][:, ::2, ::2].astype(int)
    assert np.abs(goal_cell - read_frames(goal_png)[0]).mean() < 8  # the goal on the right (mp4 is lossy)
    # one row per step (observation + horizon) at twice the size, under the column labels, over a caption
    shape = read_frames(plan).shape
    assert shape[1] == 22 + 3 * 128 + 20 and 3 * 128 < shape[2] < 3 * 128 + 170


def test_servo_bad_inputs(tiny_checkpoint: Path, tiny_mapped: Path, goal_png: Path, tmp_path: Path) -> None:
    blank = tmp_path / "blank.png"
    write_image(blank, np.full((64, 64, 3), 90, np.uint8))
    res = run("servo", "--goal", goal_png, "--checkpoint", tiny_checkpoint, "--out", tmp_path / "a.mp4")
    assert res.exit_code == 2 and "clasp fit-map" in res.stderr
    res = run(
        "servo",
        "--goal",
        blank,
        "--start-angle",
        0,
        "--checkpoint",
        tiny_mapped,
        "--control-steps",
        1,
        "--horizon",
        1,
        "--out",
        tmp_path / "b.mp4",
        "--json",
        tmp_path / "b.json",
    )
    one_line_error(res, "no arm detected in the goal")  # a blank goal is refused, not planned toward
    assert not (tmp_path / "b.mp4").exists() and not (tmp_path / "b.json").exists()
    res = run(
        "servo",
        "--goal",
        goal_png,
        "--start-angle",
        110,
        "--checkpoint",
        tiny_mapped,
        "--control-steps",
        1,
        "--horizon",
        1,
        "--out",
        tmp_path / "c.mp4",
        "--json",
        tmp_path / "c.json",
    )
    # 1 step of at most 40° cannot reach a goal 350° away: planned toward, and the exit code says so
    doc = json.loads((tmp_path / "c.json").read_text())
    assert res.exit_code == 3 and doc["reachable"] is False and "cannot be reached" in doc["notes"][0]
    res = run("servo", "--goal", goal_png, "--start", blank, "--checkpoint", tiny_mapped, "--out", tmp_path / "d.mp4")
    assert res.exit_code == 2 and "no arm detected in the start image" in res.stderr
    assert not (tmp_path / "d.mp4").exists()
    res = run("servo", "--goal", goal_png, "--elites", 11)
    assert res.exit_code == 2 and "--elites must be between 1 and --samples (10)" in res.stderr


def test_servo_evaluation_mode_gives_table_2_rows(
    tiny_mapped: Path, tiny_supervised: Path, tiny_agrawal: Path, tmp_path: Path
) -> None:
    ckpts = [a for c in (tiny_mapped, tiny_supervised, tiny_agrawal) for a in ("--checkpoint", c)]
    fig = tmp_path / "fig6.png"
    res = run(
        "servo",
        "--episodes",
        3,
        *ckpts,
        "--control-steps",
        2,
        "--horizon",
        2,
        "--json",
        tmp_path / "t.json",
        "--plot",
        fig,
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "t.json").read_text())
    rows = {r["row"]: r for r in doc["rows"]}
    assert list(rows) == ["Start Position", "Random", "tiny-mapped", "tiny-sup", "tiny-agrawal"]
    assert [rows[n]["kind"] for n in ("tiny-mapped", "tiny-sup", "tiny-agrawal")] == ["clasp", "supervised", "agrawal"]
    assert rows["tiny-sup"]["labeled"] == 4 and rows["tiny-mapped"]["labeled"] == 4
    assert all(r["episodes"] == 3 and 0 <= r["mean"] <= 180 for r in rows.values())
    assert rows["tiny-sup"]["ms_per_step"] > 0 and "| Start Position |" in doc["markdown"]
    assert read_frames(fig).shape[0] == 1 and read_frames(fig).std() > 0  # the efficiency figure


def test_episodes_put_the_goal_within_t_steps_of_the_start() -> None:
    rng = np.random.default_rng(0)
    cfg = CEMConfig()
    for _ in range(100):
        start, goal = episode_setup(rng, cfg, (0.0, 40.0))
        assert 0 <= (goal - start) % 360 <= cfg.steps * 40.0


def test_cost_features_rank_the_goal_itself_first(tiny_checkpoint: Path, tmp_path: Path) -> None:
    model, _ = load_model(tiny_checkpoint)
    with Reacher() as env:
        frames = []
        for a in (0.0, 10.0, 90.0):
            env.reset(a)
            frames.append(env.render())
    x = torch.from_numpy(np.stack(frames)).movedim(-1, 1).float() / 255
    for kind in ("pixels", "encoder"):
        with torch.no_grad():
            f = Features(kind, model).eval()
            d = cosine_distance(f(x), f(x[:1])[0])
        assert d[0].abs() < 1e-5 and (d[1:] > d[0]).all()
        if kind == "pixels":  # an untrained encoder need not order the others
            assert d[1] < d[2]
    torch.save({f"features.{k}": v for k, v in vgg16_features().state_dict().items()}, tmp_path / "vgg.pth")
    assert isinstance(load_vgg16(tmp_path / "vgg.pth"), torch.nn.Sequential)
    (tmp_path / "bad.pth").write_bytes(b"nope")
    with pytest.raises(ClaspError, match="cannot read VGG16 weights"):
        load_vgg16(tmp_path / "bad.pth")


def test_the_forward_inverse_model_plans_but_cannot_predict_video(
    tiny_plain: Path, tiny_agrawal: Path, goal_png: Path, tmp_path: Path
) -> None:
    cfg = json.loads((tiny_agrawal / "config.json").read_text())
    assert cfg["model"]["kind"] == "agrawal" and cfg["train"]["labeled"] == 4
    res = run(
        "servo",
        "--goal",
        goal_png,
        "--start-angle",
        60,
        "--checkpoint",
        tiny_agrawal,
        "--control-steps",
        2,
        "--out",
        tmp_path / "s.gif",
        "--plot",
        tmp_path / "p.png",
        "--json",
        tmp_path / "s.json",
    )
    assert res.exit_code == 0, res.output
    assert len(json.loads((tmp_path / "s.json").read_text())["actions"]) == 2
    start = tiny_plain / "preview" / "seq_000" / "frame_00.png"
    res = run("predict", start, "--actions", "5", "--checkpoint", tiny_agrawal, "--out", tmp_path / "p.mp4")
    assert res.exit_code == 2 and "predicts features, not video" in res.stderr
    for cmd in (["fit-map", "--data", tiny_plain], ["transplant", start, start]):
        res = run(*cmd, "--checkpoint", tiny_agrawal)
        assert res.exit_code == 2 and "labeled baseline" in res.stderr, res.output

"""Video clasp did not make: local LeRobot datasets (v2.1 and v3.0, AV1 and H.264) and folders of
videos, decoded once into a clip cache, then trained on, grounded and used like the reacher."""

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import one_line_error
from conftest import run_cli as run
from lerobot_data import episode, write_lerobot

from clasp_cli.data.clips import CLIP_LEN
from clasp_cli.data.dataset import open_dataset
from clasp_cli.errors import ClaspError
from clasp_cli.media import letterbox, write_image, write_video


@pytest.fixture(autouse=True)
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Caches go to this test's own folder."""
    monkeypatch.setenv("CLASP_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


@pytest.mark.parametrize(("version", "codec"), [("v3.0", "av1"), ("v2.1", "h264"), ("v3.0", "h264"), ("v2.1", "av1")])
def test_both_layouts_and_both_codecs_read_the_same_episodes(tmp_path: Path, version: str, codec: str) -> None:
    lengths = (24, 45, 22, 41)
    ds = open_dataset(write_lerobot(tmp_path / "d", version, codec, lengths), "lerobot", 64, show_progress=False)
    # clips of CLIP_LEN frames, never across an episode: 1 + 2 + 1 + 2, the last episode held out
    assert ds.describe()["counts"] == {"train": 4, "test": 2}
    train = ds.split("train")
    assert train.frames.shape == (4, CLIP_LEN, 64, 64, 3) and train.actions.shape == (4, CLIP_LEN - 1, 2)
    for clip, (ep, start) in enumerate([(0, 0), (1, 0), (1, 20), (2, 0)]):
        frames, state, _ = episode(ep, lengths[ep], 64, 96)
        np.testing.assert_allclose(train.state[clip], state[start : start + CLIP_LEN])
        # the default label of an absolute target position: the state's change to the next frame
        np.testing.assert_allclose(train.actions[clip], np.diff(state[start : start + CLIP_LEN], axis=0), atol=1e-5)
        want = np.stack([letterbox(f, 64) for f in frames[start : start + CLIP_LEN]]).astype(int)
        assert np.abs(train.frames[clip].astype(int) - want).mean() < 6  # the codec's loss only
    assert train.frames[0][:, :8].max() < 20  # 64×96 letterboxed: black bars above and below


def test_the_cache_is_decoded_once_and_keyed_by_the_files(tmp_path: Path, home: Path) -> None:
    root = write_lerobot(tmp_path / "d")
    first = open_dataset(root, "lerobot", 64, show_progress=False)
    again = open_dataset(root, "lerobot", 64, show_progress=False)
    assert again.folder == first.folder and first.manifest["decode_frames_per_s"] > 0
    assert first.manifest["bytes"] > 0 and len(list((home / "cache").iterdir())) == 1
    other_labels = open_dataset(root, "lerobot", 64, labels="action", show_progress=False)
    assert other_labels.folder == first.folder  # labels are read from the tables, not the cache
    video = next((root / "videos").rglob("*.mp4"))
    write_lerobot(tmp_path / "other", lengths=(24, 31, 22))  # a changed episode, same names
    shutil.copy(next((tmp_path / "other" / "videos").rglob("*.mp4")), video)
    changed = open_dataset(root, "lerobot", 64, show_progress=False)
    assert changed.folder != first.folder


def test_labels_a_column_or_the_change_of_one(tmp_path: Path) -> None:
    root = write_lerobot(tmp_path / "d")
    _, state, action = episode(0, 24, 64, 96)
    ds = open_dataset(root, "lerobot", 64, labels="action", show_progress=False)
    np.testing.assert_allclose(ds.split("train").actions[0], action[: CLIP_LEN - 1], atol=1e-5)
    ds = open_dataset(root, "lerobot", 64, labels="delta:observation.state[0:1]", show_progress=False)
    assert ds.action_dim == 1
    np.testing.assert_allclose(ds.split("train").actions[0][:, 0], np.diff(state[:CLIP_LEN, 0]), atol=1e-5)
    for spec, message in [("weird spec!", "give COLUMN"), ("velocity", "no column 'velocity'")]:
        with pytest.raises(ClaspError, match=message):
            open_dataset(root, "lerobot", 64, labels=spec, show_progress=False)


def test_two_cameras_need_a_choice(tmp_path: Path) -> None:
    root = write_lerobot(tmp_path / "d", cameras=("observation.images.top", "observation.images.wrist"))
    with pytest.raises(ClaspError, match="2 cameras: choose one with --camera"):
        open_dataset(root, "lerobot", 64, show_progress=False)
    with pytest.raises(ClaspError, match="no camera 'left'; its cameras: observation.images.top"):
        open_dataset(root, "lerobot", 64, camera="left", show_progress=False)
    ds = open_dataset(root, "lerobot", 64, camera="observation.images.wrist", show_progress=False)
    assert ds.describe()["camera"] == "observation.images.wrist"


def test_short_episodes_are_skipped_and_counted_or_refused(tmp_path: Path) -> None:
    ds = open_dataset(write_lerobot(tmp_path / "a", lengths=(24, 12, 30, 22)), "lerobot", 64, show_progress=False)
    assert ds.manifest["episodes"]["skipped_shorter_than_a_clip"] == 1 and ds.manifest["episodes"]["kept"] == 3
    with pytest.raises(ClaspError, match="no episode is long enough for a 20-frame clip"):
        open_dataset(write_lerobot(tmp_path / "b", lengths=(12, 15)), "lerobot", 64, show_progress=False)


def test_bad_datasets_are_one_line_and_leave_no_cache(tmp_path: Path, home: Path) -> None:
    root = write_lerobot(tmp_path / "d", "v3.0", "h264")

    def refused(message: str, *extra: str) -> None:
        res = run("train", "--dataset", "lerobot", "--data", root, "--out", tmp_path / "r", *extra)
        # exit 2, and one error line (after the decoding progress, where it had begun) naming the problem
        assert res.exit_code == 2 and "Traceback" not in res.output, res.output
        errors = [line for line in res.stderr.splitlines() if line.startswith("clasp: error:")]
        assert len(errors) == 1 and message in errors[0] and res.stderr.strip().endswith(errors[0]), res.stderr
        assert not (tmp_path / "r").exists()
        assert not (home / "cache").exists() or not [p for p in (home / "cache").iterdir() if p.name.startswith(".")]

    info = json.loads((root / "meta/info.json").read_text())
    (root / "meta/info.json").write_text(json.dumps({**info, "codebase_version": "v1.6"}))
    refused("codebase_version 'v1.6' is not one clasp reads")
    (root / "meta/info.json").unlink()
    refused("is not a LeRobot dataset (no meta/info.json)")
    (root / "meta/info.json").write_text(json.dumps(info))
    data = root / "data/chunk-000/file-000.parquet"
    good = data.read_bytes()
    data.write_bytes(good[: len(good) // 2])
    refused("file-000.parquet is not a readable parquet file")
    data.write_bytes(good)
    video = root / "videos/observation.image/chunk-000/file-001.mp4"
    whole = video.read_bytes()
    video.write_bytes(whole[: len(whole) // 3])
    refused("file-001.mp4 cannot be decoded (episodes 2)")  # the second file holds episode 2
    video.write_bytes(whole[: len(whole) * 3 // 4])
    refused("file-001.mp4")
    shutil.rmtree(root)
    root = write_lerobot(tmp_path / "d", "v2.1", "h264")
    table = pq.read_table(root / "data/chunk-000/episode_000001.parquet")
    words = pa.array([["left", "up"]] * table.num_rows, pa.list_(pa.string()))
    pq.write_table(
        table.set_column(table.column_names.index("action"), "action", words),
        root / "data/chunk-000/episode_000001.parquet",
    )
    refused("column 'action' does not hold numbers", "--labels", "action")


def test_train_fit_map_transplant_and_predict_on_a_lerobot_dataset(tmp_path: Path) -> None:
    root = write_lerobot(tmp_path / "d", "v3.0", "av1", lengths=(41, 45, 40, 44, 42))
    run_dir = tmp_path / "run"
    res = run("train", "--dataset", "lerobot", "--data", root, "--out", run_dir, "--steps", 2, "--batch-size", 2)
    assert res.exit_code == 0, res.output
    doc = json.loads((run_dir / "last" / "config.json").read_text())
    assert doc["data"]["dataset"] == "lerobot" and doc["data"]["labels"] == "delta:observation.state"
    assert doc["model"]["skips"] is True  # a scene clasp did not draw: the decoder copies it through skips
    # and carries the previous frame's pixels, with the pixels that change weighed more
    assert doc["model"]["output"] == "carry" and doc["model"]["motion_weight"] == 10.0
    assert doc["model"]["round_masks"] is True  # its masks say yes or no when it predicts
    # q(z) reads how each whole-pixel shift explains the changed pixels, from a mean at unit scale,
    # and z multiplies the generator's output
    assert doc["model"]["posterior_shifts"] is True and doc["model"]["posterior_frames"] is False
    assert doc["model"]["posterior_unit"] is True and doc["model"]["latent_transform"] is True
    assert (doc["model"]["comp_len"], doc["model"]["comp_frames"]) == (2, 1)  # a composition a carry reaches
    assert doc["model"]["comp_per_frame"] is True  # that weighs as one predicted frame
    assert doc["model"]["beta_warmup"] == 600 and doc["model"]["kl_free"] == 12.0
    assert doc["model"]["sample_noise"] == 0.25  # the generator trains on a narrower sample of q(z)
    # and the moves of 8 colour kinds of what changes, fitted on the training frames, among which
    # the motion weight is shared
    assert doc["model"]["colour_kinds"] == 8 and len(doc["model"]["kind_colours"]) == 24
    assert doc["model"]["kind_weights"] is True
    assert doc["model"]["teacher_posterior"] is False  # every step's error trains q(z)
    first = json.loads((run_dir / "metrics.jsonl").read_text().splitlines()[0])
    # the first step's KL is not in its loss: β_z rises from 0 (at full β_z the free nats alone add 6);
    # the composed frame weighs as one of the predicted ones
    predicted = doc["model"]["n_cond"] + doc["model"]["n_future"] - 1
    assert abs(first["loss"] - first["rec"] - first["rec_comp"] / predicted) < 1.0
    res = run("fit-map", "--checkpoint", run_dir / "last", "--data", root, "--map-steps", 20, "--heldout", 2)
    assert res.exit_code == 0, res.output
    fit = json.loads(res.stdout)
    assert fit["labeled"] == 8 and len(fit["action_range"][0]) == 2  # every train clip (4 episodes × 2), 2-D moves
    clip = tmp_path / "clip.mp4"
    write_video(clip, np.stack([letterbox(f, 64) for f in episode(0, 41, 64, 96)[0][:8]]))
    res = run("transplant", clip, clip, "--checkpoint", run_dir / "last", "--out", tmp_path / "t.mp4")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["frames"] == 8 and "detector" not in json.loads(res.stdout)
    lo, hi = np.array(fit["action_range"][0]), np.array(fit["action_range"][1])
    move = ",".join(f"{v:.3f}" for v in np.concatenate([(lo + hi) / 2, (lo + hi) / 2]))
    res = run("predict", clip, "--actions", move, "--checkpoint", run_dir / "last", "--out", tmp_path / "p.mp4")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["frames"] == 3 and json.loads(res.stdout)["actions"][0] == pytest.approx(
        list((lo + hi) / 2), abs=1e-3
    )
    one_line_error(
        run("predict", clip, "--actions", "1,2,3", "--checkpoint", run_dir / "last", "--out", tmp_path / "q.mp4"),
        "do not make 2-number actions",
    )
    res = run("train", "--dataset", "lerobot", "--data", root, "--out", tmp_path / "fi", "--model", "agrawal")
    one_line_error(
        res, "--model agrawal trains on the reacher's angle labels; on this data train clasp, baseline or supervised"
    )


def test_a_folder_of_videos_of_any_size_with_labels_for_some(tmp_path: Path) -> None:
    folder = tmp_path / "videos"
    folder.mkdir()
    labels = {}
    for i, (h, w, n) in enumerate([(48, 80, 26), (64, 64, 41), (90, 60, 23)]):
        frames, state, _ = episode(i, n, h, w)
        name = f"ep{i}.mp4" if i != 1 else "ep1.gif"
        write_video(folder / name, frames)
        labels[name] = np.diff(state, axis=0).tolist()
    shots = folder / "ep0_frames"  # sorted after ep0.mp4: the second episode
    shots.mkdir()
    for t, f in enumerate(episode(3, 21, 64, 64)[0]):
        write_image(shots / f"{t:03d}.png", f)
    (folder / "notes.txt").write_text("not a video")
    (folder / "labels.json").write_text(json.dumps({"format": "clasp-video-labels", "episodes": labels}))
    ds = open_dataset(folder, "videos", 64, show_progress=False)
    assert ds.manifest["episodes"] == {"kept": 4, "skipped_shorter_than_a_clip": 0, "test": 1}
    assert ds.action_dim == 2 and ds.describe()["counts"] == {"train": 4, "test": 1}
    train = ds.split("train")
    assert np.isnan(train.actions[1]).all()  # the frame folder has no labels
    np.testing.assert_allclose(train.actions[0], np.diff(episode(0, 26, 48, 80)[1], axis=0)[: CLIP_LEN - 1], atol=1e-5)
    run_dir = tmp_path / "run"
    res = run("train", "--dataset", "videos", "--data", folder, "--out", run_dir, "--steps", 1, "--batch-size", 2)
    assert res.exit_code == 0, res.output
    res = run("fit-map", "--checkpoint", run_dir / "last", "--data", folder, "--map-steps", 10, "--heldout", 1)
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["labeled"] == 3  # the unlabeled clip is passed over
    (folder / "labels.json").write_text(json.dumps({"format": "clasp-video-labels", "episodes": {"ep0.mp4": [["x"]]}}))
    with pytest.raises(ClaspError, match="must be numbers"):
        open_dataset(folder, "videos", 64, show_progress=False)


def test_pusht_without_gym_pusht_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(__import__("sys").modules, "gym_pusht", None)  # as if not installed
    res = run("gen-data", "--dataset", "pusht", "--out", tmp_path / "p")
    one_line_error(res, "PushT needs gym-pusht: pip install '.[pusht]'")
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("version", ["v3.0", "v2.1"])
def test_an_image_only_dataset_trains_and_grounds_as_a_video_one(version: str, tmp_path: Path) -> None:
    """lerobot with use_videos=False keeps each frame as PNG bytes in the parquet."""
    root = write_lerobot(tmp_path / "d", version, lengths=(41, 45, 40, 44, 42), images=True)
    assert not (root / "videos").exists()
    frames = open_dataset(root, "lerobot", 64).split("train").frames
    truth = np.stack([letterbox(f, 64) for f in episode(0, 41, 64, 96)[0][:20]])
    assert np.abs(np.asarray(frames[0]).astype(int) - truth).max() <= 1  # PNG is exact, up to the letterbox
    run_dir = tmp_path / "run"
    res = run("train", "--dataset", "lerobot", "--data", root, "--out", run_dir, "--steps", 1, "--batch-size", 2)
    assert res.exit_code == 0, res.output
    res = run("fit-map", "--checkpoint", run_dir / "last", "--data", root, "--map-steps", 5, "--heldout", 2)
    assert res.exit_code == 0, res.output


def test_camera_stats_from_histograms_are_numpys_over_every_pixel() -> None:
    from clasp_cli.data.lerobot_write import QUANTILES, feature_stats

    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, (7, 9, 11, 3)).astype(np.uint8)
    frames[..., 1] = rng.integers(40, 43, frames.shape[:3])  # few distinct values: ties at every quantile
    stats = feature_stats(frames, image=True)
    x = frames.reshape(-1, 3).astype(np.float64) / 255.0
    want = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}
    want |= {f"q{round(q * 100):02d}": np.quantile(x, q, axis=0) for q in QUANTILES}
    for key, value in want.items():
        assert stats[key].shape == (3, 1, 1)
        np.testing.assert_allclose(stats[key].ravel(), value, atol=1e-12, err_msg=key)
    assert stats["count"].tolist() == [7]

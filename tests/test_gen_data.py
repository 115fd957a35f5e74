import json
from pathlib import Path

import numpy as np
import pytest

from clasp_cli.data.dataset import ReacherDataset
from clasp_cli.data.generate import AGENT_HALF_WIDTHS, AGENT_LENGTHS, TEST_AGENT, GenConfig, generate
from clasp_cli.errors import ClaspError
from clasp_cli.sim.backgrounds import ProceduralBackgrounds


def small(**kw) -> GenConfig:
    return GenConfig(**{"n_train": 4, "n_test": 2, "seq_len": 4, "size": 32, "supersample": 1, **kw})


def test_dataset_layout_and_manifest(tiny_plain: Path) -> None:
    ds = ReacherDataset(tiny_plain)
    m = ds.manifest
    assert m["format"] == "clasp-dataset" and m["variant"] == "plain"
    assert m["counts"] == {"train": 6, "test": 4}
    tr = ds.split("train")
    assert tr.frames.shape == (6, 6, 64, 64, 3) and tr.frames.dtype == np.uint8
    assert tr.actions.shape == (6, 5)
    assert np.all((tr.actions >= 0) & (tr.actions <= 40))
    # angles are the running sum of actions, wrapped
    steps = (np.diff(tr.angles, axis=1) + 360) % 360
    np.testing.assert_allclose(steps, tr.actions, atol=1e-3)
    ds.verify()


def test_same_seed_same_dataset_whatever_the_workers(tmp_path: Path) -> None:
    a = generate(small(seed=5), tmp_path / "a", workers=1, show_progress=False)
    b = generate(small(seed=5), tmp_path / "b", workers=2, show_progress=False)
    c = generate(small(seed=6), tmp_path / "c", workers=1, show_progress=False)
    digest = lambda r: r["manifest"]["checksums"]["sha256"]  # noqa: E731
    assert digest(a) == digest(b)
    assert digest(a) != digest(c)


def test_agents_test_arm_is_held_out(tmp_path: Path) -> None:
    generate(small(variant="agents", n_train=30), tmp_path / "ag", workers=1, show_progress=False)
    ds = ReacherDataset(tmp_path / "ag")
    tr, te = ds.split("train"), ds.split("test")
    train_arms = set(zip(tr.arm_length.round(4), tr.arm_half_width.round(4), strict=True))
    assert len(train_arms) > 5
    assert all(a in AGENT_LENGTHS or np.isclose(a, AGENT_LENGTHS).any() for a, _ in train_arms)
    assert np.allclose(te.arm_length, TEST_AGENT.arm_length) and np.allclose(
        te.arm_half_width, TEST_AGENT.arm_half_width
    )
    assert not np.isclose(AGENT_LENGTHS, TEST_AGENT.arm_length).any()
    assert not np.isclose(AGENT_HALF_WIDTHS, TEST_AGENT.arm_half_width).any()
    assert len(AGENT_LENGTHS) * len(AGENT_HALF_WIDTHS) == 72


def test_backgrounds_variant_uses_disjoint_pools(tmp_path: Path) -> None:
    generate(small(variant="backgrounds"), tmp_path / "bg", workers=1, show_progress=False)
    ds = ReacherDataset(tmp_path / "bg")
    tr, te = ds.split("train"), ds.split("test")
    assert (tr.background >= 0).all() and (te.background >= 0).all()
    # a background is static over a sequence, and differs between sequences
    corner = tr.frames[:, :, 0, 0].astype(int)
    assert (corner == corner[:, :1]).all()
    assert len({tuple(c) for c in corner[:, 0]}) > 1
    src = ProceduralBackgrounds()
    assert not np.array_equal(src.get("train", 0, 32), src.get("test", 0, 32))
    np.testing.assert_array_equal(src.get("test", 3, 32), src.get("test", 3, 32))


def test_preview_is_written(tiny_plain: Path) -> None:
    prev = tiny_plain / "preview"
    labels = json.loads((prev / "labels.json").read_text())
    assert (prev / "seq_000.mp4").stat().st_size > 0
    assert len(list((prev / "seq_001").glob("frame_*.png"))) == 6
    assert len(labels["items"]["seq_000.mp4"]["angles"]) == 6
    np.testing.assert_allclose(
        labels["items"]["seq_001"]["angles"], ReacherDataset(tiny_plain).split("test").angles[1], atol=1e-3
    )


@pytest.mark.parametrize(
    "cfg, message",
    [
        (small(variant="striped"), "unknown variant"),
        (small(n_train=0), "must be > 0"),
        (small(n_test=-1), "must be > 0"),
        (small(seq_len=1), "seq-len"),
        (small(action_min=10, action_max=5), "action range"),
    ],
)
def test_bad_settings_are_refused_before_anything_is_written(tmp_path: Path, cfg: GenConfig, message: str) -> None:
    with pytest.raises(ClaspError, match=message):
        generate(cfg, tmp_path / "out", workers=1, show_progress=False)
    assert list(tmp_path.iterdir()) == []


def test_non_empty_out_needs_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(ClaspError, match="not empty"):
        generate(small(), out, workers=1, show_progress=False)
    assert (out / "keep.txt").exists()
    # --overwrite replaces a dataset gen-data wrote, never a folder of someone else's files
    with pytest.raises(ClaspError, match="holds files gen-data did not write"):
        generate(small(), out, workers=1, overwrite=True, show_progress=False)
    assert (out / "keep.txt").read_text() == "mine"
    (out / "keep.txt").unlink()
    generate(small(), out, workers=1, show_progress=False)
    generate(small(seed=9), out, workers=1, overwrite=True, show_progress=False)
    assert json.loads((out / "manifest.json").read_text())["seed"] == 9
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder left behind


def test_corrupt_dataset_is_a_clear_error(tmp_path: Path) -> None:
    generate(small(), tmp_path / "d", workers=1, show_progress=False)
    actions = tmp_path / "d" / "train" / "actions.npy"
    np.save(actions, np.zeros((2, 3), np.float32))
    with pytest.raises(ClaspError, match="corrupt"):
        ReacherDataset(tmp_path / "d").split("train")
    with pytest.raises(ClaspError, match="checksum"):
        ReacherDataset(tmp_path / "d").verify()
    with pytest.raises(ClaspError, match="not a clasp dataset"):
        ReacherDataset(tmp_path)


def test_render_workers_are_fresh_processes_never_forks_of_the_caller() -> None:
    """A worker forked after torch started its threads can wait forever on a lock one of them held."""
    from clasp_cli.data.staging import render_pool
    from clasp_cli.eval import plots  # noqa: F401  (in this process; no renderer imports it)

    with render_pool(1, "clasp_cli.data.generate") as pool:
        inherited = pool.apply(eval, ("'clasp_cli.eval.plots' in __import__('sys').modules",))
    assert inherited is False

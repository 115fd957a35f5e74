import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import TINY
from safetensors.torch import load_file

from clasp_cli.errors import ClaspError
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import ModelConfig, TrainConfig
from clasp_cli.train import train


def tcfg(**kw) -> TrainConfig:
    return TrainConfig(
        **{
            "steps": 4,
            "batch_size": 2,
            "lr": 1e-3,
            "log_every": 1,
            "eval_every": 1000,
            "sample_every": 1000,
            "checkpoint_every": 2,
            **kw,
        }
    )


def weights(run: Path) -> dict:
    return load_file(str(run / "last" / "model.safetensors"))


def test_training_writes_a_loadable_checkpoint_and_metrics(tiny_plain: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    out = tmp_path / "run"
    train(tiny_plain, out, ModelConfig(**TINY), tcfg(eval_every=4, sample_every=4), device="cpu", show_progress=False)
    lines = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines] == [1, 2, 3, 4]
    assert "latent" in lines[-1] and "pc1_pearson_u" in lines[-1]["latent"]
    assert (out / "samples" / "step_000004.gif").stat().st_size > 0
    model, doc = load_model(out / "last")
    assert doc["kind"] == "clasp" and model.cfg.composable and doc["data"]["variant"] == "plain"
    assert not list(out.glob(".*tmp*"))  # atomic writes leave nothing behind
    with pytest.raises(ClaspError, match="already holds a run"):
        train(tiny_plain, out, ModelConfig(**TINY), tcfg(), device="cpu", show_progress=False)


@pytest.fixture
def one_thread():
    """Bit-exact comparisons need one intra-op thread (parallel reductions may reorder sums)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_resume_continues_the_same_run(tiny_plain: Path, tmp_path: Path, one_thread: None) -> None:
    straight, split = tmp_path / "straight", tmp_path / "split"
    train(tiny_plain, straight, ModelConfig(**TINY), tcfg(steps=4), device="cpu", show_progress=False)
    train(tiny_plain, split, ModelConfig(**TINY), tcfg(steps=2), device="cpu", show_progress=False)
    train(tiny_plain, split, ModelConfig(**TINY), tcfg(steps=4), device="cpu", resume=True, show_progress=False)
    a, b = weights(straight), weights(split)
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    steps = [json.loads(x)["step"] for x in (split / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4]


def test_resume_may_lower_the_learning_rate(tiny_plain: Path, tmp_path: Path) -> None:
    run = tmp_path / "anneal"
    train(tiny_plain, run, ModelConfig(**TINY), tcfg(steps=2), device="cpu", show_progress=False)
    train(
        tiny_plain,
        run,
        ModelConfig(**TINY),
        tcfg(steps=3),
        device="cpu",
        resume=True,
        show_progress=False,
        lr_override=1e-5,
    )
    doc = json.loads((run / "last" / "config.json").read_text())
    trainer = json.loads((run / "last" / "trainer.json").read_text())
    assert doc["train"]["lr"] == 1e-5 and trainer["step"] == 3
    assert trainer["optimizer"]["param_groups"][0]["lr"] == 1e-5


def test_learning_rate_drops_once() -> None:
    from clasp_cli.train import lr_at

    cfg = TrainConfig(lr=1e-3, lr_drop_step=10, lr_drop_factor=0.1)
    assert [lr_at(cfg, s) for s in (0, 9, 10, 99)] == [1e-3, 1e-3, pytest.approx(1e-4), pytest.approx(1e-4)]
    assert lr_at(TrainConfig(lr=1e-3), 10**6) == 1e-3


def test_nan_loss_stops_with_a_clear_message_and_keeps_the_last_good_checkpoint(
    tiny_plain: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    real = CLASP.loss

    def poisoned(self, frames, n_cond=None, step=0, actions=None):
        loss, logs = real(self, frames, n_cond, step, actions)
        calls["n"] += 1
        if calls["n"] >= 2:
            loss, logs = loss * float("nan"), {**logs, "loss": float("nan")}
        return loss, logs

    monkeypatch.setattr(CLASP, "loss", poisoned)
    out = tmp_path / "nan"
    with pytest.raises(ClaspError, match="loss became nan at step 2"):
        train(
            tiny_plain, out, ModelConfig(**TINY), tcfg(steps=3, checkpoint_every=1), device="cpu", show_progress=False
        )
    assert json.loads((out / "last" / "trainer.json").read_text())["step"] == 1
    load_model(out / "last")


def test_data_that_does_not_fit_the_model_is_refused(tiny_plain: Path, tmp_path: Path) -> None:
    with pytest.raises(ClaspError, match="6-frame sequences; the model needs 15"):
        train(tiny_plain, tmp_path / "r", ModelConfig(), tcfg(), device="cpu", show_progress=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_torchrun_ddp_two_processes_on_gloo_and_resume(tiny_plain: Path, tmp_path: Path) -> None:
    script = tmp_path / "ddp.py"
    script.write_text(
        "import sys\n"
        "from pathlib import Path\n"
        "from clasp_cli.model.config import ModelConfig, TrainConfig\n"
        "from clasp_cli.train import train\n"
        f"tiny = {TINY!r}\n"
        "train(Path(sys.argv[1]), Path(sys.argv[2]), ModelConfig(**tiny), TrainConfig(steps=int(sys.argv[3]),"
        " batch_size=2, log_every=1, eval_every=1000, sample_every=1000, checkpoint_every=1), device='cpu',"
        " resume=sys.argv[4] == '1', show_progress=False)\n"
    )
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for steps, resume in [("2", "0"), ("3", "1")]:
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "torch.distributed.run",
                "--nproc-per-node",
                "2",
                "--master-port",
                str(_free_port()),
                str(script),
                str(tiny_plain),
                str(out),
                steps,
                resume,
            ],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert res.returncode == 0, res.stderr[-2000:]
    trainer = json.loads((out / "last" / "trainer.json").read_text())
    assert trainer["world"] == 2 and len(trainer["ranks"]) == 2
    assert trainer["ranks"][0]["sampler"] != trainer["ranks"][1]["sampler"]  # each rank its own shard and RNG
    steps = [json.loads(x)["step"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]  # only rank 0 writes


def test_warm_start_adds_skips_that_change_nothing_at_first(
    tiny_checkpoint: Path, tiny_plain: Path, tmp_path: Path
) -> None:
    from clasp_cli.data.dataset import ReacherDataset
    from clasp_cli.eval.latent import to_tensor
    from clasp_cli.model.checkpoint import build_model, warm_start

    old, doc = load_model(tiny_checkpoint)
    new = build_model(ModelConfig.from_dict({**doc["model"], "skips": True}))
    info = warm_start(new, tiny_checkpoint)
    assert len(info["widened"]) == len(TINY["widths"]) and info["initialised"] == []
    x = to_tensor(ReacherDataset(tiny_plain).split("test").frames[:2, :5])
    with torch.no_grad():
        z = old.posterior_means(x)[:, 1:]
        torch.testing.assert_close(new.eval().generate(x[:, :2], z), old.generate(x[:, :2], z))
    # a run started from it records where it came from
    train(
        tiny_plain,
        tmp_path / "w",
        ModelConfig(**TINY, skips=True),
        TrainConfig(steps=1, batch_size=2),
        show_progress=False,
        init=tiny_checkpoint,
    )
    saved = json.loads((tmp_path / "w" / "last" / "config.json").read_text())
    assert saved["init"]["from"] == str(tiny_checkpoint) and saved["init"]["copied"] > 0
    with pytest.raises(ClaspError, match="no weight of that checkpoint fits"):
        warm_start(torch.nn.Linear(2, 2), tiny_checkpoint)

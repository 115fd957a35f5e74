import datetime
import json
import math
import multiprocessing
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY, one_line_error, run_cli
from safetensors.torch import load_file

from clasp_cli.errors import ClaspError
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import ModelConfig, TrainConfig
from clasp_cli.train import fit_colour_kinds, train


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
    assert json.loads((out / "last" / "config.json").read_text())["step"] == 4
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
    train(None, split, ModelConfig(**TINY), tcfg(), device="cpu", resume=True, show_progress=False, steps_override=4)
    a, b = weights(straight), weights(split)
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    steps = [json.loads(x)["step"] for x in (split / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4]


def test_resume_may_lower_the_learning_rate(tiny_plain: Path, tmp_path: Path) -> None:
    run = tmp_path / "anneal"
    train(tiny_plain, run, ModelConfig(**TINY), tcfg(steps=2), device="cpu", show_progress=False)
    train(None, run, ModelConfig(), tcfg(), resume=True, show_progress=False, lr_override=1e-5, steps_override=3)
    doc = json.loads((run / "last" / "config.json").read_text())
    trainer = json.loads((run / "last" / "trainer.json").read_text())
    assert doc["train"]["lr"] == 1e-5 and trainer["step"] == 3
    assert trainer["optimizer"]["param_groups"][0]["lr"] == 1e-5


def test_learning_rate_drops_once() -> None:
    from clasp_cli.train import lr_at

    cfg = TrainConfig(lr=1e-3, lr_drop_step=10, lr_drop_factor=0.1)
    assert [lr_at(cfg, s) for s in (0, 9, 10, 99)] == [1e-3, 1e-3, pytest.approx(1e-4), pytest.approx(1e-4)]
    assert lr_at(TrainConfig(lr=1e-3, lr_drop_step=0), 10**6) == 1e-3


def test_nan_loss_stops_with_a_clear_message_and_keeps_the_last_good_checkpoint(
    tiny_plain: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    real = CLASP.loss

    def poisoned(self, frames, n_cond=None, actions=None):
        loss, logs = real(self, frames, n_cond, actions)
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


# Children forked from the test's process start with torch and clasp imported: a fresh interpreter
# spent about 3 CPU-s on the imports (the first optimizer's torch._dynamo among them) before its
# first step, most of these tests' time beside another job.
FORK = multiprocessing.get_context("fork")


def _forked(target: Callable[..., None], *args: object) -> multiprocessing.Process:
    """`target(*args)` in a child process forked from this one."""
    proc = FORK.Process(target=target, args=args, daemon=True)
    proc.start()
    return proc


def _ddp_rank(data: Path, out: Path, env: dict[str, str]) -> None:
    """One rank of the DDP test: 2 steps, then the run resumed to 3."""
    os.environ.update(env)
    for steps, resume in ((2, False), (3, True)):
        cfg = TrainConfig(steps=steps, batch_size=2, log_every=1, eval_every=1000, sample_every=1000,
                          checkpoint_every=1)  # fmt: skip
        train(data, out, ModelConfig(**TINY), cfg, device="cpu", resume=resume, show_progress=False,
              steps_override=steps)  # fmt: skip


def test_ddp_two_processes_on_gloo_and_resume(
    tiny_plain: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two ranks that find each other as torchrun's do (RANK, WORLD_SIZE and the rendezvous in the
    environment): rank 1 a process forked from this one, rank 0 this one. Each trains 2 steps, then
    resumes the run from its folder to 3 in the same process."""
    out = tmp_path / "ddp"
    rendezvous = {"WORLD_SIZE": "2", "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(_free_port())}
    rank1 = _forked(_ddp_rank, tiny_plain, out, {**rendezvous, "RANK": "1", "LOCAL_RANK": "1"})
    for k, v in {**rendezvous, "RANK": "0", "LOCAL_RANK": "0"}.items():
        monkeypatch.setenv(k, v)
    try:
        # train() joins a group already made; made here, with a timeout, so that a rank 1 that
        # fails ends the test instead of leaving this one waiting
        torch.distributed.init_process_group("gloo", timeout=datetime.timedelta(seconds=120))
        _ddp_rank(tiny_plain, out, {})
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
        rank1.join(timeout=300)
    assert rank1.exitcode == 0, "rank 1 failed: its traceback is in the captured stderr"
    trainer = json.loads((out / "last" / "trainer.json").read_text())
    assert trainer["world"] == 2 and len(trainer["ranks"]) == 2
    assert trainer["ranks"][0]["sampler"] != trainer["ranks"][1]["sampler"]  # each rank its own shard and RNG
    steps = [json.loads(x)["step"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]  # only rank 0 writes


def test_a_new_run_holds_a_checkpoint_from_its_first_moment(tiny_plain: Path, tmp_path: Path) -> None:
    out = tmp_path / "zero"
    train(tiny_plain, out, ModelConfig(**TINY), tcfg(steps=1, checkpoint_every=1000), show_progress=False)
    assert json.loads((out / "last" / "trainer.json").read_text())["step"] == 1


def test_resume_refuses_a_target_it_has_passed(tiny_plain: Path, tmp_path: Path) -> None:
    run = tmp_path / "done"
    train(tiny_plain, run, ModelConfig(**TINY), tcfg(steps=4), show_progress=False)
    for target in (2, 4):
        with pytest.raises(ClaspError, match="is at step 4 already; pass --steps greater than 4"):
            train(None, run, ModelConfig(), tcfg(), resume=True, show_progress=False, steps_override=target)


def test_resume_keeps_a_map_it_did_not_write_and_it_is_told_stale(
    tiny_plain: Path, tmp_path: Path, one_thread: None
) -> None:
    from clasp_cli.commands.fit_map import fit_map_files
    from clasp_cli.model.maps import MapFit
    from clasp_cli.model.store import load_predictor

    run = tmp_path / "mapped"
    train(tiny_plain, run, ModelConfig(**TINY), tcfg(steps=2), show_progress=False)
    fit_map_files(str(run / "last"), tiny_plain, 4, None, 2, MapFit(steps=5), "cpu")
    (run / "last" / "my-notes.txt").write_text("mine")
    assert load_predictor(run / "last", "cpu")[3]["notes"] == []
    before = (run / "last" / "map.safetensors").read_bytes()
    train(None, run, ModelConfig(), tcfg(), resume=True, show_progress=False, steps_override=4)
    assert (run / "last" / "map.safetensors").read_bytes() == before
    assert (run / "last" / "my-notes.txt").read_text() == "mine"
    notes = load_predictor(run / "last", "cpu")[3]["notes"]
    assert len(notes) == 1 and "of step 2; the model is at step 4" in notes[0]
    assert f"clasp fit-map --checkpoint {run / 'last'} --data {tiny_plain.resolve()} --labeled 4" in notes[0]


def test_a_swap_cut_between_its_renames_is_recovered(tiny_plain: Path, tmp_path: Path) -> None:
    run = tmp_path / "cut"
    train(tiny_plain, run, ModelConfig(**TINY), tcfg(steps=2), show_progress=False)
    (run / "last").rename(run / ".last.old999")  # a kill -9 after the first rename of a swap
    (run / ".last.tmp999").mkdir()  # and the half-written new version beside it
    train(None, run, ModelConfig(), tcfg(), resume=True, show_progress=False, steps_override=3)
    assert json.loads((run / "last" / "trainer.json").read_text())["step"] == 3
    assert sorted(p.name for p in run.iterdir() if p.name.startswith(".")) == [".last.tmp999"]


def _train_until_killed(data: Path, out: Path, resume: bool) -> None:
    """A long run with a checkpoint every step, started or resumed, for a test to kill (one thread,
    as forked from conftest's)."""
    cfg = tcfg(steps=100_000, checkpoint_every=1)
    train(None if resume else data, out, ModelConfig(**TINY), cfg, device="cpu", resume=resume,
          show_progress=False, steps_override=100_000 if resume else None)  # fmt: skip


def _wait_for_steps(out: Path, n: int, proc: multiprocessing.Process) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.is_alive():
        log = out / "metrics.jsonl"
        if log.is_file() and len(log.read_text().splitlines()) >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"training did not reach step {n} (exit code {proc.exitcode}; its stderr is captured)")


def _interrupt(data: Path, out: Path, sig: signal.Signals) -> int:
    """Train here, in the main thread, with no scheduled checkpoint after step 0, and send this
    process `sig` once step 3 is logged: the step training says it saved."""
    from clasp_cli.errors import Interrupted

    def watch() -> None:
        log = out / "metrics.jsonl"
        while not (log.is_file() and len(log.read_text().splitlines()) >= 3):
            time.sleep(0.005)
        os.kill(os.getpid(), sig)

    threading.Thread(target=watch, daemon=True).start()
    cfg = tcfg(steps=100_000, lr=1e-3, checkpoint_every=1000)
    with pytest.raises(Interrupted) as stop:
        train(data, out, ModelConfig(**TINY), cfg, device="cpu", show_progress=False)
    assert stop.value.signum == sig
    assert json.loads((out / "last" / "trainer.json").read_text())["step"] == stop.value.step >= 3
    return stop.value.step


@pytest.fixture
def ctrl_c_on() -> Iterator[None]:
    """SIGINT as an interactive shell gives it, however the suite was started (a job started with
    `&` or under nohup ignores it, and training then leaves it ignored)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def test_ctrl_c_saves_the_step_reached_and_resume_is_exact(
    tiny_plain: Path, tmp_path: Path, one_thread: None, ctrl_c_on: None
) -> None:
    cut, straight = tmp_path / "cut", tmp_path / "straight"
    target = _interrupt(tiny_plain, cut, signal.SIGINT) + 2
    cfg = tcfg(steps=target, lr=1e-3, checkpoint_every=1000)
    train(None, cut, ModelConfig(), cfg, device="cpu", resume=True, show_progress=False, steps_override=target)
    train(tiny_plain, straight, ModelConfig(**TINY), cfg, device="cpu", show_progress=False)
    a, b = weights(straight), weights(cut)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    steps = [json.loads(x)["step"] for x in (cut / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, target + 1))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is given back


def test_a_signal_ignored_when_training_starts_stays_ignored() -> None:
    from clasp_cli.signals import StopSignals

    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopSignals() as stop:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # nohup's and `&`'s choice kept
            assert signal.getsignal(signal.SIGTERM) == stop._handle
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


def test_sigterm_saves_the_step_reached(tiny_plain: Path, tmp_path: Path) -> None:
    _interrupt(tiny_plain, tmp_path / "term", signal.SIGTERM)


def test_the_command_line_says_where_it_saved_and_how_to_continue(tiny_plain: Path, tmp_path: Path) -> None:
    from clasp_cli.errors import Interrupted

    def stopped(*args: object, **kwargs: object) -> dict:
        raise Interrupted(signal.SIGINT, 7, tmp_path / "run" / "last")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("clasp_cli.train.train", stopped)
        res = run_cli("train", "--data", tiny_plain, "--out", tmp_path / "run")
    assert res.exit_code == 130
    assert (
        f"step 7 saved to {tmp_path / 'run' / 'last'}; continue with `clasp train --out {tmp_path / 'run'} --resume`"
        in res.stderr
    )


def test_kill_9_at_any_moment_leaves_a_checkpoint_resume_reads(tiny_plain: Path, tmp_path: Path) -> None:
    from clasp_cli.files import recover_folder

    out = tmp_path / "killed"
    for lines in (2, 5):  # killed twice, wherever it happens to be (a swap every step)
        proc = _forked(_train_until_killed, tiny_plain, out, out.exists())
        _wait_for_steps(out, lines, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(timeout=60)
        recover_folder(out / "last")  # what resume does first
        load_model(out / "last")
    step = json.loads((out / "last" / "trainer.json").read_text())["step"]
    train(None, out, ModelConfig(), tcfg(), resume=True, show_progress=False, steps_override=step + 2)
    assert json.loads((out / "last" / "trainer.json").read_text())["step"] == step + 2


def test_precision_is_resolved_recorded_and_auto_takes_bf16_only_with_a_fast_path(
    tiny_plain: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from clasp_cli import device

    cpu = torch.device("cpu")
    for amx, avx512_bf16, want in ((False, False, "fp32"), (True, False, "bf16"), (False, True, "bf16")):
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda v=amx: v, raising=False)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda v=avx512_bf16: v, raising=False)
        assert device.resolve_precision("auto", cpu) == want
    assert device.resolve_precision("fp32", cpu) == "fp32"
    with pytest.raises(ClaspError, match="unknown precision"):
        device.resolve_precision("fp16", cpu)
    train(tiny_plain, tmp_path / "bf16", ModelConfig(**TINY), tcfg(precision="auto"), device="cpu", show_progress=False)
    doc = json.loads((tmp_path / "bf16" / "last" / "config.json").read_text())
    assert doc["train"]["precision"] == "bf16"  # what auto resolved to (the fast path faked above)
    assert "training in bf16 autocast" in capsys.readouterr().err  # and said so
    lines = [json.loads(line) for line in (tmp_path / "bf16" / "metrics.jsonl").read_text().splitlines()]
    assert all(math.isfinite(r["loss"]) for r in lines)
    one_line_error(
        run_cli("train", "--data", tiny_plain, "--out", tmp_path / "bad", "--precision", "fp8"),
        "'fp8' is not one of 'auto', 'fp32', 'bf16'",
    )


def test_a_step_the_compiler_cannot_build_trains_eagerly(
    tiny_plain: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    def broken(*_a, **_k):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setattr(torch, "compile", lambda net: broken)
    train(tiny_plain, tmp_path / "run", ModelConfig(**TINY), tcfg(compile=True), device="cpu", show_progress=False)
    assert json.loads((tmp_path / "run" / "last" / "config.json").read_text())["step"] == 4
    assert "torch.compile failed (RuntimeError); training eagerly" in capsys.readouterr().err


def test_a_resumed_run_keeps_its_thread_count(tiny_plain: Path, tmp_path: Path) -> None:
    """The thread count is the run's (config.json), not the resuming command's default."""
    before = torch.get_num_threads()
    try:
        train(
            tiny_plain, tmp_path / "r", ModelConfig(**TINY), tcfg(steps=1, threads=1), device="cpu", show_progress=False
        )
        torch.set_num_threads(2)
        train(None, tmp_path / "r", ModelConfig(), tcfg(steps=2), device="cpu", resume=True, show_progress=False,
              steps_override=2)  # fmt: skip
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_a_semi_supervised_batch_holds_labeled_sequences_and_hides_the_others(tiny_plain: Path) -> None:
    import numpy as np

    from clasp_cli.data.dataset import ReacherDataset
    from clasp_cli.data.sampler import BatchSampler

    split = ReacherDataset(tiny_plain).split("train")  # 6 sequences: the first 2 keep their labels
    sampler = BatchSampler(split, 4, 4, seed=0, known=2)
    for _ in range(20):
        _, actions = sampler.next()
        labeled = np.isfinite(actions).all(1)
        assert labeled.sum() >= 1  # a quarter of the batch comes from the labeled sequences
    assert np.isfinite(split.actions[:]).all()  # the split's own labels are untouched
    with pytest.raises(ClaspError, match="too few sequences"):
        BatchSampler(split, 4, 4, seed=0, known=1 + len(split) - 3)


def test_a_semi_supervised_run_trains_its_label_term_and_is_not_called_clasp(tiny_plain: Path, tmp_path: Path) -> None:
    from clasp_cli.eval.tables import model_row
    from clasp_cli.model.config import SEMI_SUPERVISED_WEIGHT, build_config

    mcfg, tcfg_ = build_config("cpu", "clasp", labeled_in_training=2, steps=2, batch_size=4, eval_every=1000,
                               sample_every=1000, log_every=1, **{k: v for k, v in TINY.items()})  # fmt: skip
    assert mcfg.label_weight == SEMI_SUPERVISED_WEIGHT > 0 and mcfg.semi_supervised
    out = tmp_path / "semi"
    train(tiny_plain, out, mcfg, tcfg_, show_progress=False)
    log = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert all(math.isfinite(r["label"]) and r["label"] > 0 for r in log)
    model, _ = load_model(out / "last")
    assert model_row("semi", model.cfg, 2, str(out))["kind"] == "semi-supervised clasp"
    with pytest.raises(ClaspError, match="--labeled-in-training N applies to --model clasp or baseline"):
        sup, tsup = build_config("cpu", "supervised", labeled_in_training=2, steps=1, **TINY)
        train(tiny_plain, tmp_path / "sup", sup, tsup, show_progress=False)


def test_colour_kinds_of_a_still_video_are_refused_with_the_way_out() -> None:
    """Nothing changes, so there is no colour of what moves to fit: one line says how to train anyway."""

    class Still:
        frames = np.full((3, 20, 16, 16, 3), 128, np.uint8)

        def __len__(self) -> int:
            return 3

    with pytest.raises(ClaspError, match=r"fewer than the 4 kinds \(--colour-kinds 0 reads no colours\)"):
        fit_colour_kinds(Still(), 4)

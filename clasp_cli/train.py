"""One training loop for every model: single process, or DistributedDataParallel under torchrun.

A run folder holds `last/` (the newest checkpoint, with optimizer state for --resume),
`metrics.jsonl` (one JSON object per logged step), and `samples/` (GIFs of posterior
reconstructions and prior samples).
"""

from __future__ import annotations

import json
import math
import os
import random
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from clasp_cli.data.dataset import Dataset, DataSplit, open_dataset
from clasp_cli.data.generate import VARIANTS
from clasp_cli.data.sampler import BatchSampler
from clasp_cli.device import autocast, fast_bf16, resolve_device, resolve_precision
from clasp_cli.errors import ClaspError, Interrupted, checked_numbers
from clasp_cli.eval.training import evaluate, write_samples
from clasp_cli.files import check_unprotected, check_writable, recover_folder
from clasp_cli.model.checkpoint import (
    build_model,
    load_trainer_state,
    load_weights,
    read_config,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import ModelConfig, TrainConfig
from clasp_cli.model.data_defaults import data_defaults
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.motion import colour_kinds, kinds_by_motion
from clasp_cli.model.tensors import to_tensor
from clasp_cli.progress import progress_bar
from clasp_cli.signals import StopSignals


def action_units(ds: Dataset, cfg: ModelConfig, limit: int) -> tuple[dict, dict]:
    """A labeled model's action size and scale (model fields) and range (what the data description
    records, for planning), from the labels of the data it trains on."""
    if cfg.forward_inverse and ds.variant not in VARIANTS:  # not the reacher
        raise ClaspError(
            f"--model {cfg.kind} trains on the reacher's angle labels; on this data train clasp, baseline or supervised"
        )
    try:
        return ds.label_units(limit)
    except ClaspError as e:
        raise ClaspError(f"--model {cfg.kind}: {e}") from None


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def lr_at(cfg: TrainConfig, step: int) -> float:
    """The learning rate of a step: constant, then dropped once (an anneal that CPU budgets afford)."""
    return cfg.lr * (cfg.lr_drop_factor if cfg.lr_drop_step and step >= cfg.lr_drop_step else 1.0)


def _gather(obj: dict, world: int) -> list[dict]:
    """The same object from every rank (a list of one without torchrun)."""
    if world == 1:
        return [obj]
    out: list = [None] * world
    dist.all_gather_object(out, obj)
    return out


def check_data(ds: Dataset, cfg: ModelConfig) -> None:
    """The dataset must match the model's image size and be long enough."""
    if ds.image_size != cfg.image_size:
        raise ClaspError(f"dataset {ds.root} has {ds.image_size}px frames; the model preset expects {cfg.image_size}px")
    if ds.seq_len < cfg.seq_len:
        raise ClaspError(f"dataset {ds.root} has {ds.seq_len}-frame sequences; the model needs {cfg.seq_len}")


def check_run_folder(out: Path, resume: bool) -> None:
    """A run folder to start (not holding a run) or to resume (holding one), in a folder that takes
    new files; a checkpoint swap cut by a kill is undone first."""
    out, last = Path(out), Path(out) / "last"
    recover_folder(last)  # a kill between the two renames of a checkpoint swap
    if resume and not last.is_dir():
        raise ClaspError(f"--resume: {out} has no checkpoint to resume from")
    if not resume and last.exists():
        raise ClaspError(f"{out} already holds a run (pass --resume to continue it)")
    check_unprotected(out, "--out")
    existing = next((p for p in [out, *out.parents] if p.exists()), Path("."))
    check_writable(existing, f"the run folder {out}")


def _resumed_config(
    last: Path, steps_override: int | None, lr_override: float | None
) -> tuple[ModelConfig, TrainConfig, dict]:
    """A resumed run's model and training configuration, and its data description: the saved
    ones, with only the step target and, when asked for, the learning rate (to anneal a run in
    stages) changed."""
    doc = read_config(last)
    try:
        model_cfg = ModelConfig.from_dict(doc["model"])
    except (ValueError, TypeError) as e:
        raise ClaspError(f"{last} has a model config this clasp cannot build ({e})") from None
    changed = {"steps": steps_override, "lr": lr_override}
    try:
        train_cfg = TrainConfig(**{**doc["train"], **{k: v for k, v in changed.items() if v is not None}})
    except TypeError as e:
        raise ClaspError(f"{last}/config.json: its training configuration is not one this clasp reads ({e})") from None
    numbers = [v for v in train_cfg.to_dict().values() if not isinstance(v, (bool, str))]
    checked_numbers(numbers, f"{last}/config.json: the training configuration", 0)
    return model_cfg, train_cfg, doc["data"]


def _new_model_config(model_cfg: ModelConfig, ds: Dataset, labeled: int, given: dict) -> tuple[ModelConfig, dict]:
    """A new run's model configuration for its data (`given`: the fields data_defaults picks, as the
    user set them, None where not), with a labeled model's action units, and the labels' range
    where it has one."""
    picked = data_defaults(model_cfg, ds.variant)
    chosen = {k: v if given.get(k) is None else given[k] for k, v in picked.items()}
    if given.get("kind_weights") is None:  # a default that needs kinds, where the user chose none
        chosen["kind_weights"] = chosen["kind_weights"] and chosen["colour_kinds"] > 0
    model_cfg = replace(model_cfg, **chosen)
    try:
        model_cfg.check()
    except ValueError as e:
        raise ClaspError(str(e)) from None
    if model_cfg.colour_kinds:
        model_cfg = replace(model_cfg, kind_colours=fit_colour_kinds(ds.split("train"), model_cfg.colour_kinds))
    if not (model_cfg.labeled or model_cfg.semi_supervised):
        return model_cfg, {}
    units, action_range = action_units(ds, model_cfg, labeled)
    return replace(model_cfg, **units), action_range


# Clips of the training split whose changed pixels the colour kinds are fitted on, evenly spaced.
KIND_CLIPS = 200


def fit_colour_kinds(split: DataSplit, k: int) -> tuple[int, ...]:
    """The colours (RGB 0..255, three a kind) of k kinds of what moves in the training clips
    (motion.colour_kinds), the most moving first (motion.kinds_by_motion), for ModelConfig.kind_colours."""
    picked = np.unique(np.linspace(0, len(split) - 1, min(KIND_CLIPS, len(split))).round().astype(int))
    frames = to_tensor(np.stack([split.frames[i] for i in picked]))
    try:
        centres = colour_kinds(frames, k)
        centres = centres[kinds_by_motion(frames, centres)]
    except ValueError as e:
        raise ClaspError(f"--colour-kinds {k}: {e} (--colour-kinds 0 reads no colours)") from None
    return tuple(int(c) for c in (centres * 255).round().clamp(0, 255).flatten().tolist())


def _checked_precision(train_cfg: TrainConfig, dev: torch.device) -> TrainConfig:
    precision = resolve_precision(train_cfg.precision, dev)
    if precision == "bf16" and dev.type == "cpu" and not fast_bf16():
        print("clasp: --precision bf16 on a CPU without AMX or AVX-512-BF16: slower than fp32", file=sys.stderr)
    elif precision == "bf16" and train_cfg.precision == "auto":
        # Said, because a run trained so differs in its last bits from one trained elsewhere in fp32.
        print(f"clasp: note: training in bf16 autocast (a fast bf16 path on this {dev.type}; --precision fp32 to turn it off)", file=sys.stderr)  # fmt: skip
    return replace(train_cfg, precision=precision)


def _restore(
    last: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, sampler: BatchSampler, target: int, world: int
) -> int:
    """Weights, optimizer, this rank's sampler and RNGs as saved; the step reached."""
    rank = _dist_info()[0]
    load_weights(model, last)
    trainer = load_trainer_state(last, opt)
    out = last.parent
    if trainer["world"] != world:
        raise ClaspError(f"{out} was trained on {trainer['world']} processes; resume it on as many, not {world}")
    if target <= trainer["step"]:
        raise ClaspError(
            f"{out} is at step {trainer['step']} already; pass --steps greater than {trainer['step']} to continue it"
        )
    sampler.rng.bit_generator.state = trainer["ranks"][rank]["sampler"]
    set_rng_state(trainer["ranks"][rank]["rng"])
    return trainer["step"]


class _Step:
    """One optimisation step; under torch.compile, falling back to eager once (and saying so)
    where the compiler cannot build the step."""

    def __init__(self, net: torch.nn.Module, model: CLASP | ForwardInverse, opt: torch.optim.Optimizer,
                 cfg: TrainConfig, dev: torch.device, last: Path) -> None:  # fmt: skip
        self.net, self.model, self.opt, self.cfg, self.dev, self.last = net, model, opt, cfg, dev, last
        self.fn = torch.compile(net) if cfg.compile else net

    def _loss(self, *args: object) -> tuple[torch.Tensor, dict]:
        if self.fn is self.net:
            return self.net(*args)
        try:
            return self.fn(*args)
        except Exception as e:  # noqa: BLE001 - a compiler that cannot build the step: run it eagerly
            print(f"clasp: torch.compile failed ({type(e).__name__}); training eagerly", file=sys.stderr)
            self.fn = self.net
            return self.net(*args)

    def __call__(self, frames: np.ndarray, actions: np.ndarray, step: int) -> dict:
        """The step's logged numbers, after the update; a loss that is not finite stops the run."""
        cfg = self.model.cfg
        self.model.train()
        batch, u = to_tensor(frames, self.dev), torch.from_numpy(actions).to(self.dev)
        # forward is the loss, so DDP's hooks run; only the labeled baselines and a semi-supervised model see actions.
        n_cond = random.randint(1, cfg.n_cond) if cfg.random_cond else cfg.n_cond
        if cfg.beta_warmup:
            self.model.beta_scale.fill_(min(1.0, step / cfg.beta_warmup))
        with autocast(self.cfg.precision, self.dev):
            loss, logs = self._loss(batch, u if cfg.labeled or cfg.semi_supervised else None, n_cond)
        logs = {k: float(v) for k, v in logs.items()}
        if not math.isfinite(logs["loss"]):
            raise ClaspError(f"loss became {logs['loss']} at step {step + 1}; the last good checkpoint is {self.last}")
        for group in self.opt.param_groups:
            group["lr"] = lr_at(self.cfg, step)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.opt.step()
        return logs


class _Records:
    """metrics.jsonl, the evaluations and the sample GIFs, each on its schedule, with the run's
    speed and the share of it spent fetching data."""

    def __init__(self, out: Path, model: CLASP | ForwardInverse, test: DataSplit,
                 cfg: TrainConfig) -> None:  # fmt: skip
        self.out, self.model, self.test, self.cfg = out, model, test, cfg
        self.t_start, self.data_s, self.steps = time.perf_counter(), 0.0, 0

    def speed(self) -> float:
        return self.steps / (time.perf_counter() - self.t_start)

    def write(self, step: int, logs: dict) -> None:
        cfg, record = self.cfg, None
        wall = time.perf_counter() - self.t_start
        if step % cfg.log_every == 0 or step == cfg.steps:
            record = {
                "step": step,
                **{k: round(v, 5) for k, v in logs.items()},
                "steps_per_s": round(self.speed(), 4),
                "data_frac": round(self.data_s / wall, 4),
                "wall_s": round(wall, 1),
            }
        if step % cfg.eval_every == 0 or step == cfg.steps:
            self.model.eval()
            record = {**(record or {"step": step}), **evaluate(self.model, self.test)}
        if record is not None:
            with open(self.out / "metrics.jsonl", "a") as fh:
                fh.write(json.dumps(record) + "\n")
        if (step % cfg.sample_every == 0 or step == cfg.steps) and not self.model.cfg.forward_inverse:
            write_samples(self.model, self.test, self.out / "samples", step)


BAR_FIELDS = (
    "loss {task.fields[loss]:.1f} rec {task.fields[rec]:.1f} KLz {task.fields[kl_z]:.2f} "
    "KLν {task.fields[kl_nu]:.2f} {task.fields[sps]:.2f} step/s"
)


def train(
    data: Path | None,
    out: Path,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    device: str = "auto",
    resume: bool = False,
    show_progress: bool = True,
    preset_name: str = "",
    lr_override: float | None = None,
    dataset: str = "reacher",
    steps_override: int | None = None,
    camera: str | None = None,
    labels: str | None = None,
    given: dict | None = None,
    announce: tuple[str, ...] = (),
) -> dict:
    """Train (or resume) a run; returns the last logged metrics and what the data was (for video
    clasp did not make, its clip cache).

    On resume the saved configuration and data are used (`data` None: the folder the run was
    trained on), with `steps_override` as the new step target and `lr_override`, if given, as the
    learning rate from here on. `given`: the model fields that a new run otherwise takes from its
    data's kind (data_defaults) as the user set
    them; None, or a field missing, where the data's kind chooses.
    `announce`: lines written to stderr once the data and configuration are checked, before training
    starts (where a refusal would have been the only line).
    `camera`, `labels`: what is read of a LeRobot dataset (data/lerobot.py). SIGINT and SIGTERM
    end the step under way, save it and raise Interrupted; `--resume` continues from it exactly.
    """
    rank, world = _dist_info()
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
    dev, out = resolve_device(device), Path(out)
    last = out / "last"
    check_run_folder(out, resume)
    action_range: dict = {}
    if resume:
        model_cfg, train_cfg, saved = _resumed_config(last, steps_override, lr_override)
        action_range = {k: saved[k] for k in ("action_range",) if k in saved}
        if data is None:
            data, dataset = Path(saved["root"]), saved.get("dataset", "reacher")
        camera, labels = saved.get("camera", camera), saved.get("labels", labels)
    if data is None:
        raise ClaspError("give --data DIR: the dataset to train on")
    if train_cfg.threads:  # after the resume merge: a resumed run keeps its thread count
        torch.set_num_threads(train_cfg.threads)
    if train_cfg.labeled and not model_cfg.labeled:
        raise ClaspError(
            "--labeled applies to --model supervised or agrawal; CLASP and the baseline train on unlabeled video"
        )
    if bool(train_cfg.labeled_in_training) != model_cfg.semi_supervised:
        raise ClaspError("--labeled-in-training N applies to --model clasp or baseline, with a --label-weight above 0")
    ds = open_dataset(data, dataset, model_cfg.image_size, camera, labels, show_progress and rank == 0)
    if not resume:
        labels_kept = train_cfg.labeled or train_cfg.labeled_in_training
        model_cfg, action_range = _new_model_config(model_cfg, ds, labels_kept, given or {})
    check_data(ds, model_cfg)
    torch.manual_seed(train_cfg.seed + rank)
    random.seed(train_cfg.seed + rank)
    train_cfg = _checked_precision(train_cfg, dev)
    model = build_model(model_cfg)
    model = model.to(dev, memory_format=torch.channels_last) if train_cfg.channels_last else model.to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=train_cfg.lr, betas=(0.9, 0.999))
    sampler = BatchSampler(
        ds.split("train"), model_cfg.seq_len, train_cfg.batch_size, train_cfg.seed, rank, world, train_cfg.labeled,
        train_cfg.labeled_in_training,
    )  # fmt: skip
    step = _restore(last, model, opt, sampler, train_cfg.steps, world) if resume else 0
    # The test split after the training split: the first error is the training data's.
    test = ds.split("test")
    if len(test) == 0:
        raise ClaspError(f"{data} has no test clips: it needs at least two episodes long enough (one is held out)")
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    train_step = _Step(net, model, opt, train_cfg, dev, last)
    config = {"train": train_cfg.to_dict(), "preset": preset_name, "data": {**ds.describe(), **action_range}}
    is_main = rank == 0
    if is_main:
        for line in announce:
            print(line, file=sys.stderr)

    def save() -> None:
        # Every rank's RNG and sampler state, so that a resumed run continues each shard.
        ranks = _gather({"rng": rng_state(), "sampler": sampler.rng.bit_generator.state}, world)
        if is_main:
            save_checkpoint(last, model, {**config, "step": step}, opt, {"step": step, "world": world, "ranks": ranks})

    if is_main:
        (out / "samples").mkdir(parents=True, exist_ok=True)
    if not resume:
        save()  # step 0: from the first moment on, the run folder holds a checkpoint to resume
    records, logs = _Records(out, model, test, train_cfg), {}
    fields = {"loss": 0.0, "rec": 0.0, "kl_z": 0.0, "kl_nu": 0.0, "sps": 0.0}
    with (
        progress_bar("train", train_cfg.steps, "steps", show_progress and is_main, BAR_FIELDS, **fields) as bar,
        StopSignals() as stop,
    ):
        bar.advance(step)
        while step < train_cfg.steps:
            t_data = time.perf_counter()
            frames, actions = sampler.next()
            records.data_s += time.perf_counter() - t_data
            logs = train_step(frames, actions, step)
            step += 1
            records.steps += 1
            bar.advance(1, loss=logs["loss"], rec=logs["rec"], kl_z=logs["kl_z"], kl_nu=logs.get("kl_nu", 0.0),
                        sps=records.speed())  # fmt: skip
            scheduled = step % train_cfg.checkpoint_every == 0 or step == train_cfg.steps
            if scheduled:
                save()
            if is_main:
                records.write(step, logs)
            signum = stop.agreed(world)
            if signum:
                if not scheduled:
                    save()
                raise Interrupted(signum, step, last)
    if world > 1:
        dist.barrier()
    return {"step": step, **logs, "data": config["data"]}

"""The `clasp` command line: parse, check every number, call the library, print JSON. No maths here."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import wraps
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, Optional

import typer
from typer.core import TyperGroup

from clasp_cli import __version__
from clasp_cli.errors import ClaspError, Interrupted
from clasp_cli.files import STDOUT, check_output, free_name, write_text

if TYPE_CHECKING:  # the CLI imports the rest lazily, per command
    from clasp_cli.plan.cem import CEMConfig


class OneLineErrors(TyperGroup):
    """Click's own refusals (a missing option, a word where a number goes) as one stderr line and
    exit code 2, like clasp's: no usage block, no box."""

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except typer.TyperException as e:  # click's usage errors, as typer vendors them
            ctx = getattr(e, "ctx", None)
            where = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
            message = e.format_message().replace("Value error, ", "")  # pydantic's prefix on a bad choice
            typer.echo(f"clasp: error: {message}{where}", err=True)
            rv = getattr(e, "exit_code", 2)
        except typer.Abort:
            typer.echo("clasp: interrupted", err=True)
            rv = 130
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="clasp",
    cls=OneLineErrors,
    help="Learn what a robot can do from watching it (CLASP, ICLR 2019).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


@dataclass(frozen=True)
class Limit:
    """The range of a numeric option: finite, within [lo, hi] (an open end excludes the bound)."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def check(self, name: str, value: float) -> None:
        low_ok = value > self.lo if self.lo_open else value >= self.lo
        high_ok = value < self.hi if self.hi_open else value <= self.hi
        if not (math.isfinite(value) and low_ok and high_ok):
            lo, hi = ("(" if self.lo_open else "[") + f"{self.lo:g}", f"{self.hi:g}" + (")" if self.hi_open else "]")
            raise ClaspError(f"--{name.replace('_', '-')} must be in {lo}, {hi}, got {value:g}")


# The string choices, as types typer checks (a test holds them to the library's own lists).
GenDatasetChoice = Literal["reacher", "pusht", "dmc", "bair"]
DMCTaskChoice = Literal["reacher-easy", "finger-turn_easy"]
VariantChoice = Literal["plain", "backgrounds", "agents"]
CodecChoice = Literal["av1", "h264"]
TrainDatasetChoice = Literal["reacher", "bair", "lerobot", "videos"]
ModelChoice = Literal["clasp", "baseline", "supervised", "agrawal"]
PresetChoice = Literal["cpu", "paper", "paper-bair"]
ObjectiveChoice = Literal["clasp", "paper"]
OutputChoice = Literal["draw", "move", "carry"]
PrecisionChoice = Literal["auto", "fp32", "bf16"]
SplitChoice = Literal["test", "train"]
ReadingChoice = Literal["mean", "active", "sample"]
WorldChoice = Literal["reacher", "pusht", "dmc"]
PredictDatasetChoice = Literal["reacher", "pusht", "dmc", "bair"]
InitChoice = Literal["posterior", "prior"]
MethodChoice = Literal["edges", "color"]

BIG = 10**9
# Every numeric option of every command, by parameter name (one meaning per name); a test checks
# that none is missing.
LIMITS: dict[str, Limit] = {
    # gen-data
    "train": Limit(1, BIG),
    "test": Limit(1, BIG),
    "seq_len": Limit(2, 10_000),
    "size": Limit(16, 1024),
    "workers": Limit(0, 256),
    "preview": Limit(0, BIG),
    "action_min": Limit(0, 360, hi_open=True),
    "action_max": Limit(0, 360, hi_open=True),
    "supersample": Limit(1, 16),
    "action_repeat": Limit(1, 1000),
    # train
    "labeled": Limit(1, BIG),
    "labeled_in_training": Limit(1, BIG),
    "label_weight": Limit(0, 1e6),
    "steps": Limit(1, BIG),
    "batch_size": Limit(1, 65_536),
    "lr": Limit(0, 1, lo_open=True),
    "lr_drop_step": Limit(1, BIG),
    "beta_z": Limit(0, 1e6),
    "beta_nu": Limit(0, 1e6),
    "beta_warmup": Limit(0, BIG),
    "kl_free": Limit(0, 1e3),
    "comp_len": Limit(2, 1000),
    "comp_frames": Limit(0, 1000),
    "motion_weight": Limit(0, 1e4),
    "adversarial_weight": Limit(0, 1e4),
    "sample_noise": Limit(0, 1),
    "move_kernels": Limit(1, 64),
    "z_dim": Limit(1, 256),
    "colour_kinds": Limit(0, 64),
    "posterior_kinds": Limit(0, 64),
    "threads": Limit(0, 1024),
    "eval_every": Limit(1, BIG),
    "seed": Limit(0, 2**32 - 1),
    # fit-map
    "heldout": Limit(1, BIG),
    "map_steps": Limit(1, 10**7),
    # transplant, predict
    "sequences": Limit(1, BIG),
    "cond": Limit(1, 1000),
    "future": Limit(1, 1000),
    # servo
    "horizon": Limit(1, 1000),
    "start_angle": Limit(0, 360, hi_open=True),
    "episodes": Limit(1, BIG),
    "control_steps": Limit(1, 1000),
    "samples": Limit(1, 100_000),
    "elites": Limit(1, 100_000),
    "iterations": Limit(1, 10_000),
    # eval-angle
    "arm_length": Limit(0, 10_000, lo_open=True),
}


def fail(message: str) -> None:
    """One clear line on stderr, exit code 2."""
    typer.echo(f"clasp: error: {message}", err=True)
    raise typer.Exit(2)


def guarded(fn: Callable) -> Callable:
    """Check every numeric option against LIMITS, then run the command: a ClaspError (bad input)
    becomes one stderr line and exit 2, never a traceback; a training stopped by a signal says
    where it saved and how to continue."""

    @wraps(fn)
    def wrapper(*args: object, **kwargs: object) -> object:
        try:
            for name, value in kwargs.items():
                if isinstance(value, int | float) and not isinstance(value, bool):
                    LIMITS[name].check(name, value)
            return fn(*args, **kwargs)
        except ClaspError as e:
            fail(str(e))
        except Interrupted as e:
            run = Path(e.checkpoint).parent
            typer.echo(
                f"clasp: interrupted: step {e.step} saved to {e.checkpoint}; continue with "
                f"`clasp train --out {run} --resume`",
                err=True,
            )
            raise typer.Exit(128 + e.signum) from None
        except KeyboardInterrupt:
            typer.echo("clasp: interrupted", err=True)
            raise typer.Exit(130) from None

    return wrapper


def emit_json(obj: dict, path: Optional[Path]) -> None:
    """Write JSON to `path` atomically, or to stdout; its notes also go to stderr, one per line."""
    for note in obj.get("notes", []):
        typer.echo(f"clasp: note: {note}", err=True)
    write_text(path if path is not None else Path(STDOUT), json.dumps(obj, indent=2) + "\n")


def emit_table(result: dict, path: Optional[Path]) -> None:
    """An evaluation: its JSON, and its markdown table (on stderr when the JSON takes stdout)."""
    emit_json(result, path)
    typer.echo(result["markdown"], err=path is None)


def check_outputs(force: bool, inputs: tuple[Optional[Path], ...] = (), **named: Optional[Path]) -> None:
    """Every output path a command was given, checked before any work (clasp_cli.files.check_output);
    the keywords name the options (json_out: --json)."""
    for name, path in named.items():
        if path is not None:
            flag = "--json" if name == "json_out" else f"--{name.replace('_', '-')}"
            check_output(path, flag, inputs, force)


def default_output(given: Optional[Path], default: str) -> Path:
    """The output file: the one given, else `default`, or its next free name (said on stderr)."""
    if given is not None:
        return given
    path = free_name(Path(default))
    if path.name != default:
        typer.echo(f"clasp: note: {default} exists: writing {path} (--out names the file)", err=True)
    return path


def refuse_unused(ctx: typer.Context, mode: str, applies: set[str]) -> None:
    """Options given on the command line that `mode` has no use for: refused, by name, in one line
    (an option silently ignored reads as one obeyed)."""
    names = {p.name: (p.opts[0] if p.opts and p.opts[0].startswith("-") else (p.metavar or p.name.upper()))
             for p in ctx.command.params}  # fmt: skip
    given = [n for n in ctx.params if n not in applies and ctx.get_parameter_source(n).name == "COMMANDLINE"]
    if given:
        listed = ", ".join(names[n] for n in given)
        raise ClaspError(f"{listed} does not apply to {mode}")


COMMON = {"checkpoint", "device", "json_out", "force"}


def one(checkpoints: Optional[list[str]]) -> Optional[str]:
    """The one --checkpoint a command on files takes (several are for the evaluation modes)."""
    if checkpoints and len(checkpoints) > 1:
        raise ClaspError("one --checkpoint only: several are for the evaluation modes (--data, --episodes)")
    return checkpoints[0] if checkpoints else None


def _version(value: bool) -> None:
    if value:
        typer.echo(f"clasp {__version__}")
        raise typer.Exit()


# Options shared by several commands: one name, one type, one meaning.
JsonOut = Annotated[
    Optional[Path],
    typer.Option("--json", metavar="FILE", help="Write the JSON here instead of stdout ('-': stdout)."),
]
Device = Annotated[str, typer.Option(metavar="auto|cpu|cuda", help="Torch device (auto: CUDA when present).")]
Force = Annotated[
    bool, typer.Option("--force", help="Replace output files that exist (never inputs or packaged files).")
]
Seed = Annotated[int, typer.Option(metavar="N", help="Random seed.")]
Task = Annotated[
    DMCTaskChoice,
    typer.Option(
        metavar="reacher-easy|finger-turn_easy",
        help="dmc: the suite's task (servo: the packaged checkpoints of that task plan in it).",
    ),
]
Checkpoints = Annotated[
    Optional[list[str]],
    typer.Option(
        "--checkpoint",
        metavar="CKPT",
        help="Checkpoint folder or packaged name (default reacher-clasp); repeat it for several rows in evaluations.",
    ),
]


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """Learn what a robot can do from watching it (CLASP, ICLR 2019)."""


@app.command("gen-data")
@guarded
def gen_data(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(metavar="DIR", help="Dataset folder to write.")],
    dataset: Annotated[
        GenDatasetChoice,
        typer.Option(
            metavar="reacher|pusht|dmc|bair",
            help="reacher (pybullet); pusht (gym-pusht's PushT) and dmc (DeepMind Control), written as "
            "LeRobot v3.0 datasets (pip install '.[pusht]' / '.[dmc]'); bair: small synthetic files in BAIR's format.",
        ),
    ] = "reacher",
    task: Task = "reacher-easy",
    action_repeat: Annotated[
        Optional[int],
        typer.Option(
            metavar="K",
            help="dmc: control steps (20 ms) each frame holds its action for (default: the task's; reacher-easy 5, "
            "10 fps; finger-turn_easy 2, 25 fps).",
        ),
    ] = None,
    variant: Annotated[
        VariantChoice, typer.Option(metavar="plain|backgrounds|agents", help="The reacher's variant.")
    ] = "plain",
    train: Annotated[
        Optional[int],
        typer.Option(
            "--train", metavar="N", help="Training sequences (reacher 10,000; pusht 180 episodes; dmc 500; bair 512)."
        ),
    ] = None,
    test: Annotated[
        Optional[int],
        typer.Option(
            "--test", metavar="N", help="Test sequences (reacher 1,000; pusht 20 episodes; dmc 100; bair 64)."
        ),
    ] = None,
    seq_len: Annotated[
        Optional[int], typer.Option(metavar="N", help="Frames per sequence or episode (reacher 20; pusht, dmc 100).")
    ] = None,
    size: Annotated[
        Optional[int], typer.Option(metavar="PX", help="Image size, square (reacher, dmc 64; pusht 96).")
    ] = None,
    seed: Annotated[int, typer.Option(metavar="N", help="The same seed gives the same dataset.")] = 0,
    workers: Annotated[int, typer.Option(metavar="N", help="Parallel render processes (0: one per core).")] = 0,
    preview: Annotated[
        int, typer.Option(metavar="K", help="Also write the first K test sequences (pusht: episodes) to OUT/preview/.")
    ] = 0,
    action_min: Annotated[float, typer.Option(metavar="DEG", help="Reacher: smallest CCW rotation per frame.")] = 0.0,
    action_max: Annotated[float, typer.Option(metavar="DEG", help="Reacher: largest CCW rotation per frame.")] = 40.0,
    backgrounds: Annotated[
        str,
        typer.Option(metavar="SOURCE", help="backgrounds variant: procedural, a folder of images, or cifar10:PATH."),
    ] = "procedural",
    supersample: Annotated[int, typer.Option(metavar="K", help="Reacher: render at K× the size and area-average.")] = 3,
    codec: Annotated[
        CodecChoice, typer.Option(metavar="av1|h264", help="pusht, dmc: the MP4s' codec (LeRobot's default AV1).")
    ] = "av1",
    overwrite: Annotated[
        bool, typer.Option("--force", "--overwrite", help="Replace a dataset that gen-data wrote in --out.")
    ] = False,
    json_out: JsonOut = None,
) -> None:
    """Make a dataset: the reacher in pybullet (frames, actions, angles, manifest), PushT or DeepMind
    Control episodes as LeRobot datasets, or BAIR-format test files."""
    from clasp_cli.data.generate import GenConfig, generate, generate_bair_synthetic

    check_outputs(overwrite, (), json_out=json_out)
    if dataset != "dmc":
        refuse_unused(ctx, f"gen-data --dataset {dataset}", set(ctx.params) - {"task", "action_repeat"})

    if dataset == "bair":
        emit_json(generate_bair_synthetic(out, train or 512, test or 64, seed, overwrite), json_out)
        return
    if dataset == "pusht":
        from clasp_cli.data.pusht import generate_pusht

        made = generate_pusht(out, train or 180, test or 20, seq_len or 100, size or 96, seed, workers, preview,
                              overwrite, codec)  # fmt: skip
        emit_json(made, json_out)
        return
    if dataset == "dmc":
        from clasp_cli.data.dmc import generate_dmc

        made = generate_dmc(out, task, train or 500, test or 100, seq_len or 100, size or 64, action_repeat, seed,
                            workers, preview, overwrite, codec)  # fmt: skip
        emit_json(made, json_out)
        return
    if dataset != "reacher":
        raise ClaspError(f"unknown dataset {dataset!r}: choose reacher, pusht, dmc or bair")
    cfg = GenConfig(variant, train or 10000, test or 1000, seq_len or 20, size or 64, seed, action_min, action_max,
                    supersample, backgrounds)  # fmt: skip
    result = generate(cfg, out, workers=workers, preview=preview, overwrite=overwrite)
    manifest = result.pop("manifest")
    result.update(variant=manifest["variant"], counts=manifest["counts"], sha256=manifest["checksums"]["sha256"])
    emit_json(result, json_out)


@app.command("train")
@guarded
def train_cmd(
    data: Annotated[
        Optional[Path],
        typer.Option(
            metavar="DIR",
            help="The data (what it holds: --dataset). Default: the reacher dataset in $CLASP_HOME "
            "(~/.cache/clasp), rendered on first use; with --resume, the run's own.",
        ),
    ] = None,
    out: Annotated[
        Optional[Path], typer.Option(metavar="RUN", help="Run folder. Default: a new runs/DATASET-MODEL here.")
    ] = None,
    dataset: Annotated[
        TrainDatasetChoice,
        typer.Option(
            metavar="reacher|bair|lerobot|videos",
            help="What --data holds: gen-data's reacher, BAIR's TFRecords, a local LeRobot dataset (v2.x, "
            "v3.0), or a folder of videos / frame folders (one episode each).",
        ),
    ] = "reacher",
    camera: Annotated[
        Optional[str], typer.Option(metavar="KEY", help="LeRobot: the video feature (default: the only one).")
    ] = None,
    labels: Annotated[
        Optional[str],
        typer.Option(
            metavar="SPEC",
            help="LeRobot: the labels fit-map grounds, 'action' or 'delta:observation.state[0:2]' "
            "(default: action where it is a move, else the state's change).",
        ),
    ] = None,
    model: Annotated[
        ModelChoice,
        typer.Option(
            metavar="clasp|baseline|supervised|agrawal",
            help="clasp, its baseline without composition, or a labeled baseline (Oh et al.; Agrawal et al.).",
        ),
    ] = "clasp",
    labeled: Annotated[
        Optional[int], typer.Option(metavar="N", help="Labeled baselines: train on the first N sequences only.")
    ] = None,
    labeled_in_training: Annotated[
        Optional[int],
        typer.Option(
            metavar="N",
            help="Semi-supervised (clasp or baseline; never called CLASP in a table): the first N training "
            "sequences (of LeRobot data or videos: 20-frame clips, in episode order) keep their labels, and "
            "c·‖MLP(z) − u‖² is added on them.",
        ),
    ] = None,
    label_weight: Annotated[
        Optional[float], typer.Option(metavar="C", help="Semi-supervised: c (default 100 with --labeled-in-training).")
    ] = None,
    preset: Annotated[
        PresetChoice,
        typer.Option(metavar="cpu|paper|paper-bair", help="Sizes and schedule: cpu (2 cores, ~16 min) or GPU."),
    ] = "cpu",
    objective: Annotated[
        ObjectiveChoice,
        typer.Option(metavar="clasp|paper", help="clasp (shipped) or the paper's weights (docs/experiments.md)."),
    ] = "clasp",
    steps: Annotated[Optional[int], typer.Option(metavar="N", help="Training steps (default: the preset's).")] = None,
    batch_size: Annotated[Optional[int], typer.Option(metavar="N", help="Batch size (default: the preset's).")] = None,
    lr: Annotated[
        Optional[float], typer.Option(metavar="LR", help="Adam learning rate (default: the preset's).")
    ] = None,
    lr_drop_step: Annotated[
        Optional[int],
        typer.Option(metavar="N", help="Step from which the learning rate is 0.2× (default: the preset's)."),
    ] = None,
    beta_z: Annotated[
        Optional[float], typer.Option(metavar="B", help="KL weight on z (default: the objective's).")
    ] = None,
    beta_nu: Annotated[Optional[float], typer.Option(metavar="B", help="KL weight on the composed latent ν.")] = None,
    beta_warmup: Annotated[
        Optional[int],
        typer.Option(
            metavar="N",
            help="Steps over which the KL weight on z and z's sampling noise rise from 0 (default: 600 "
            "for video clasp did not draw, else 0).",
        ),
    ] = None,
    kl_free: Annotated[
        Optional[float],
        typer.Option(
            metavar="NATS",
            help="Nats of KL on z a transition that cost nothing, so that z is not pushed to the prior "
            "before the decoder uses it, and has room for the move and what it pushes (default: 12 for "
            "video clasp did not draw, else 0).",
        ),
    ] = None,
    teacher_posterior: Annotated[
        Optional[bool],
        typer.Option(
            "--teacher-posterior/--no-teacher-posterior",
            help="Train q(z) on the teacher-forced steps only, not the free-running ones (default: on; off "
            "for video clasp did not draw).",
        ),
    ] = None,
    comp_len: Annotated[
        Optional[int],
        typer.Option(
            metavar="C", help="clasp: each composed latent adds C latents (default: 4; 2 for video clasp did not draw)."
        ),
    ] = None,
    comp_per_frame: Annotated[
        Optional[bool],
        typer.Option(
            "--comp-per-frame/--comp-as-all",
            help="clasp: a composed frame weighs as much as one predicted frame, or as much as all of them "
            "(default: as all; as one for video clasp did not draw).",
        ),
    ] = None,
    comp_frames: Annotated[
        Optional[int],
        typer.Option(
            metavar="N",
            help="clasp: compose only the first N of frames C, 2C, … (0: all; default: 0, 1 for video clasp did not draw).",
        ),
    ] = None,
    comp_sum: Annotated[
        bool,
        typer.Option(
            "--comp-sum/--comp-mlp",
            help="clasp: a composed latent is the sum of the latents it composes, or MLP_comp's fold of "
            "them (the paper's; default).",
        ),
    ] = False,
    comp_latents_only: Annotated[
        bool,
        typer.Option(
            "--comp-latents-only/--comp-trains-all",
            help="clasp: the composed frame's error trains only q(z) and MLP_comp, not the generator or the "
            "decoder (default: it trains all).",
        ),
    ] = False,
    posterior_shifts: Annotated[
        Optional[bool],
        typer.Option(
            "--posterior-shifts/--no-posterior-shifts",
            help="clasp, baseline: q(z) also reads how well each whole-pixel shift of the previous frame "
            "explains the pixels that changed (default: on for video clasp did not draw).",
        ),
    ] = None,
    shift_votes: Annotated[
        Optional[bool],
        typer.Option(
            "--shift-votes/--shift-costs",
            help="With --posterior-shifts: each changed pixel votes for the shift that best explains its 3×3 "
            "neighbourhood, and q(z) reads the votes, or it reads each shift's mean error over all changed "
            "pixels (default: costs).",
        ),
    ] = None,
    vote_weights: Annotated[
        Optional[bool],
        typer.Option(
            "--vote-weights/--no-vote-weights",
            help="With --shift-votes: each changed pixel's vote counts by a weight q(z) learns from its colour "
            "in the two frames, so that the pixels whose motion the reconstruction needs count most (default: off).",
        ),
    ] = None,
    posterior_unit: Annotated[
        Optional[bool],
        typer.Option(
            "--posterior-unit/--no-posterior-unit",
            help="clasp, baseline: q(z)'s mean starts at its inputs' scale, not near a constant (default: on "
            "for video clasp did not draw).",
        ),
    ] = None,
    latent_transform: Annotated[
        Optional[bool],
        typer.Option(
            "--latent-transform/--no-latent-transform",
            help="clasp, baseline: z also multiplies the generator's output, as the supervised model's "
            "action does (default: on for video clasp did not draw).",
        ),
    ] = None,
    skips: Annotated[
        Optional[bool], typer.Option("--skips/--no-skips", help="Decoder skips (default: on for textured scenes).")
    ] = None,
    output: Annotated[
        Optional[OutputChoice],
        typer.Option(
            metavar="draw|move|carry",
            help="How frames are predicted: drawn from the model's state, or the previous frame's pixels "
            "moved (composited by masks) or carried (picked up where they are) (for agents small in the "
            "image; default: carry for video clasp did not draw).",
        ),
    ] = None,
    z_dim: Annotated[
        Optional[int], typer.Option(metavar="N", help="clasp, baseline: the size of z (default: 10, the paper's).")
    ] = None,
    colour_kinds: Annotated[
        Optional[int],
        typer.Option(
            metavar="K",
            help="K colours of what changes in the training frames (k-means, fitted when the run starts). "
            "clasp, baseline: q(z) reads how far the centre of each moved, beside the shift costs where they "
            "are read, in place of the frames' encodings (default: 8 for the latent models of video clasp did "
            "not draw, else 0: none).",
        ),
    ] = None,
    posterior_kinds: Annotated[
        Optional[int],
        typer.Option(
            metavar="N",
            help="clasp, baseline: q(z) reads the moves of only the N colour kinds that move in the most "
            "training frames (an agent moves in nearly every frame, what it pushes only when pushed; with "
            "--no-posterior-shifts, nothing else). Default: 0, every kind.",
        ),
    ] = None,
    kind_weights: Annotated[
        Optional[bool],
        typer.Option(
            "--kind-weights/--no-kind-weights",
            help="With --colour-kinds and --motion-weight: the weight of the changed pixels is shared equally "
            "among their colour kinds, so a small agent weighs as much as what it pushes (default: on for "
            "the latent models of video clasp did not draw).",
        ),
    ] = None,
    move_kernels: Annotated[
        Optional[int],
        typer.Option(
            metavar="N",
            help="Moved or carried frames: how many kernels move the previous frame's pixels, each by one "
            "whole-pixel shift (default: 2).",
        ),
    ] = None,
    rigid_carry: Annotated[
        Optional[bool],
        typer.Option(
            "--rigid-carry/--shift-carry",
            help="Carried frames: each kernel carries what it picks up by a turn and a shift, so that a "
            "link turning about its joint moves whole, instead of by a whole-pixel shift (default: shifts).",
        ),
    ] = None,
    reencode: Annotated[
        Optional[bool],
        typer.Option(
            "--reencode/--no-reencode",
            help="After the conditioning frames, the generator reads the encoding of the frame it predicted "
            "(Denton & Fergus) instead of its own previous output (the paper's; default).",
        ),
    ] = None,
    round_masks: Annotated[
        Optional[bool],
        typer.Option(
            "--round-masks/--soft-masks",
            help="Moved or carried frames: when the model predicts, each mask says yes or no per pixel, so "
            "that an agent moves whole and leaves no ghost; trained soft (default: on where frames are carried).",
        ),
    ] = None,
    motion_weight: Annotated[
        Optional[float],
        typer.Option(
            metavar="λ",
            help="Weight 1+λ on the pixels that change between frames, normalised (0: every pixel the same; "
            "default: by data kind, see docs/model.md).",
        ),
    ] = None,
    adversarial_weight: Annotated[
        Optional[float],
        typer.Option(
            metavar="C",
            help="Adds C times an adversarial term: a small critic learns to tell predicted next frames from "
            "true ones, and the model to fool it, so that what it is unsure of is not drawn as a haze "
            "(default: 0, off).",
        ),
    ] = None,
    sample_noise: Annotated[
        Optional[float],
        typer.Option(
            metavar="S",
            help="Latent models: the generator trains on z = μ + S·σ·ε, a sample of q(z) at S = 1, its mean "
            "at 0 (default: 1; 0.25 for video clasp did not draw, see docs/model.md).",
        ),
    ] = None,
    posterior_frames: Annotated[
        Optional[bool],
        typer.Option(
            "--posterior-frames/--posterior-encodings",
            help="q(z) reads the two frames stacked, or their encodings (default). With --posterior-shifts "
            "(the default for video clasp did not draw), frames adds an encoder of the pair beside the shift "
            "costs, and encodings means the shift costs alone.",
        ),
    ] = None,
    size: Annotated[
        Optional[int], typer.Option(metavar="PX", help="The model's frame size: 64 (default), 96 or 128.")
    ] = None,
    device: Device = "auto",
    seed: Seed = 0,
    threads: Annotated[int, typer.Option(metavar="N", help="CPU threads (0: one per core).")] = 0,
    precision: Annotated[
        PrecisionChoice,
        typer.Option(
            metavar="auto|fp32|bf16",
            help="The forward pass's precision (auto: bf16 where the CPU has AMX or AVX-512-BF16, or on a GPU).",
        ),
    ] = "auto",
    compile_step: Annotated[
        bool,
        typer.Option("--compile/--no-compile", help="torch.compile the training step (eager if it cannot)."),
    ] = False,
    eval_every: Annotated[Optional[int], typer.Option(metavar="N", help="Steps between evaluations.")] = None,
    resume: Annotated[bool, typer.Option(help="Continue the run in --out from its last checkpoint.")] = False,
    json_out: JsonOut = None,
    force: Force = False,
) -> None:
    """Train the CLASP video model (or a baseline) on unlabeled video. Ctrl-C saves the step reached."""
    from clasp_cli.data.generate import default_dataset, default_dataset_path
    from clasp_cli.files import free_name
    from clasp_cli.model.config import build_config
    from clasp_cli.train import check_run_folder, train

    check_outputs(force, (data,), json_out=json_out)
    if resume and out is None:
        raise ClaspError("--resume continues a run: give --out RUN")
    try:
        mcfg, tcfg = build_config(
            preset, model, objective, steps=steps, batch_size=batch_size, lr=lr, lr_drop_step=lr_drop_step,
            beta_z=beta_z, beta_nu=beta_nu, eval_every=eval_every, labeled=labeled, seed=seed,
            labeled_in_training=labeled_in_training, label_weight=label_weight,
            threads=threads, precision=precision, compile=compile_step, image_size=size, move_kernels=move_kernels,
            z_dim=z_dim, adversarial_weight=adversarial_weight, comp_sum=comp_sum or None,
            comp_latents_only=comp_latents_only or None,
        )  # fmt: skip
    except ValueError as e:
        raise ClaspError(str(e)) from None
    if data is None and not resume and dataset != "reacher":
        raise ClaspError(f"--dataset {dataset} cannot be made here: give --data DIR")
    defaulted = out is None or (data is None and not resume)
    out = out if out is not None else free_name(Path("runs") / f"{dataset}-{model}")
    check_run_folder(out, resume)  # refused before anything is said or made
    said: list[str] = []  # what was chosen for the user: said once the data is open, before training
    if defaulted:
        if data is None and not resume:
            first = "" if (default_dataset_path() / "manifest.json").is_file() else " (rendering it: first use)"
            said.append(f"clasp: data: {default_dataset_path()}{first}")
        else:
            said.append(f"clasp: data: {data or 'the run’s own'}")
        said.append(f"clasp: run folder: {out}")

    if data is None and not resume:
        for line in said:  # before the render, which takes minutes
            typer.echo(line, err=True)
        said.clear()
        data = default_dataset()
    result = train(
        data, out, mcfg, tcfg, device=device, resume=resume, preset_name=preset, lr_override=lr if resume else None,
        dataset=dataset, steps_override=steps if resume else None, camera=camera, labels=labels,
        given={"skips": skips, "output": output, "round_masks": round_masks, "rigid_carry": rigid_carry,
               "reencode": reencode,
               "motion_weight": motion_weight, "posterior_frames": posterior_frames,
               "beta_warmup": beta_warmup, "kl_free": kl_free, "teacher_posterior": teacher_posterior,
               "sample_noise": sample_noise,
               "latent_transform": latent_transform, "posterior_shifts": posterior_shifts,
               "shift_votes": shift_votes, "vote_weights": vote_weights, "posterior_unit": posterior_unit,
               "comp_len": comp_len, "comp_frames": comp_frames, "comp_per_frame": comp_per_frame,
               "colour_kinds": colour_kinds, "kind_weights": kind_weights, "posterior_kinds": posterior_kinds},  # fmt: skip
        announce=tuple(said),
    )  # fmt: skip
    emit_json({"out": str(out), **result}, json_out)


@app.command("fit-map")
@guarded
def fit_map_cmd(
    data: Annotated[
        Path,
        typer.Option(metavar="DIR", help="Labeled data of the kind the checkpoint was trained on (its --dataset)."),
    ],
    labeled: Annotated[
        Optional[int], typer.Option(metavar="N", help="Fit on the first N labeled sequences (default 100, or all).")
    ] = None,
    checkpoint: Checkpoints = None,
    out: Annotated[
        Optional[Path],
        typer.Option(
            metavar="DIR",
            help="Write model + map to this new folder. Default: into --checkpoint, or a new folder here "
            "for a packaged one (never written to).",
        ),
    ] = None,
    labels: Annotated[
        Optional[str],
        typer.Option(metavar="SPEC", help="LeRobot: other labels than the checkpoint's (see `clasp train --help`)."),
    ] = None,
    heldout: Annotated[int, typer.Option(metavar="N", help="Test sequences for the held-out errors.")] = 200,
    map_steps: Annotated[int, typer.Option(metavar="N", help="Optimisation steps of the maps.")] = 3000,
    seed: Seed = 0,
    device: Device = "auto",
    json_out: JsonOut = None,
    force: Force = False,
) -> None:
    """Ground the latent space: fit MLP_lat (u -> z) and MLP_act (z -> u) on a few labeled sequences."""
    check_outputs(force, (data,), json_out=json_out)
    from clasp_cli.commands.fit_map import fit_map_files
    from clasp_cli.model.maps import MapFit

    fit = MapFit(steps=map_steps, seed=seed)
    emit_json(fit_map_files(one(checkpoint), data, labeled, out, heldout, fit, device, labels), json_out)


@app.command("transplant")
@guarded
def transplant_cmd(
    ctx: typer.Context,
    donor: Annotated[
        Optional[Path], typer.Argument(metavar="DONOR", help="Donor video (or frame folder) whose motion is copied.")
    ] = None,
    recipient: Annotated[
        Optional[Path], typer.Argument(metavar="RECIPIENT", help="Recipient image, or video whose frames condition.")
    ] = None,
    checkpoint: Checkpoints = None,
    out: Annotated[
        Optional[Path],
        typer.Option(metavar="FILE", help="Output video (.mp4, .gif) or strip (.png). Default: transplant.mp4."),
    ] = None,
    side_by_side: Annotated[bool, typer.Option(help="Put the donor next to the result.")] = False,
    data: Annotated[
        Optional[Path],
        typer.Option(metavar="DIR", help="Evaluation: transplant between this dataset's test sequences."),
    ] = None,
    sequences: Annotated[int, typer.Option(metavar="N", help="Evaluation: donor/recipient pairs.")] = 100,
    donors: Annotated[
        SplitChoice,
        typer.Option(metavar="test|train", help="Evaluation: donors from the test split, or train (other arms)."),
    ] = "test",
    plot: Annotated[
        Optional[Path], typer.Option(metavar="FILE", help="Evaluation: the latent PCA figure (paper Fig. 3).")
    ] = None,
    dataset: Annotated[
        WorldChoice,
        typer.Option(
            metavar="reacher|pusht|dmc", help="Evaluation: what --data holds (pusht, dmc: gen-data pusht's, dmc's)."
        ),
    ] = "reacher",
    strip: Annotated[
        Optional[Path],
        typer.Option(metavar="FILE", help="PushT, dmc evaluation: three pairs' donor and transplants (.png)."),
    ] = None,
    reading: Annotated[
        ReadingChoice,
        typer.Option(
            metavar="mean|active|sample",
            help="How the donor's latents are read from q(z): its means, the means of its dimensions "
            "in use (the prior's elsewhere), or a sample.",
        ),
    ] = "mean",
    device: Device = "auto",
    json_out: JsonOut = None,
    force: Force = False,
) -> None:
    """Transplant the motion of a donor video onto a recipient image (or, with --data, measure it)."""
    check_outputs(force, (donor, recipient), out=out, json_out=json_out, plot=plot, strip=strip)

    if data is not None:
        if donor is not None or recipient is not None:
            raise ClaspError("--data evaluates on a dataset: give no DONOR/RECIPIENT")
        if dataset == "pusht":
            from clasp_cli.eval.pusht_tables import evaluate_transplant_pusht

            refuse_unused(
                ctx, "PushT's transplant evaluation", COMMON | {"data", "sequences", "plot", "dataset", "strip"}
            )

            emit_table(evaluate_transplant_pusht(data, checkpoint, sequences, plot, device, strip=strip), json_out)
            return
        if dataset == "dmc":
            from clasp_cli.eval.dmc_tables import evaluate_transplant_dmc

            refuse_unused(
                ctx, "dmc's transplant evaluation", COMMON | {"data", "sequences", "plot", "dataset", "strip"}
            )
            emit_table(evaluate_transplant_dmc(data, checkpoint, sequences, plot, device, strip=strip), json_out)
            return
        from clasp_cli.eval.transplant import evaluate_transplant

        refuse_unused(
            ctx, "the transplant evaluation", COMMON | {"data", "sequences", "donors", "plot", "dataset", "reading"}
        )
        emit_table(evaluate_transplant(data, checkpoint or [None], sequences, plot, device, donors, reading), json_out)
        return
    from clasp_cli.commands.transplant import transplant_files

    if donor is None or recipient is None:
        raise ClaspError("give DONOR and RECIPIENT (or --data DIR for the evaluation mode)")
    refuse_unused(ctx, "a transplant of files (the evaluation's options need --data)",
                  COMMON | {"donor", "recipient", "out", "side_by_side", "reading"})  # fmt: skip
    out = default_output(out, "transplant.mp4")
    emit_json(transplant_files(donor, recipient, one(checkpoint), out, side_by_side, device, reading), json_out)


@app.command("predict")
@guarded
def predict_cmd(
    ctx: typer.Context,
    start: Annotated[
        Optional[Path], typer.Argument(metavar="START", help="Start image, or a video whose frames condition.")
    ] = None,
    actions: Annotated[
        Optional[str],
        typer.Option(
            metavar="LIST|FILE",
            help="One action a step, in the labels' units: the reacher's degrees '12,30,5'; a 2-D move "
            "(PushT, LeRobot) 'dx,dy,dx,dy,...' or a JSON list of pairs [[dx, dy], ...]; or a .json / .csv file.",
        ),
    ] = None,
    checkpoint: Checkpoints = None,
    out: Annotated[
        Optional[Path],
        typer.Option(metavar="FILE", help="Output video (.mp4, .gif) or strip (.png). Default: pred.mp4."),
    ] = None,
    truth: Annotated[
        Optional[Path], typer.Option(metavar="VIDEO", help="True video to show beside the prediction (start first).")
    ] = None,
    data: Annotated[
        Optional[Path],
        typer.Option(metavar="DIR", help="Evaluation: the paper's Table 1 on this dataset's test split."),
    ] = None,
    sequences: Annotated[int, typer.Option(metavar="N", help="Evaluation: test sequences.")] = 500,
    cond: Annotated[int, typer.Option(metavar="K", help="Evaluation: conditioning frames (1: a single image).")] = 5,
    future: Annotated[int, typer.Option(metavar="N", help="Evaluation: predicted frames.")] = 10,
    dataset: Annotated[
        PredictDatasetChoice,
        typer.Option(
            metavar="reacher|pusht|dmc|bair",
            help="Evaluation: what --data holds (pusht, dmc: gen-data pusht's, dmc's).",
        ),
    ] = "reacher",
    videos: Annotated[
        Optional[Path], typer.Option(metavar="DIR", help="BAIR evaluation: write truth and predictions here.")
    ] = None,
    strip: Annotated[
        Optional[Path],
        typer.Option(metavar="FILE", help="PushT, dmc evaluation: three clips' true and predicted frames (.png)."),
    ] = None,
    annotations: Annotated[
        Optional[Path],
        typer.Option(metavar="FILE", help="BAIR: Table 1's end-effector error from this annotation JSON."),
    ] = None,
    device: Device = "auto",
    json_out: JsonOut = None,
    force: Force = False,
) -> None:
    """Predict the video an action sequence produces (or, with --data, measure Table 1)."""
    check_outputs(force, (start, truth, annotations), out=out, json_out=json_out, strip=strip)
    table = {"data", "sequences", "cond", "future", "dataset"}
    if annotations is not None:
        from clasp_cli.eval.endeffector import endeffector_table

        refuse_unused(ctx, "BAIR's end-effector table", {"annotations", "dataset", "json_out", "force"})
        emit_table(endeffector_table(annotations), json_out)
        return
    if data is not None and (start is not None or actions is not None):
        raise ClaspError("--data evaluates on a dataset: give no START or --actions")
    if dataset == "pusht" and data is not None:
        from clasp_cli.eval.pusht_tables import evaluate_predict_pusht

        refuse_unused(ctx, "PushT's prediction table", COMMON | table | {"strip"})
        emit_table(evaluate_predict_pusht(data, checkpoint, sequences, cond, future, device, strip=strip), json_out)
        return
    if dataset == "dmc" and data is not None:
        from clasp_cli.eval.dmc_tables import evaluate_predict_dmc

        refuse_unused(ctx, "dmc's prediction table", COMMON | table | {"strip"})
        emit_table(evaluate_predict_dmc(data, checkpoint, sequences, cond, future, device, strip=strip), json_out)
        return
    if dataset == "bair":
        from clasp_cli.eval.prediction import bair_prediction_videos

        if data is None or videos is None:
            raise ClaspError("BAIR evaluation: give --data DIR and --videos OUT (then --annotations FILE)")
        refuse_unused(ctx, "BAIR's prediction videos", COMMON | table | {"videos"})
        emit_json(bair_prediction_videos(data, checkpoint, sequences, cond, future, videos, device), json_out)
        return
    if data is not None:
        from clasp_cli.eval.prediction import evaluate_predict

        refuse_unused(ctx, "the prediction table", COMMON | table)
        emit_table(evaluate_predict(data, checkpoint, sequences, cond, future, device), json_out)
        return
    from clasp_cli.commands.predict import predict_files

    if start is None or actions is None:
        raise ClaspError("give START and --actions (or --data DIR for the evaluation mode)")
    refuse_unused(ctx, "a prediction from files (the evaluation's options need --data)",
                  COMMON | {"start", "actions", "out", "truth"})  # fmt: skip
    out = default_output(out, "pred.mp4")
    emit_json(predict_files(start, actions, one(checkpoint), out, truth, device), json_out)


@app.command("servo")
@guarded
def servo_cmd(
    ctx: typer.Context,
    goal: Annotated[Optional[Path], typer.Option(metavar="IMAGE", help="Goal image.")] = None,
    start: Annotated[
        Optional[Path],
        typer.Option(metavar="IMAGE", help="Start image (the arm's angle, or PushT's agent and T, are read from it)."),
    ] = None,
    start_angle: Annotated[
        Optional[float], typer.Option(metavar="DEG", help="Start angle in [0, 360) (default: random).")
    ] = None,
    background: Annotated[
        Optional[Path], typer.Option(metavar="IMAGE", help="Static scene behind the arm (the goal's), for backgrounds.")
    ] = None,
    checkpoint: Checkpoints = None,
    out: Annotated[
        Optional[Path],
        typer.Option(metavar="FILE", help="Executed video (.mp4, .gif) or strip (.png). Default: servo.mp4."),
    ] = None,
    plot: Annotated[
        Optional[Path],
        typer.Option(
            metavar="FILE", help="Fig. 6: every replanned trajectory (--goal), or error vs labels (--episodes)."
        ),
    ] = None,
    episodes: Annotated[
        Optional[int], typer.Option(metavar="N", help="Evaluation: N random episodes, the paper's Table 2.")
    ] = None,
    control_steps: Annotated[
        Optional[int],
        typer.Option(
            metavar="T", help="Control steps (default: 5 in evaluations; as many as the goal needs with --goal)."
        ),
    ] = None,
    horizon: Annotated[
        Optional[int],
        typer.Option(metavar="K", help="Planning horizon (default: the control steps, 5 in evaluations)."),
    ] = None,
    samples: Annotated[
        Optional[int], typer.Option(metavar="M", help="CEM samples per iteration (default: 10; PushT: 30).")
    ] = None,
    elites: Annotated[
        Optional[int],
        typer.Option(metavar="M'", help="Samples the Gaussian is refit on (default: 3; PushT without --samples: 5)."),
    ] = None,
    iterations: Annotated[int, typer.Option(metavar="N", help="CEM iterations.")] = 4,
    shrink: Annotated[bool, typer.Option(help="Plan only the steps left until T (docs/results.md).")] = True,
    init: Annotated[
        InitChoice,
        typer.Option(metavar="posterior|prior", help="First CEM samples: the labeled latents' spread, or N(0, I)."),
    ] = "posterior",
    project: Annotated[bool, typer.Option(help="Roll out the latent of the action to be executed.")] = True,
    cost: Annotated[
        str, typer.Option(metavar="encoder|pixels|vgg16:FILE", help="Cost features (encoder: the model's own).")
    ] = "encoder",
    env: Annotated[
        WorldChoice,
        typer.Option(
            "--dataset",
            "--env",
            metavar="reacher|pusht|dmc",
            help="The world: the reacher, PushT (agent moves; pip install '.[pusht]') or DeepMind Control "
            "(torques; pip install '.[dmc]').",
        ),
    ] = "reacher",
    task: Task = "reacher-easy",
    seed: Seed = 0,
    device: Device = "auto",
    json_out: JsonOut = None,
    force: Force = False,
) -> None:
    """Plan to a goal image with CEM in the learned action space and execute it in the reacher (or
    PushT, or DeepMind Control's reacher). Exit code 3: the goal cannot be reached in the control steps given."""
    from clasp_cli.plan.cem import CEMConfig

    check_outputs(force, (goal, start, background), out=out, json_out=json_out, plot=plot)

    if env == "pusht" and samples is None:  # a plan of 2-D moves: twice the numbers the reacher's has
        from clasp_cli.plan.pusht import PUSHT_ELITES, PUSHT_SAMPLES

        samples, elites = PUSHT_SAMPLES, elites or PUSHT_ELITES
    samples, elites = samples or CEMConfig.samples, elites or CEMConfig.elites
    if not 1 <= elites <= samples:
        raise ClaspError(f"--elites must be between 1 and --samples ({samples}), got {elites}")
    steps = control_steps or CEMConfig.steps
    cfg = CEMConfig(steps, horizon or steps, samples, elites, iterations, shrink, init, project, seed)
    if env != "dmc" and ctx.get_parameter_source("task").name == "COMMANDLINE":
        raise ClaspError("--task is DeepMind Control's (--dataset dmc)")
    if env in ("pusht", "dmc"):
        _servo_world(env, task, goal, start, start_angle, background, checkpoint, out, plot, episodes, cfg, cost,
                     device, json_out, control_steps is None, horizon is None)  # fmt: skip
        return
    planning = {"control_steps", "horizon", "samples", "elites", "iterations", "shrink", "init", "project", "cost"}
    if episodes is not None:
        from clasp_cli.commands.servo_tables import evaluate_servo

        if goal is not None or start is not None:
            raise ClaspError("--episodes evaluates on random episodes: give no --goal or --start")
        refuse_unused(ctx, "the servo evaluation", COMMON | planning | {"episodes", "plot", "env", "seed"})
        emit_table(evaluate_servo(episodes, checkpoint, cfg, cost, device, plot), json_out)
        return
    from clasp_cli.commands.servo import servo_files

    if goal is None:
        raise ClaspError("give --goal (or --episodes N for the evaluation mode)")
    refuse_unused(ctx, "servo to a goal", COMMON | planning | {"goal", "start", "start_angle", "background", "out",
                                                               "plot", "env", "seed"})  # fmt: skip
    ckpt, out = one(checkpoint), default_output(out, "servo.mp4")
    result = servo_files(
        goal, start, start_angle, ckpt, out, plot, cfg, cost, device, background, control_steps is None, horizon is None
    )
    emit_json(result, json_out)
    if result["reachable"] is False:
        raise typer.Exit(3)


def _servo_world(
    world: str,
    task: str,
    goal: Optional[Path],
    start: Optional[Path],
    start_angle: Optional[float],
    background: Optional[Path],
    checkpoint: Optional[list[str]],
    out: Optional[Path],
    plot: Optional[Path],
    episodes: Optional[int],
    cfg: CEMConfig,
    cost: str,
    device: str,
    json_out: Optional[Path],
    auto_steps: bool,
    auto_horizon: bool,
) -> None:
    """`clasp servo --dataset pusht|dmc`: the reacher's options that these worlds have no use for are refused."""
    name, position = {"pusht": ("PushT", "the agent's position"), "dmc": ("dmc", "the fingertip's position")}[world]
    for given, option in ((start_angle, "--start-angle"), (background, "--background")):
        if given is not None:
            raise ClaspError(f"{option} is the reacher's; {name} starts from --seed S or --start IMAGE")
    if cost != "encoder":
        raise ClaspError(f"--cost is the reacher's; {name}'s cost is {position} (its colour detector)")
    if episodes is not None:
        from clasp_cli.commands.servo_tables import evaluate_servo_dmc, evaluate_servo_pusht

        if goal is not None or start is not None:
            raise ClaspError("--episodes evaluates on random episodes: give no --goal or --start")
        if plot is not None:
            raise ClaspError("--plot with --episodes is the reacher's label-efficiency figure")
        if world == "dmc":
            emit_table(evaluate_servo_dmc(episodes, checkpoint, cfg, device, task), json_out)
        else:
            emit_table(evaluate_servo_pusht(episodes, checkpoint, cfg, device), json_out)
        return
    from clasp_cli.commands.servo import servo_dmc_files, servo_pusht_files

    if goal is None:
        raise ClaspError("give --goal (or --episodes N for the evaluation mode)")
    out = default_output(out, "servo.mp4")
    if world == "dmc":
        result = servo_dmc_files(goal, start, cfg.seed, one(checkpoint), out, plot, cfg, device, task, auto_steps,
                                 auto_horizon)  # fmt: skip
    else:
        result = servo_pusht_files(goal, start, cfg.seed, one(checkpoint), out, plot, cfg, device, auto_steps,
                                   auto_horizon)  # fmt: skip
    emit_json(result, json_out)


@app.command("eval-angle")
@guarded
def eval_angle(
    source: Annotated[
        Path, typer.Argument(metavar="SOURCE", help="An image, a video, a folder of frames, or a dataset folder.")
    ],
    truth: Annotated[
        Optional[Path], typer.Option(metavar="FILE", help="Labels JSON with the true angles (gen-data's preview).")
    ] = None,
    method: Annotated[
        MethodChoice,
        typer.Option(metavar="edges|color", help="edges (the paper's), or color (for textured backgrounds)."),
    ] = "edges",
    arm_length: Annotated[
        Optional[float], typer.Option(metavar="PX", help="Arm length (default: from labels/dataset, else estimated).")
    ] = None,
    split: Annotated[SplitChoice, typer.Option(metavar="test|train", help="Dataset split to measure.")] = "test",
    sequences: Annotated[Optional[int], typer.Option(metavar="N", help="Measure only the first N sequences.")] = None,
    json_out: JsonOut = None,
    force: Force = False,
) -> None:
    """Detect the absolute arm angle of every frame (paper Appendix F); with truth, its error."""
    from clasp_cli.commands.eval_angle import measure_angles

    check_outputs(force, (source, truth), json_out=json_out)

    emit_json(measure_angles(source, truth, method, arm_length, split, sequences), json_out)


if __name__ == "__main__":
    app()

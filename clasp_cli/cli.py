"""The `clasp` command line: parse, validate, call the library, print JSON. No maths here."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from functools import wraps
from pathlib import Path
from typing import Annotated, Optional

import typer

from clasp_cli import __version__
from clasp_cli.errors import ClaspError
from clasp_cli.media import atomic_path

app = typer.Typer(
    name="clasp",
    help="Learn what a robot can do from watching it (CLASP, ICLR 2019).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def fail(message: str) -> None:
    """One clear line on stderr, exit code 2."""
    typer.echo(f"clasp: error: {message}", err=True)
    raise typer.Exit(2)


def guarded(fn: Callable) -> Callable:
    """Turn a ClaspError (bad input) into one stderr line and exit 2, never a traceback."""

    @wraps(fn)
    def wrapper(*args: object, **kwargs: object) -> object:
        try:
            return fn(*args, **kwargs)
        except ClaspError as e:
            fail(str(e))
        except KeyboardInterrupt:
            typer.echo("clasp: interrupted", err=True)
            raise typer.Exit(130) from None

    return wrapper


def emit_json(obj: dict, path: Optional[Path]) -> None:
    """Write JSON to `path` atomically, or to stdout; its notes also go to stderr, one per line."""
    for note in obj.get("notes", []):
        typer.echo(f"clasp: note: {note}", err=True)
    text = json.dumps(obj, indent=2) + "\n"
    if path is None:
        sys.stdout.write(text)
        return
    if not path.parent.is_dir():
        raise ClaspError(f"folder for --json does not exist: {path.parent}")
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"clasp {__version__}")
        raise typer.Exit()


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
    out: Annotated[Path, typer.Option(help="Dataset folder to write.")],
    dataset: Annotated[
        str, typer.Option(help="reacher (pybullet), or bair: small synthetic files in the BAIR archive's format.")
    ] = "reacher",
    variant: Annotated[str, typer.Option(help="plain | backgrounds | agents.")] = "plain",
    train: Annotated[int, typer.Option("--train", help="Training sequences.")] = 10000,
    test: Annotated[int, typer.Option("--test", help="Test sequences.")] = 1000,
    seq_len: Annotated[int, typer.Option(help="Frames per sequence.")] = 20,
    size: Annotated[int, typer.Option(help="Image size in pixels (square).")] = 64,
    seed: Annotated[int, typer.Option(help="Random seed: the same seed gives the same dataset.")] = 0,
    workers: Annotated[int, typer.Option(help="Parallel render processes (0: one per core).")] = 0,
    preview: Annotated[int, typer.Option(help="Also write the first K test sequences to OUT/preview/.")] = 0,
    action_min: Annotated[float, typer.Option(help="Smallest CCW rotation per frame (deg).")] = 0.0,
    action_max: Annotated[float, typer.Option(help="Largest CCW rotation per frame (deg).")] = 40.0,
    backgrounds: Annotated[
        str, typer.Option(help="backgrounds variant: 'procedural', a folder of images, or 'cifar10:PATH'.")
    ] = "procedural",
    supersample: Annotated[int, typer.Option(help="Render at K× the size and area-average (anti-aliasing).")] = 3,
    overwrite: Annotated[bool, typer.Option(help="Replace a non-empty --out.")] = False,
    json_out: Annotated[
        Optional[Path], typer.Option("--json", help="Write the summary JSON here instead of stdout.")
    ] = None,
) -> None:
    """Simulate the reacher in pybullet and write a dataset (frames, actions, angles, manifest)."""
    from clasp_cli.data.generate import GenConfig, generate, generate_bair_synthetic

    if dataset == "bair":
        emit_json(generate_bair_synthetic(out, train, test, seed, overwrite), json_out)
        return
    if dataset != "reacher":
        raise ClaspError(f"unknown dataset {dataset!r}: choose reacher or bair")
    cfg = GenConfig(
        variant=variant,
        n_train=train,
        n_test=test,
        seq_len=seq_len,
        size=size,
        seed=seed,
        action_min=action_min,
        action_max=action_max,
        supersample=supersample,
        backgrounds=backgrounds,
    )
    result = generate(cfg, out, workers=workers, preview=preview, overwrite=overwrite)
    manifest = result.pop("manifest")
    result.update(variant=manifest["variant"], counts=manifest["counts"], sha256=manifest["checksums"]["sha256"])
    emit_json(result, json_out)


@app.command("train")
@guarded
def train_cmd(
    data: Annotated[Path, typer.Option(help="Dataset folder (gen-data), or the BAIR train/ test/ TFRecord folder.")],
    out: Annotated[Path, typer.Option(help="Run folder: checkpoints, metrics.jsonl, sample GIFs.")],
    dataset: Annotated[
        str, typer.Option(help="reacher | bair (softmotion30_44k TFRecords, read directly).")
    ] = "reacher",
    model: Annotated[
        str,
        typer.Option(
            help="clasp | baseline (no composability) | supervised (Oh et al.) | agrawal (forward/inverse); "
            "the last two train on action labels."
        ),
    ] = "clasp",
    labeled: Annotated[
        Optional[int],
        typer.Option(help="supervised, agrawal: train on the first N labeled sequences only (default all)."),
    ] = None,
    preset: Annotated[
        str,
        typer.Option(help="cpu (2 cores, about an hour) | paper (the appendix's sizes, GPU) | paper-bair (GPU)."),
    ] = "cpu",
    steps: Annotated[Optional[int], typer.Option(help="Training steps (default: the preset's).")] = None,
    batch_size: Annotated[Optional[int], typer.Option(help="Batch size (default: the preset's).")] = None,
    lr: Annotated[Optional[float], typer.Option(help="Adam learning rate (default: the preset's).")] = None,
    lr_drop_step: Annotated[
        Optional[int], typer.Option(help="Step from which the learning rate is 0.2× (default: the preset's).")
    ] = None,
    beta_z: Annotated[Optional[float], typer.Option(help="KL weight on z (default: the preset's).")] = None,
    beta_nu: Annotated[
        Optional[float], typer.Option(help="KL weight on the composed latent ν (default: the preset's).")
    ] = None,
    independence: Annotated[Optional[float], typer.Option(help="Weight of the z-vs-previous-frame penalty.")] = None,
    beta_warmup: Annotated[
        Optional[int], typer.Option(help="Steps over which β_z rises from 0 (default: the preset's, 0).")
    ] = None,
    comp_prefix: Annotated[
        Optional[bool], typer.Option(help="Compose latents from the sequence start (see README).")
    ] = None,
    comp_indicator: Annotated[
        Optional[bool], typer.Option(help="Tell the generator a latent is composed (the paper's bit).")
    ] = None,
    teacher_posterior: Annotated[
        Optional[bool], typer.Option(help="Only teacher-forced steps train q(z) (see README).")
    ] = None,
    independence_warmup: Annotated[
        Optional[int], typer.Option(help="Steps before the penalty starts (ramped over as many).")
    ] = None,
    skips: Annotated[
        Optional[bool],
        typer.Option(help="Decoder skip connections (default: on for textured scenes: backgrounds, BAIR)."),
    ] = None,
    motion_weight: Annotated[
        Optional[float], typer.Option(help="Extra reconstruction weight on pixels that move (default 0; README).")
    ] = None,
    skip_source: Annotated[
        Optional[str], typer.Option(help="Skips from the first frame, or the median of the conditioning frames.")
    ] = None,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "auto",
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    threads: Annotated[int, typer.Option(help="CPU threads (0: torch's default).")] = 0,
    eval_every: Annotated[Optional[int], typer.Option(help="Steps between latent/transplant evaluations.")] = None,
    resume: Annotated[bool, typer.Option(help="Continue the run in --out from its last checkpoint.")] = False,
    init: Annotated[
        Optional[str],
        typer.Option(help="Warm-start a new run from this checkpoint's weights (folder or packaged name; README)."),
    ] = None,
) -> None:
    """Train the CLASP video model (or its baseline) on unlabeled video."""
    from clasp_cli.data.dataset import open_dataset
    from clasp_cli.model.config import PRESETS
    from clasp_cli.model.config import preset as get_preset
    from clasp_cli.train import train

    if model not in ("clasp", "baseline", "supervised", "agrawal"):
        raise ClaspError(f"unknown model {model!r}: choose clasp, baseline, supervised or agrawal")
    if preset not in PRESETS:
        raise ClaspError(f"unknown preset {preset!r}: choose one of {', '.join(PRESETS)}")
    mcfg, tcfg = get_preset(preset)
    mcfg.composable = model == "clasp"
    mcfg.supervised = model == "supervised"
    mcfg.forward_inverse = model == "agrawal"
    for name, value in [
        ("beta_z", beta_z),
        ("beta_nu", beta_nu),
        ("independence", independence),
        ("independence_warmup", independence_warmup),
        ("beta_warmup", beta_warmup),
        ("skip_source", skip_source),
        ("motion_weight", motion_weight),
        ("comp_prefix", comp_prefix),
        ("comp_indicator", comp_indicator),
        ("teacher_posterior", teacher_posterior),
    ]:
        if value is not None:
            setattr(mcfg, name, value)
    if mcfg.skip_source not in ("first", "median"):
        raise ClaspError(f"--skip-source must be first or median, got {mcfg.skip_source!r}")
    variant = open_dataset(data, dataset).variant
    if variant == "bair" and mcfg.labeled:
        raise ClaspError(f"--model {model} trains on the reacher's angle labels; on BAIR train clasp or baseline")
    # The paper's choice (App. B): a static textured scene is copied through skips, the uniform
    # background needs none.
    mcfg.skips = skips if skips is not None else mcfg.skips or variant in ("backgrounds", "bair")
    if labeled is not None and not mcfg.labeled:
        raise ClaspError(
            "--labeled applies to --model supervised or agrawal; CLASP and the baseline train on unlabeled video"
        )
    for name, value in [
        ("steps", steps),
        ("batch_size", batch_size),
        ("lr", lr),
        ("lr_drop_step", lr_drop_step),
        ("eval_every", eval_every),
        ("labeled", labeled),
    ]:
        if value is not None:
            if value <= 0:
                raise ClaspError(f"--{name.replace('_', '-')} must be > 0, got {value}")
            setattr(tcfg, name, value)
    tcfg.seed, tcfg.threads = seed, threads
    lr_override = lr if resume else None
    emit_json(
        train(
            data,
            out,
            mcfg,
            tcfg,
            device=device,
            resume=resume,
            preset_name=preset,
            lr_override=lr_override,
            dataset=dataset,
            init=init,
        ),
        None,
    )


@app.command("fit-map")
@guarded
def fit_map_cmd(
    data: Annotated[Path, typer.Option(help="Dataset folder (from gen-data) with action labels.")],
    labeled: Annotated[int, typer.Option(help="Fit on the first N labeled training sequences.")] = 100,
    checkpoint: Annotated[
        Optional[str], typer.Option(help="Checkpoint folder or packaged name (default reacher-clasp).")
    ] = None,
    out: Annotated[
        Optional[Path], typer.Option(help="Write model + map to this new folder (default: into --checkpoint).")
    ] = None,
    heldout: Annotated[int, typer.Option(help="Test sequences on which the held-out errors are measured.")] = 200,
    steps: Annotated[int, typer.Option(help="Optimisation steps of the maps.")] = 3000,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "cpu",
    json_out: Annotated[Optional[Path], typer.Option("--json", help="Write the JSON here instead of stdout.")] = None,
) -> None:
    """Ground the latent space: fit MLP_lat (u -> z) and MLP_act (z -> u) on a few labeled sequences."""
    from clasp_cli import tasks
    from clasp_cli.model.maps import MapFit

    if steps <= 0:
        raise ClaspError(f"--steps must be > 0, got {steps}")
    emit_json(
        tasks.fit_map_files(checkpoint, data, labeled, out, heldout, MapFit(steps=steps, seed=seed), device), json_out
    )


@app.command("transplant")
@guarded
def transplant_cmd(
    donor: Annotated[
        Optional[Path], typer.Argument(help="Donor video (or frame folder) whose motion is copied.")
    ] = None,
    recipient: Annotated[
        Optional[Path], typer.Argument(help="Recipient image, or video whose frames condition.")
    ] = None,
    checkpoint: Annotated[
        Optional[list[str]],
        typer.Option(help="Checkpoint folder or packaged name (default reacher-clasp); several in --data mode."),
    ] = None,
    out: Annotated[Path, typer.Option(help="Output video (.mp4, .gif) or strip (.png).")] = Path("transplant.mp4"),
    json_out: Annotated[Optional[Path], typer.Option("--json", help="Write the JSON here instead of stdout.")] = None,
    side_by_side: Annotated[bool, typer.Option(help="Put the donor next to the result.")] = False,
    data: Annotated[
        Optional[Path], typer.Option(help="Evaluation mode: transplant between test sequences of this dataset.")
    ] = None,
    sequences: Annotated[int, typer.Option(help="Evaluation mode: number of donor/recipient pairs.")] = 100,
    donors: Annotated[
        str, typer.Option(help="Evaluation mode: donors from the test split, or train (other arms, backgrounds).")
    ] = "test",
    plot: Annotated[
        Optional[Path], typer.Option(help="Evaluation mode: write the latent PCA figure (paper Fig. 3) here.")
    ] = None,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "cpu",
) -> None:
    """Transplant the motion of a donor video onto a recipient image (or, with --data, measure it)."""
    from clasp_cli import tasks

    if data is not None:
        if donor is not None or recipient is not None:
            raise ClaspError("--data evaluates on a dataset: give no DONOR/RECIPIENT")
        emit_json(tasks.evaluate_transplant(data, checkpoint or [None], sequences, plot, device, donors), json_out)
        return
    if donor is None or recipient is None:
        raise ClaspError("give DONOR and RECIPIENT (or --data DIR for the evaluation mode)")
    if checkpoint and len(checkpoint) > 1:
        raise ClaspError("one --checkpoint only, outside the --data evaluation mode")
    emit_json(
        tasks.transplant_files(donor, recipient, checkpoint[0] if checkpoint else None, out, side_by_side, device),
        json_out,
    )


@app.command("predict")
@guarded
def predict_cmd(
    start: Annotated[
        Optional[Path], typer.Argument(help="Start image, or a video whose frames condition the model.")
    ] = None,
    actions: Annotated[
        Optional[str], typer.Option(help="Actions in degrees: '12,30,5', or a .json / .csv file.")
    ] = None,
    checkpoint: Annotated[
        Optional[list[str]],
        typer.Option(help="Checkpoint folder or packaged name (default reacher-clasp); several in --data mode."),
    ] = None,
    out: Annotated[Path, typer.Option(help="Output video (.mp4, .gif) or strip (.png).")] = Path("pred.mp4"),
    side_by_side: Annotated[
        Optional[Path], typer.Option(help="Ground-truth video to show beside the prediction (start frame first).")
    ] = None,
    json_out: Annotated[Optional[Path], typer.Option("--json", help="Write the JSON here instead of stdout.")] = None,
    data: Annotated[
        Optional[Path], typer.Option(help="Evaluation mode: the paper's Table 1 on this dataset's test split.")
    ] = None,
    sequences: Annotated[int, typer.Option(help="Evaluation mode: test sequences.")] = 500,
    cond: Annotated[int, typer.Option(help="Evaluation mode: conditioning frames (1: from a single image).")] = 5,
    horizon: Annotated[int, typer.Option(help="Evaluation mode: predicted frames.")] = 10,
    dataset: Annotated[str, typer.Option(help="Evaluation mode: reacher | bair.")] = "reacher",
    videos: Annotated[
        Optional[Path], typer.Option(help="BAIR evaluation: write truth and predictions here, to annotate.")
    ] = None,
    annotations: Annotated[
        Optional[Path], typer.Option(help="BAIR: Table 1's relative end-effector error from this annotation JSON.")
    ] = None,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "cpu",
) -> None:
    """Predict the video an action sequence produces (or, with --data, measure Table 1)."""
    from clasp_cli import tasks
    from clasp_cli.eval.endeffector import endeffector_table

    if annotations is not None:
        result = endeffector_table(annotations)
        emit_json(result, json_out)
        typer.echo(result["markdown"], err=json_out is None)
        return
    if dataset == "bair":
        if data is None or videos is None:
            raise ClaspError("BAIR evaluation: give --data DIR and --videos OUT (then --annotations FILE)")
        emit_json(tasks.bair_prediction_videos(data, checkpoint, sequences, cond, horizon, videos, device), json_out)
        return
    if dataset != "reacher":
        raise ClaspError(f"unknown dataset {dataset!r}: choose reacher or bair")
    if data is not None:
        if start is not None or actions is not None:
            raise ClaspError("--data evaluates on a dataset: give no START or --actions")
        result = tasks.evaluate_predict(data, checkpoint, sequences, cond, horizon, device)
        emit_json(result, json_out)
        typer.echo(result["markdown"], err=json_out is None)
        return
    if start is None or actions is None:
        raise ClaspError("give START and --actions (or --data DIR for the evaluation mode)")
    if checkpoint and len(checkpoint) > 1:
        raise ClaspError("one --checkpoint only, outside the --data evaluation mode")
    emit_json(
        tasks.predict_files(start, actions, checkpoint[0] if checkpoint else None, out, side_by_side, device), json_out
    )


@app.command("servo")
@guarded
def servo_cmd(
    goal: Annotated[Optional[Path], typer.Option(help="Goal image.")] = None,
    start: Annotated[Optional[Path], typer.Option(help="Start image (its angle is detected).")] = None,
    start_angle: Annotated[Optional[float], typer.Option(help="Start angle in degrees (default: random).")] = None,
    background: Annotated[
        Optional[Path], typer.Option(help="Static scene behind the arm (the goal's), for a backgrounds checkpoint.")
    ] = None,
    checkpoint: Annotated[
        Optional[list[str]],
        typer.Option(help="Checkpoint folder or packaged name (default reacher-clasp); several with --episodes."),
    ] = None,
    out: Annotated[Path, typer.Option(help="Executed video (.mp4, .gif) or strip (.png).")] = Path("servo.mp4"),
    plan_out: Annotated[
        Optional[Path], typer.Option(help="Figure of every replanned trajectory, goal overlaid (paper Fig. 6).")
    ] = None,
    json_out: Annotated[Optional[Path], typer.Option("--json", help="Write the JSON here instead of stdout.")] = None,
    episodes: Annotated[
        Optional[int], typer.Option(help="Evaluation mode: N random episodes, the paper's Table 2.")
    ] = None,
    steps: Annotated[int, typer.Option(help="T: control steps.")] = 5,
    horizon: Annotated[int, typer.Option(help="K: planning horizon.")] = 5,
    samples: Annotated[int, typer.Option(help="M: CEM samples per iteration.")] = 10,
    elites: Annotated[int, typer.Option(help="M': samples the Gaussian is refit on.")] = 3,
    iterations: Annotated[int, typer.Option(help="N: CEM iterations.")] = 4,
    shrink: Annotated[bool, typer.Option(help="Plan only the steps left until T (see README).")] = True,
    init: Annotated[
        str, typer.Option(help="First CEM samples: posterior (the labeled latents' spread) | prior (N(0, I)).")
    ] = "posterior",
    project: Annotated[
        bool, typer.Option(help="Roll out the latent of the action to be executed (see README).")
    ] = True,
    cost: Annotated[
        str, typer.Option(help="Cost features: encoder (the model's own) | pixels | vgg16:WEIGHTS_FILE.")
    ] = "encoder",
    plot: Annotated[
        Optional[Path], typer.Option(help="Evaluation mode: distance vs labeled sequences (paper Fig. 6 right).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "cpu",
) -> None:
    """Plan to a goal image with CEM in the learned action space and execute it in the reacher."""
    from clasp_cli import tasks
    from clasp_cli.servo import CEMConfig

    for name, value in [("steps", steps), ("horizon", horizon), ("samples", samples), ("iterations", iterations)]:
        if value <= 0:
            raise ClaspError(f"--{name} must be > 0, got {value}")
    if not 1 <= elites <= samples:
        raise ClaspError(f"--elites must be between 1 and --samples ({samples}), got {elites}")
    if init not in ("prior", "posterior"):
        raise ClaspError(f"--init must be prior or posterior, got {init!r}")
    cfg = CEMConfig(
        steps=steps,
        horizon=horizon,
        samples=samples,
        elites=elites,
        iterations=iterations,
        shrink=shrink,
        init=init,
        project=project,
        seed=seed,
    )
    if episodes is not None:
        if goal is not None or start is not None:
            raise ClaspError("--episodes evaluates on random episodes: give no --goal or --start")
        result = tasks.evaluate_servo(episodes, checkpoint, cfg, cost, device, plot)
        emit_json(result, json_out)
        typer.echo(result["markdown"], err=json_out is None)
        return
    if goal is None:
        raise ClaspError("give --goal (or --episodes N for the evaluation mode)")
    if checkpoint and len(checkpoint) > 1:
        raise ClaspError("one --checkpoint only, outside the --episodes evaluation mode")
    ckpt = checkpoint[0] if checkpoint else None
    emit_json(tasks.servo_files(goal, start, start_angle, ckpt, out, plan_out, cfg, cost, device, background), json_out)


@app.command("eval-angle")
@guarded
def eval_angle(
    source: Annotated[Path, typer.Argument(help="An image, a video, a folder of frames, or a dataset folder.")],
    truth: Annotated[
        Optional[Path], typer.Option(help="Labels JSON with the true angles (gen-data's preview/labels.json).")
    ] = None,
    method: Annotated[
        str, typer.Option(help="edges (the paper's) | color (robust to textured backgrounds).")
    ] = "edges",
    arm_length: Annotated[
        Optional[float], typer.Option(help="Arm length in pixels (default: from labels/dataset, else estimated).")
    ] = None,
    split: Annotated[str, typer.Option(help="Dataset split to measure.")] = "test",
    sequences: Annotated[Optional[int], typer.Option(help="Measure only the first N dataset sequences.")] = None,
    json_out: Annotated[Optional[Path], typer.Option("--json", help="Write the JSON here instead of stdout.")] = None,
) -> None:
    """Detect the absolute arm angle of every frame (paper Appendix F); with truth, its error."""
    from clasp_cli.eval.measure import measure_angles

    emit_json(measure_angles(source, truth, method, arm_length, split, sequences), json_out)


if __name__ == "__main__":
    app()

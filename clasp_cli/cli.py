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
    """Write JSON to `path` atomically, or to stdout."""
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
    dataset: Annotated[str, typer.Option(help="Which dataset to simulate (only 'reacher').")] = "reacher",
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
    from clasp_cli.data.generate import GenConfig, generate

    if dataset != "reacher":
        raise ClaspError(
            f"gen-data simulates only the reacher (got --dataset {dataset!r}); BAIR is read from its files"
        )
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


def _not_built(name: str, issue: str) -> None:
    @app.command(
        name,
        help=f"{issue} (not built yet).",
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    )
    def _stub(ctx: typer.Context) -> None:
        fail(f"'clasp {name}' is not built yet")


for _name, _help in [
    ("train", "Train the CLASP video model (or its baselines) on unlabeled video"),
    ("fit-map", "Ground the latent space: fit u->z and z->u maps on a few labeled sequences"),
    ("transplant", "Transplant the motion of a donor video onto a recipient image"),
    ("predict", "Predict the video that an action sequence produces"),
    ("servo", "Plan to a goal image with CEM in the learned action space"),
]:
    _not_built(_name, _help)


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

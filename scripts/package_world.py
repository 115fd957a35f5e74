"""Package the checkpoints of a world clasp did not draw (PushT, DeepMind Control's reacher-easy
and finger-turn_easy) and measure their tables.

python scripts/package_world.py --world pusht|dmc|dmc-finger --data DATA --clasp RUN --baseline RUN --supervised RUN \
    [--semi RUN --command-train-semi "clasp train ... --labeled-in-training N"] \
    --maps MAPS_DIR --command-data "clasp gen-data --dataset WORLD ..." --command-train "clasp train ..."

- copies each run's last checkpoint into checkpoints/PREFIX-{clasp,baseline,supervised} (no
  optimizer; PREFIX pusht, dmc-reacher or dmc-finger), and a semi-supervised clasp run, where one is given,
  into checkpoints/PREFIX-semi; a kind given its packaged checkpoint instead of a run folder keeps
  it, with the training record and command of its metrics.json (a run folder lost with its
  machine; `--machine KIND=TEXT` and `--trained KIND=COMMAND` say how and by what it trained
  where that record does not; `--trained` also names the command of a run trained with other
  flags than `--command-train`);
- fits the 100-episode maps (500 clips) of the latent checkpoints into them, and 10-
  and all-episode maps of the clasp one into MAPS_DIR (not shipped), for the label-efficiency rows;
- measures prediction (`clasp predict --dataset WORLD`, with a strip of true and predicted frames
  in docs/figures/), transplant and the probes of z (`clasp transplant --dataset WORLD`, with the
  PCA figure and a strip in docs/figures/) and servoing (`clasp servo --dataset WORLD --episodes`),
  and writes them into each metrics.json.
"""

import argparse
import json
import shutil
from pathlib import Path

from package_prediction import CKPTS, ROOT, clasp, copy_run, fit_into

CLIPS_PER_EPISODE = 5  # 100-frame episodes in 20-frame clips
FIGURES = ROOT / "docs" / "figures"
# Per world: the checkpoints' prefix, the label-efficiency rows (episodes: 10, 100, all of the
# training split), the models servo is measured for, its control steps (None: the default), and
# the --dataset (and DeepMind Control's --task) the commands take.
DMC = {"labels": (10, 100, 500), "servo": ("baseline", "clasp", "supervised"), "steps": 10, "dataset": "dmc"}
WORLDS = {
    "pusht": {
        "prefix": "pusht",
        "labels": (10, 100, 900),
        "servo": ("clasp", "supervised"),
        "steps": None,
        "dataset": "pusht",
        "task": (),
    },
    "dmc": {**DMC, "prefix": "dmc-reacher", "task": ()},
    "dmc-finger": {**DMC, "prefix": "dmc-finger", "task": ("--task", "finger-turn_easy")},
}


def kept(ckpt: Path, kind: str) -> tuple[dict, str | None]:
    """A packaged checkpoint kept as it is: its training record and command from its metrics.json
    (its run folder may be gone with the machine that trained it)."""
    old = json.loads((ckpt / "metrics.json").read_text()) if (ckpt / "metrics.json").is_file() else {}
    step = json.loads((ckpt / "config.json").read_text())["step"]
    record = {"steps": step, "train_wall_s": None, "machine": "(its run folder is not at hand)"}
    record.update({k: old[k] for k in ("steps", "train_wall_s", "steps_per_s", "machine", "last_log") if k in old})
    train = old.get("commands", {}).get("train")
    model = "clasp" if kind == "semi" else kind
    return record, train and train.replace("--model KIND", f"--model {model}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", choices=sorted(WORLDS), default="pusht")
    ap.add_argument("--data", type=Path, required=True)
    for kind in ("clasp", "baseline", "supervised"):
        ap.add_argument(
            f"--{kind}", type=Path, required=True, help=f"run folder of the {kind} model, or its checkpoint"
        )
    ap.add_argument("--semi", type=Path, help="run folder of a semi-supervised clasp (--labeled-in-training)")
    ap.add_argument("--command-train-semi", help="the semi-supervised run's training command (with --semi)")
    ap.add_argument("--maps", type=Path, required=True, help="folder for the 10- and all-episode map copies")
    ap.add_argument("--episodes", type=int, default=50, help="servo episodes")
    ap.add_argument("--beside", default="the three runs side by side on the 2 cores (AMD EPYC)",
                    help="how the runs shared the machine")  # fmt: skip
    ap.add_argument("--machine", action="append", default=[], metavar="KIND=TEXT",
                    help="how a checkpoint kept as it is was trained, where its record says otherwise")  # fmt: skip
    ap.add_argument("--trained", action="append", default=[], metavar="KIND=COMMAND",
                    help="the command that trained a checkpoint: one kept as it is, where its record says otherwise, "
                         "or a run folder trained with other flags than --command-train")  # fmt: skip
    ap.add_argument("--command-data", required=True)
    ap.add_argument("--command-train", required=True)
    args = ap.parse_args()
    if bool(args.semi) != bool(args.command_train_semi):
        ap.error("--semi and --command-train-semi go together")
    semi = ("semi",) if args.semi else ()  # the semi-supervised checkpoint, where one is given
    kinds = ("clasp", "baseline", "supervised", *semi)
    latent = [k for k in kinds if k != "supervised"]
    world = WORLDS[args.world]
    prefix, labels = world["prefix"], world["labels"]
    data = str(args.data)
    beside = args.beside
    machines = dict(m.split("=", 1) for m in args.machine)
    commanded = dict(m.split("=", 1) for m in args.trained)
    info, trained = {}, {}
    for kind in kinds:
        given, name = getattr(args, kind), f"{prefix}-{kind}"
        if given.resolve() == (CKPTS / name).resolve():
            info[kind], trained[kind] = kept(given, kind)
            info[kind]["machine"] = machines.get(kind, info[kind]["machine"])
            trained[kind] = commanded.get(kind, trained[kind])
            (given / "metrics.json").unlink(missing_ok=True)
            continue
        run = copy_run(given, name, args.data)
        info[kind] = {**run, "machine": f"{run['machine']}; {beside}"}
        trained[kind] = commanded.get(kind)  # a run of other flags than --command-train's
    fits = {kind: fit_into(f"{prefix}-{kind}", data, str(100 * CLIPS_PER_EPISODE)) for kind in latent}
    args.maps.mkdir(parents=True, exist_ok=True)
    mapped = {100: str(CKPTS / f"{prefix}-clasp")}
    for n in (labels[0], labels[2]):
        out = args.maps / f"{prefix}-clasp-{n}"
        if out.exists():
            shutil.rmtree(out)
        clasp("fit-map", "--checkpoint", mapped[100], "--data", data, "--labeled", str(n * CLIPS_PER_EPISODE),
              "--out", str(out))  # fmt: skip
        mapped[n] = str(out)
    # the tables' rows in this order: the baseline, CLASP, the semi-supervised one, the supervised one
    names = {k: str(CKPTS / f"{prefix}-{k}") for k in ("baseline", "clasp", "semi", "supervised") if k in kinds}
    ckpts = [a for c in names.values() for a in ("--checkpoint", c)]
    latent_ckpts = [a for k, c in names.items() if k != "supervised" for a in ("--checkpoint", c)]
    servo_ckpts = [a for k, c in names.items() if k in (*world["servo"], *semi) for a in ("--checkpoint", c)]
    steps = ["--control-steps", str(world["steps"])] if world["steps"] else []
    figure = {what: str(FIGURES / f"{args.world}-{what}.png") for what in ("prediction", "pca", "transplant")}
    FIGURES.mkdir(parents=True, exist_ok=True)
    dataset, task = world["dataset"], world["task"]
    on = ("--dataset", dataset, "--data", data)
    results = {
        "prediction": clasp("predict", *on, *ckpts, "--strip", figure["prediction"], "--force"),
        "label_efficiency": clasp("predict", *on, *[a for n in labels for a in ("--checkpoint", mapped[n])]),
        # --force: the figures of the checkpoints these replace
        "transplant": clasp(
            "transplant",
            *on,
            "--sequences",
            "300",
            *latent_ckpts,
            "--plot",
            figure["pca"],
            "--strip",
            figure["transplant"],
            "--force",
        ),  # fmt: skip
        "servo": clasp("servo", "--dataset", dataset, *task, "--episodes", str(args.episodes), *steps, *servo_ckpts),
    }
    n_all = labels[2] * CLIPS_PER_EPISODE
    commands = {
        "data": args.command_data,
        # the command as given when it names --model KIND itself (else run as typed it would say it twice)
        "train": args.command_train if "--model KIND" in args.command_train else f"{args.command_train} --model KIND",
        "prediction": f"clasp predict --dataset {dataset} --data DATA --strip prediction.png",
        "label_efficiency": f"clasp predict --dataset {dataset} --data DATA --checkpoint MAP_{labels[0]} --checkpoint "
        f"{prefix}-clasp --checkpoint MAP_{labels[2]} (maps: clasp fit-map --labeled "
        f"{labels[0] * CLIPS_PER_EPISODE} / {n_all} --out MAP_N)",
        "transplant": f"clasp transplant --dataset {dataset} --data DATA --sequences 300 --plot pca.png --strip strip.png",
        "servo": " ".join(["clasp servo --dataset", dataset, *task, "--episodes", str(args.episodes), *steps]),
    }
    for kind in kinds:
        name = f"{prefix}-{kind}"
        train = f"{args.command_train_semi} --model clasp" if kind == "semi" else commands["train"]
        train = (trained.get(kind) or train).replace("--model KIND", f"--model {kind}")
        metrics = {"checkpoint": name, **info[kind], **results, "commands": {**commands, "train": train}}
        if kind in fits:  # the supervised model has no map to fit
            fit_map = f"clasp fit-map --checkpoint checkpoints/{name} --data DATA --labeled {100 * CLIPS_PER_EPISODE}"
            metrics["commands"]["fit_map"] = fit_map
            metrics["map"] = {k: fits[kind][k] for k in ("labeled", "data", "heldout", "train_errors", "seconds")}
        (CKPTS / name / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    for what in ("prediction", "label_efficiency", "transplant", "servo"):
        print(f"## {what}\n\n{results[what]['markdown']}\n")


if __name__ == "__main__":
    main()

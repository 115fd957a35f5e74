"""Package the grounding and servoing checkpoints and measure Tables 1 and 2 on them.

python scripts/package_prediction.py --data DATA --fresh FRESH --supervised RUN --agrawal RUN \
    --command-data "..." --command-supervised "..." --command-agrawal "..."

- fits the 100-sequence action maps of checkpoints/reacher-clasp and reacher-baseline in place
  (`clasp fit-map --labeled 100` on DATA's training split);
- copies the labeled runs into checkpoints/reacher-supervised and reacher-agrawal (no optimizer);
- measures Table 1 (`clasp predict --data`, 1,000 test sequences, 5 conditioning frames, and 1 for
  the single-image path) on DATA and FRESH, and Table 2 (`clasp servo --episodes 200`), and writes
  them into each metrics.json under "prediction" and "servo".
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from clasp_cli.device import fast_bf16

ROOT = Path(__file__).resolve().parent.parent
CKPTS = ROOT / "checkpoints"
VIDEO = ("reacher-baseline", "reacher-clasp", "reacher-supervised")
SERVO = ("reacher-baseline", "reacher-clasp", "reacher-agrawal", "reacher-supervised")
SHARED_ROWS = ("Start State", "Random", "Start Position")


def clasp(*args: str) -> dict:
    cmd = [sys.executable, "-m", "clasp_cli.cli", *args]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def fit_into(name: str, data: str, labeled: str = "100") -> dict:
    """Fit a map for a checkpoint being packaged: `clasp fit-map` never writes into checkpoints/,
    so it fits into a scratch copy, and the map files are moved in here, deliberately."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / name
        doc = clasp(
            "fit-map", "--checkpoint", str(CKPTS / name), "--data", data, "--labeled", labeled, "--out", str(out)
        )
        for f in ("map.json", "map.safetensors"):
            shutil.copy(out / f, CKPTS / name / f)
    return doc


def checkpoints(names: tuple[str, ...]) -> list[str]:
    return [a for n in names for a in ("--checkpoint", str(CKPTS / n))]


def train_wall_s(log: list[dict]) -> float:
    """A run's training time over all its segments: each resume starts its clock at 0 again."""
    total, last = 0.0, 0.0
    for record in log:
        if "wall_s" not in record:
            continue
        if record["wall_s"] < last:  # a resumed segment
            total += last
        last = record["wall_s"]
    return round(total + last, 1)


def portable(config: dict) -> dict:
    """A run's config as it ships: its data named by what identifies it (the folder's name, digest,
    counts, split), not by the folders of the machine that trained it."""
    data = {k: v for k, v in config["data"].items() if k != "cache"}
    data["root"] = Path(data["root"]).name
    if "action_range" in data:  # runs older than its rounding carry float32 noise
        data["action_range"] = [[round(v, 6) for v in b] for b in data["action_range"]]
    return {**config, "data": data}


def copy_run(run: Path, name: str, data: Path) -> dict:
    dst = CKPTS / name
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir()
    shutil.copy(run / "last" / "model.safetensors", dst / "model.safetensors")
    config = json.loads((run / "last" / "config.json").read_text())
    if (data / "manifest.json").is_file():  # a reacher dataset: its checksum
        manifest = json.loads((data / "manifest.json").read_text())
        if config["data"]["sha256"] != manifest["checksums"]["sha256"]:
            sys.exit(f"{run} was not trained on {data}")
        config["data"].setdefault("counts", manifest["counts"])  # runs older than the field
    elif Path(config["data"]["root"]).resolve() != data.resolve():  # video clasp did not make: its folder
        sys.exit(f"{run} was not trained on {data}")
    elif (data / "meta" / "info.json").is_file():  # a LeRobot dataset: its frame rate (runs older than the field)
        config["data"].setdefault("fps", json.loads((data / "meta" / "info.json").read_text())["fps"])
    (dst / "config.json").write_text(json.dumps(portable(config), indent=2) + "\n")
    trainer = json.loads((run / "last" / "trainer.json").read_text())
    log = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    threads = config["train"]["threads"] or "default"
    return {
        "steps": trainer["step"],
        "train_wall_s": train_wall_s(log),
        "steps_per_s": log[-1]["steps_per_s"],
        # this machine's: a run folder is packaged on the machine that trained it
        "machine": f"{os.cpu_count()} CPU cores ({'AMX or AVX-512-BF16' if fast_bf16() else 'AVX2'}), "
        f"torch threads: {threads}, {config['train'].get('precision', 'fp32')}",
        "last_log": log[-1],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--fresh", type=Path, required=True)
    ap.add_argument("--supervised", type=Path, required=True, help="run folder of the supervised model")
    ap.add_argument("--agrawal", type=Path, required=True, help="run folder of the forward/inverse model")
    ap.add_argument("--command-data", required=True)
    ap.add_argument("--command-supervised", required=True)
    ap.add_argument("--command-agrawal", required=True)
    args = ap.parse_args()
    maps = {n: fit_into(n, str(args.data)) for n in VIDEO[:2]}
    trained = {
        "reacher-supervised": (copy_run(args.supervised, "reacher-supervised", args.data), args.command_supervised),
        "reacher-agrawal": (copy_run(args.agrawal, "reacher-agrawal", args.data), args.command_agrawal),
    }
    predict = ["predict", "--sequences", "1000", *checkpoints(VIDEO)]
    tables = {
        "prediction": {
            "test_split": clasp(*predict, "--data", str(args.data)),
            "test_split_single_image": clasp(*predict, "--data", str(args.data), "--cond", "1"),
            "fresh_data": clasp(*predict, "--data", str(args.fresh)),
        },
        "servo": {"episodes_200": clasp("servo", "--episodes", "200", *checkpoints(SERVO))},
    }
    commands = {
        "prediction": "clasp predict --data DATA --sequences 1000 [--cond 1] --checkpoint checkpoints/reacher-baseline "
        "--checkpoint checkpoints/reacher-clasp --checkpoint checkpoints/reacher-supervised",
        "servo": "clasp servo --episodes 200 --checkpoint checkpoints/reacher-baseline --checkpoint "
        "checkpoints/reacher-clasp --checkpoint checkpoints/reacher-agrawal --checkpoint checkpoints/reacher-supervised",
    }
    for name in SERVO:
        path = CKPTS / name
        metrics = json.loads((path / "metrics.json").read_text()) if (path / "metrics.json").is_file() else {}
        metrics.setdefault("checkpoint", name)
        metrics.setdefault("commands", {})
        if name in trained:
            info, command = trained[name]
            metrics.update(info)
            metrics["commands"].update(data=args.command_data, train=command)
        else:
            metrics["map"] = {k: maps[name][k] for k in ("labeled", "heldout", "train_errors", "seconds")}
            metrics["commands"]["fit_map"] = f"clasp fit-map --checkpoint checkpoints/{name} --data DATA --labeled 100"
        for table, results in tables.items():
            measured = {
                where: [r for r in res["rows"] if r["row"] in (name, *SHARED_ROWS)]
                for where, res in results.items()
                if any(r["row"] == name for r in res["rows"])
            }
            if measured:
                metrics[table] = measured
                metrics["commands"][table] = commands[table]
        (path / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    for table, results in tables.items():
        for where, res in results.items():
            print(f"## {table}: {where}\n\n{res['markdown']}\n")


if __name__ == "__main__":
    main()

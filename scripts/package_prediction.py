"""Package the grounding issue's checkpoints and measure Table 1 on them.

python scripts/package_prediction.py --data DATA --fresh FRESH --supervised RUN --command-supervised "..."

- fits the 100-sequence action maps of checkpoints/reacher-clasp and reacher-baseline in place
  (`clasp fit-map --labeled 100` on DATA's training split);
- copies the supervised run into checkpoints/reacher-supervised (no optimizer state);
- measures Table 1 (`clasp predict --data`, 1,000 test sequences, 5 conditioning frames, and 1
  for the single-image path) on DATA and on FRESH, and writes it into each metrics.json
  under "prediction".
"""

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CKPTS = ROOT / "checkpoints"
NAMES = ("reacher-baseline", "reacher-clasp", "reacher-supervised")


def clasp(*args: str) -> dict:
    cmd = [sys.executable, "-m", "clasp_cli.cli", *args]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def table(data: Path, cond: int) -> dict:
    args = ["predict", "--data", str(data), "--sequences", "1000", "--cond", str(cond)]
    for name in NAMES:
        args += ["--checkpoint", str(CKPTS / name)]
    return clasp(*args)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--fresh", type=Path, required=True)
    ap.add_argument("--supervised", type=Path, required=True, help="run folder of the supervised model")
    ap.add_argument("--command-supervised", required=True)
    ap.add_argument("--command-data", required=True)
    args = ap.parse_args()
    maps = {}
    for name in NAMES[:2]:
        maps[name] = clasp("fit-map", "--checkpoint", str(CKPTS / name), "--data", str(args.data), "--labeled", "100")
    dst = CKPTS / "reacher-supervised"
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir()
    for f in ("config.json", "model.safetensors"):
        shutil.copy(args.supervised / "last" / f, dst / f)
    trainer = json.loads((args.supervised / "last" / "trainer.json").read_text())
    log = [json.loads(line) for line in (args.supervised / "metrics.jsonl").read_text().splitlines()]
    results = {
        "test_split": table(args.data, 5),
        "test_split_single_image": table(args.data, 1),
        "fresh_data": table(args.fresh, 5),
    }
    command = (
        "clasp predict --data DATA --sequences 1000 [--cond 1] --checkpoint checkpoints/reacher-baseline "
        "--checkpoint checkpoints/reacher-clasp --checkpoint checkpoints/reacher-supervised"
    )
    for name in NAMES:
        path = CKPTS / name / "metrics.json"
        metrics = json.loads(path.read_text()) if path.is_file() else {"checkpoint": name}
        if name == "reacher-supervised":
            metrics.update(
                steps=trainer["step"],
                train_wall_s=log[-1]["wall_s"],
                steps_per_s=log[-1]["steps_per_s"],
                machine="2 CPU cores (AVX2), two torch threads",
                commands={"data": args.command_data, "train": args.command_supervised},
            )
        else:
            metrics["map"] = {k: maps[name][k] for k in ("labeled", "heldout", "train_errors", "seconds")}
            metrics["commands"]["fit_map"] = f"clasp fit-map --checkpoint checkpoints/{name} --data DATA --labeled 100"
        metrics["prediction"] = {
            where: {"rows": [r for r in res["rows"] if r["row"] in (name, "Start State", "Random")]}
            for where, res in results.items()
        }
        metrics["commands"]["predict"] = command
        path.write_text(json.dumps(metrics, indent=2) + "\n")
    for where, res in results.items():
        print(f"## {where}\n\n{res['markdown']}\n")


if __name__ == "__main__":
    main()

"""Package a variant's CLASP checkpoint and measure its rows of Tables 1–4 and its transplants.

python scripts/package_variants.py --variant backgrounds --run RUN --data DATA --maps MAPS_DIR \
    [--map-data LABELED] --command-data "clasp gen-data ..." --command-train "clasp train ..."

- copies RUN/last into checkpoints/reacher-VARIANT-clasp (no optimizer state) and fits its
  100-sequence map into it (through a scratch copy: fit-map never writes into checkpoints/); fits 1,000- and 10,000-sequence maps into MAPS_DIR (not shipped);
  the maps are fit on LABELED's training split (default DATA): for agents, labeled sequences of the
  agent the model is tested on (the paper, App. G.2), i.e. the plain reacher's held-out arm;
- Table 1 (`clasp predict --data DATA --sequences 1000`) and Table 2 (`clasp servo --episodes 200`,
  the held-out scene of the variant) for the three label counts;
- transplants (`clasp transplant --data DATA --sequences 200`): test donors onto test recipients
  (other backgrounds), and for agents also training donors (72 other arm shapes) onto the held-out arm;
- writes all of it into the checkpoint's metrics.json and prints the markdown tables.
"""

import argparse
import json
from pathlib import Path

from package_prediction import CKPTS, clasp, copy_run, fit_into

LABELS = (100, 1000, 10000)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", choices=("backgrounds", "agents"), required=True)
    ap.add_argument("--run", type=Path, required=True, help="run folder of the CLASP model trained on DATA")
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--maps", type=Path, required=True, help="folder for the 1,000/10,000-sequence map copies")
    ap.add_argument("--map-data", type=Path, default=None, help="labeled sequences the maps are fit on")
    ap.add_argument("--command-data", required=True)
    ap.add_argument("--command-train", required=True)
    args = ap.parse_args()
    name = f"reacher-{args.variant}-clasp"
    path = CKPTS / name
    info = copy_run(args.run, name, args.data)
    labeled = str(args.map_data or args.data)
    fits = {100: fit_into(name, labeled)}
    mapped = {100: str(path)}
    args.maps.mkdir(parents=True, exist_ok=True)
    for n in LABELS[1:]:
        out = args.maps / f"{args.variant}-{n}"
        fits[n] = clasp("fit-map", "--checkpoint", str(path), "--data", labeled, "--labeled", str(n), "--out", str(out))
        mapped[n] = str(out)
    ckpts = [a for n in LABELS for a in ("--checkpoint", mapped[n])]
    data = str(args.data)
    results = {
        "prediction": clasp("predict", "--data", data, "--sequences", "1000", *ckpts),
        "servo": clasp("servo", "--episodes", "200", *ckpts),
        "transplant": {
            "test_donors": clasp("transplant", "--data", data, "--sequences", "200", "--checkpoint", str(path))
        },
    }
    if args.variant == "agents":
        results["transplant"]["train_donors"] = clasp(
            "transplant", "--data", data, "--sequences", "200", "--checkpoint", str(path), "--donors", "train"
        )
    metrics = {
        "checkpoint": name,
        "variant": args.variant,
        **info,
        "map": {k: fits[100][k] for k in ("labeled", "data", "heldout", "train_errors", "seconds")},
        "maps_by_labels": {str(n): {"heldout": fits[n]["heldout"], "seconds": fits[n]["seconds"]} for n in LABELS},
        **results,
        "commands": {
            "data": args.command_data,
            "train": args.command_train,
            "fit_map": f"clasp fit-map --checkpoint checkpoints/{name} --data {'LABELED' if args.map_data else 'DATA'} "
            "--labeled N [--out MAPS/N]",
            "prediction": "clasp predict --data DATA --sequences 1000 --checkpoint CKPT_100 --checkpoint CKPT_1000 "
            "--checkpoint CKPT_10000",
            "servo": "clasp servo --episodes 200 --checkpoint CKPT_100 --checkpoint CKPT_1000 --checkpoint CKPT_10000",
            "transplant": f"clasp transplant --data DATA --sequences 200 --checkpoint checkpoints/{name} [--donors train]",
        },
    }
    (path / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(f"## {name}: prediction\n\n{results['prediction']['markdown']}\n")
    print(f"## {name}: servo\n\n{results['servo']['markdown']}\n")
    for where, res in results["transplant"].items():
        tr = next(iter(res["models"].values()))["transplant"]
        print(f"transplant ({where}): {tr.get('mean')} ± {tr.get('std')} deg over {tr['frames']} frames")


if __name__ == "__main__":
    main()

"""How often PushT models draw the agent, against the training step.

python benchmarks/pusht_progress.py --data DIR --run NAME=RUN ... --out progress.png [--sequences 100]
    [--results progress.json] [--error-out error.png]

Each RUN folder holds copies of its checkpoint taken as it trained (`snap-STEP/`, copies of
`last/`). A supervised model is measured as `clasp predict --dataset pusht` measures it (the true
moves, 5 frames given, 10 predicted); a latent model (CLASP, the baseline) as `clasp transplant
--dataset pusht` does (a donor's z onto another clip's first frame), which needs no map. Prints
JSON, one point a snapshot: the share of predicted frames in which the detector finds the agent,
and the agent error (px); draws the first against the step (and, with `--error-out`, the second).
With `--results`, the points already there are kept and only new snapshots measured (run it as the
trainings go on).
"""

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import torch

from clasp_cli.eval.plots import efficiency_figure
from clasp_cli.eval.pusht_tables import evaluate_predict_pusht, evaluate_transplant_pusht
from clasp_cli.model.checkpoint import read_config


def measure(snap: Path, data: Path, n: int) -> dict:
    """One snapshot's agent-found share and error, the way its kind is measured."""
    supervised = read_config(snap)["model"]["kind"] == "supervised"
    if supervised:
        row = evaluate_predict_pusht(data, [str(snap)], n, 5, 10, "cpu")["rows"][-1]
    else:
        row = evaluate_transplant_pusht(data, [str(snap)], n, None, "cpu")["rows"][-1]
    return {
        "measured_by": "predict" if supervised else "transplant",
        "agent_found": round(1.0 - row["agent_lost"], 4),
        "error_px": row["mean"],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--run", action="append", required=True, help="NAME=RUN_FOLDER, one per model")
    ap.add_argument("--out", type=Path, required=True, help="the figure (PNG)")
    ap.add_argument("--sequences", type=int, default=100)
    ap.add_argument("--results", type=Path, help="JSON of earlier points, kept and updated")
    ap.add_argument("--error-out", type=Path, help="a second figure: the agent error (px) against the step")
    args = ap.parse_args()
    torch.set_num_threads(1)  # beside the trainings it measures
    done = json.loads(args.results.read_text())["runs"] if args.results and args.results.exists() else {}
    result: dict[str, list[dict]] = {name: list(points) for name, points in done.items()}  # runs not named too
    for spec in args.run:
        name, run = spec.split("=", 1)
        snaps = sorted(Path(run).glob("snap-*"), key=lambda p: int(p.name.split("-")[1]))
        result.setdefault(name, [])
        for snap in snaps:
            step = int(snap.name.split("-")[1])
            if step == 0 or any(p["step"] == step for p in result[name]):
                continue
            result[name].append({"step": step, **measure(snap, args.data, args.sequences)})
            result[name].sort(key=lambda p: p["step"])
            print(f"{name} step {step}: {result[name][-1]}", file=sys.stderr)
            if args.results:  # each point kept as it comes: a long run may be stopped
                args.results.write_text(json.dumps({"sequences": args.sequences, "runs": result}, indent=2) + "\n")

    def series(value: Callable[[dict], float]) -> dict[str, list[tuple[int, float, float]]]:
        return {
            f"{name} ({pts[0]['measured_by']})": [(p["step"], value(p), 0.0) for p in pts]
            for name, pts in result.items()
            if pts
        }

    found = series(lambda p: 100 * p["agent_found"])
    efficiency_figure(args.out, found, "agent found in predicted frames (%)", "training step", False, 100.0)
    if args.error_out:
        efficiency_figure(args.error_out, series(lambda p: p["error_px"]), "agent error (px)", "training step", False)
    doc = json.dumps({"sequences": args.sequences, "runs": result, "figure": str(args.out)}, indent=2)
    if args.results:
        args.results.write_text(doc + "\n")
    print(doc)


if __name__ == "__main__":
    main()

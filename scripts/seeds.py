"""Every reacher figure of the paper (Fig. 3, Tables 1-4) for runs of several seeds, as mean ± std.

python scripts/seeds.py --data DATA --run clasp=RUN --run clasp=RUN2 ... --run baseline=CKPT \
    --work DIR [--labels 100,1000,10000] [--pairs 200] [--sequences 1000] [--episodes 200] --out FILE.json

RUN is a run folder (its last/ is measured) or a checkpoint folder. Each gets its maps fitted into
new folders under DIR (`clasp fit-map --out`: nothing is written beside the checkpoint), then is
measured with the same commands as the packaged checkpoints: `clasp transplant --data` (Fig. 3, the
probes, composability), `clasp predict --data` (Tables 1, 3) and `clasp servo --episodes` (Tables 2,
4), once per label count. A run already measured (DIR/KIND-I/seed-metrics.json) is read, not
measured again. Writes every run's numbers and, per model, mean ± std over its seeds, and prints the
markdown table.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np


def clasp(*args: str) -> dict:
    # One thread: the measurements run beside training runs, where torch's spinning threads would
    # cost several times their work (docs/benchmarks.md, threads).
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "clasp_cli.cli", *args]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout)


def row(doc: dict, name: str) -> dict:
    return next(r for r in doc["rows"] if r["row"] == name)


def measure(run: Path, work: Path, data: Path, labels: list[int], pairs: int, sequences: int, episodes: int) -> dict:
    """Fig. 3 and Tables 1-4 of one run (or checkpoint) folder; its maps and numbers go to `work`."""
    done = work / "seed-metrics.json"
    if done.is_file():
        return json.loads(done.read_text())
    work.mkdir(parents=True, exist_ok=True)
    src = run / "last" if (run / "last").is_dir() else run
    config = json.loads((src / "config.json").read_text())
    steps = config.get("step") or json.loads((src / "metrics.json").read_text())["steps"]
    out: dict = {"run": str(run), "seed": config["train"]["seed"], "steps": steps}
    for n in labels:
        ckpt = work / f"map-{n}"
        if not (ckpt / "map.json").is_file():
            clasp("fit-map", "--checkpoint", str(src), "--data", str(data), "--labeled", str(n), "--out", str(ckpt))
        name = ckpt.name
        if n == labels[0]:
            tr = clasp("transplant", "--data", str(data), "--sequences", str(pairs), "--checkpoint", str(ckpt))
            m = tr["models"][next(iter(tr["models"]))]
            out.update(latent=m["latent"], probes=m["probes"], composability=m["composability"],
                       transplant=m["transplant"])  # fmt: skip
        pred = clasp("predict", "--data", str(data), "--sequences", str(sequences), "--checkpoint", str(ckpt))
        servo = clasp("servo", "--episodes", str(episodes), "--checkpoint", str(ckpt))
        out[f"predict_{n}"] = {k: row(pred, name)[k] for k in ("mean", "std")}
        out[f"servo_{n}"] = {k: row(servo, name)[k] for k in ("mean", "std", "ms_per_step")}
    done.write_text(json.dumps(out, indent=1) + "\n")
    return out


FIGURES = {  # name: how to read it from one run's numbers
    "PC1 share of z's variance": lambda m: m["latent"]["pca_var_ratio"][0],
    "|r| of PC1 with u": lambda m: m["latent"]["pc1_pearson_u"],
    "transplant (deg)": lambda m: m["transplant"]["mean"],
    "linear probe R² of u (means)": lambda m: m["probes"]["mean"]["u_linear"]["r2"],
    "linear probe R² of u (samples)": lambda m: m["probes"]["sample"]["u_linear"]["r2"],
    "leakage: linear R² of the pose (means)": lambda m: m["probes"]["mean"]["pose_linear"]["r2"],
    "leakage: k-NN R² of the pose (samples)": lambda m: m["probes"]["sample"]["pose_knn_r2"],
}


def summary(runs: dict[str, list[dict]], labels: list[int]) -> dict:
    figures = dict(FIGURES)
    for n in labels:
        figures[f"Table {1 if n == labels[0] else 3}: prediction, {n} labels (deg)"] = lambda m, n=n: m[f"predict_{n}"][
            "mean"
        ]
        figures[f"Table {2 if n == labels[0] else 4}: servo, {n} labels (deg)"] = lambda m, n=n: m[f"servo_{n}"]["mean"]
    out: dict = {}
    for fig, read in figures.items():
        out[fig] = {}
        for kind, ms in runs.items():
            v = np.array([read(m) for m in ms], np.float64)
            out[fig][kind] = {
                "mean": round(float(v.mean()), 4),
                "std": round(float(v.std(ddof=1)) if len(v) > 1 else 0.0, 4),
                "per_seed": [round(float(x), 4) for x in v],
            }
    return out


def markdown(table: dict, kinds: list[str]) -> str:
    lines = ["| figure | " + " | ".join(kinds) + " |", "|---|" + "---|" * len(kinds)]
    for fig, by_kind in table.items():
        cells = [f"{by_kind[k]['mean']:.3g} ± {by_kind[k]['std']:.2g}" for k in kinds]
        lines.append(f"| {fig} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--run", action="append", required=True, metavar="KIND=RUN")
    ap.add_argument("--labels", default="100,1000,10000")
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--sequences", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    labels = [int(n) for n in args.labels.split(",")]
    runs: dict[str, list[dict]] = {}
    for spec in args.run:
        kind, run = spec.split("=", 1)
        work = args.work / f"{kind}-{len(runs.get(kind, []))}"
        m = measure(Path(run), work, args.data, labels, args.pairs, args.sequences, args.episodes)
        runs.setdefault(kind, []).append(m)
        print(f"{kind} seed {m['seed']}: transplant {m['transplant']['mean']}", file=sys.stderr)
    table = summary(runs, labels)
    args.out.write_text(json.dumps({"runs": runs, "summary": table}, indent=1) + "\n")
    print(markdown(table, list(runs)))


if __name__ == "__main__":
    main()

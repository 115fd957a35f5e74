"""BAIR's prediction metric (paper Table 1): the relative end-effector error in pixels, from
annotated positions (the paper annotated them by hand; BAIR has no detector).

Annotation file, as `clasp predict --data BAIR --videos DIR` writes its template:
{
  "frames": "the last conditioning frame, then one per predicted frame",
  "sequences": {
    "<test index>": {
      "truth":     [[x, y], ...],          end-effector pixel positions in the true frames
      "<row name>": [[x, y] or null, ...]   the same frames of one model's prediction
    }
  }
}
The error of row r at step t is ‖(p_r[t] − p_r[0]) − (p_truth[t] − p_truth[0])‖: the predicted
change of position since the start, against the true one. Unannotated (null) frames are skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clasp_cli.errors import ClaspError, checked_numbers
from clasp_cli.eval.angle import per_step_mean
from clasp_cli.files import read_json


def _positions(value: object, where: str) -> np.ndarray:
    if not isinstance(value, list):
        raise ClaspError(f"{where}: expected a list of [x, y] positions")
    out = np.full((len(value), 2), np.nan)
    for t, p in enumerate(value):
        if p is None:
            continue
        if not (isinstance(p, list) and len(p) == 2 and all(isinstance(c, (int, float)) for c in p)):
            raise ClaspError(f"{where}: frame {t} is {p!r}, not [x, y] or null")
        out[t] = checked_numbers(p, f"{where}: frame {t}")
    return out


def read_annotations(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """{sequence: {row: (T, 2) positions, NaN where not annotated}}; a clear error on a bad file."""
    path = Path(path)
    doc = read_json(path, "annotations file")
    seqs = doc.get("sequences") if isinstance(doc, dict) else None
    if not isinstance(seqs, dict) or not seqs:
        raise ClaspError(f'annotations {path} need a non-empty "sequences" object (see README, BAIR)')
    out = {}
    for name, rows in seqs.items():
        if not isinstance(rows, dict) or "truth" not in rows:
            raise ClaspError(f'annotations {path}: sequence {name} has no "truth" positions')
        out[name] = {row: _positions(v, f"{path}: sequence {name}, {row}") for row, v in rows.items()}
        lengths = {len(v) for v in out[name].values()}
        if len(lengths) > 1:
            raise ClaspError(f"annotations {path}: sequence {name} has rows of different lengths {sorted(lengths)}")
    return out


def relative_errors(truth: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """(T, 2) true and predicted positions → (T-1,) relative errors in px (NaN where unannotated)."""
    moved_true = truth[1:] - truth[:1]
    moved_pred = pred[1:] - pred[:1]
    return np.linalg.norm(moved_pred - moved_true, axis=-1)


def endeffector_table(path: Path) -> dict:
    """Table 1's BAIR column from an annotation file: one row per annotated model."""
    ann = read_annotations(path)
    names = sorted({r for seq in ann.values() for r in seq if r != "truth"})
    if not names:
        raise ClaspError(f"annotations {path}: no model rows beside the truth")
    rows = []
    for name in names:
        errs = [relative_errors(seq["truth"], seq[name]) for seq in ann.values() if name in seq]
        e = np.concatenate(errs)
        e = e[~np.isnan(e)]
        if not e.size:
            rows.append({"row": name, "frames": 0})
            continue
        rows.append(
            {
                "row": name,
                "sequences": len(errs),
                "frames": int(e.size),
                "mean": round(float(e.mean()), 3),
                "std": round(float(e.std()), 3),
                "median": round(float(np.median(e)), 3),
                "per_step_mean": per_step_mean(np.stack([x for x in errs if len(x) == len(errs[0])])),
            }
        )
    lines = ["| Method | Rel. error [px] |", "|---|---|"]
    lines += [f"| {r['row']} | {r['mean']:.1f} ± {r['std']:.1f} |" for r in rows if r.get("frames")]
    return {
        "annotations": str(path),
        "metric": "relative end-effector error (px)",
        "rows": rows,
        "markdown": "\n".join(lines),
    }

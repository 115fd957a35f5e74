"""Labels JSON: the true angles (and actions) of images, videos and frame folders.

gen-data's preview and examples/ write it; `eval-angle --truth` reads it.
```
{"format": "clasp-labels", "version": 1, "image_size": 64,
 "items": {"seq_000.mp4": {"angles": [...], "actions": [...], "arm_length_px": 26.18}, ...}}
```
Keys are paths relative to the labels file.
"""

from __future__ import annotations

import json
from pathlib import Path

from clasp_cli.errors import ClaspError
from clasp_cli.files import read_json

FORMAT = "clasp-labels"


def write_labels(path: Path, items: dict[str, dict], image_size: int, **extra: str) -> None:
    """Write a labels JSON for `items` (key: path relative to the labels file); `extra` adds fields."""
    doc = {
        **extra,
        "format": FORMAT,
        "version": 1,
        "image_size": image_size,
        "angle_convention": "degrees, counter-clockwise as displayed, 0 = pointing right",
        "items": items,
    }
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def read_label(labels_path: Path, target: Path) -> dict:
    """The entry of `labels_path` that describes `target`; a single-entry file matches anything."""
    labels_path = Path(labels_path)
    doc = read_json(labels_path, "truth file")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("items"), dict):
        raise ClaspError(f"truth file {labels_path} is not a clasp labels file")
    items = doc["items"]
    target = Path(target)
    keys = [target.name]
    try:
        keys.insert(0, str(target.resolve().relative_to(labels_path.resolve().parent)))
    except ValueError:
        pass
    for k in keys:
        if k in items:
            return items[k]
    if len(items) == 1:
        return next(iter(items.values()))
    raise ClaspError(f"truth file {labels_path} has no entry for {target.name}")

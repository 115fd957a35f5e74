"""Regenerate examples/: start.png, goal.png, recipient.png, donor.mp4 and labels.json.

All four are rendered by `clasp gen-data` (plain variant, seed 2026): the donor is a 10-step
test sequence, the recipient another sequence's first frame, and the goal lies 5 actions after
the start (reachable within servo's T = 5 steps). Run: python examples/make_examples.py
"""

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from clasp_cli.data.labels import write_labels

HERE = Path(__file__).resolve().parent


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "clasp_cli.cli",
                "gen-data",
                "--out",
                str(data),
                "--train",
                "1",
                "--test",
                "3",
                "--seq-len",
                "11",
                "--preview",
                "3",
                "--seed",
                "2026",
                "--workers",
                "1",
                "--json",
                str(Path(tmp) / "g.json"),
            ],
            check=True,
        )
        preview = data / "preview"
        items = json.loads((preview / "labels.json").read_text())["items"]
        shutil.copy(preview / "seq_000.mp4", HERE / "donor.mp4")
        shutil.copy(preview / "seq_001" / "frame_00.png", HERE / "recipient.png")
        shutil.copy(preview / "seq_002" / "frame_00.png", HERE / "start.png")
        shutil.copy(preview / "seq_002" / "frame_05.png", HERE / "goal.png")
        donor, start = items["seq_000.mp4"], items["seq_002"]
        labels = {
            "donor.mp4": donor,
            "recipient.png": items["seq_001/frame_00.png"],
            "start.png": items["seq_002/frame_00.png"],
            # The actions that lead from start.png to goal.png: `clasp predict` input, servo's answer.
            "goal.png": {**items["seq_002/frame_05.png"], "actions_from_start": start["actions"][:5]},
        }
        note = "goal.png is 5 actions after start.png: " + ", ".join(f"{u:.2f}" for u in start["actions"][:5])
        write_labels(HERE / "labels.json", labels, 64, note=note)


if __name__ == "__main__":
    main()

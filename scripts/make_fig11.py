"""Fig. 11: transplants across scenes with the packaged variant checkpoints.

python scripts/make_fig11.py  →  docs/fig11-variants.png
Per variant two rows: the donor (examples/VARIANT/donor.mp4: another background, or a training
arm shape), then `clasp transplant` of its motion onto examples/VARIANT/recipient.png (another
held-out background, or the held-out arm), frame for frame.
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from clasp_cli.media import read_frames, write_image

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for variant in ("backgrounds", "agents"):
            folder = ROOT / "examples" / variant
            out = Path(tmp) / f"{variant}.mp4"
            cmd = [sys.executable, "-m", "clasp_cli.cli", "transplant", str(folder / "donor.mp4")]
            cmd += [str(folder / "recipient.png"), "--checkpoint", f"reacher-{variant}-clasp", "--out", str(out)]
            subprocess.run(cmd, check=True, capture_output=True)
            donor, result = read_frames(folder / "donor.mp4"), read_frames(out)
            rows += [np.concatenate(list(donor), axis=1), np.concatenate(list(result), axis=1)]
    gap = np.full((4, rows[0].shape[1], 3), 255, np.uint8)
    figure = np.concatenate([rows[0], rows[1], gap, gap, rows[2], rows[3]])
    write_image(
        ROOT / "docs" / "fig11-variants.png", cv2.resize(figure, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    )


if __name__ == "__main__":
    main()

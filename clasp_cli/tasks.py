"""What the CLI's model commands do, with files in and files out (the CLI only parses)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from clasp_cli.data.dataset import ReacherDataset
from clasp_cli.device import resolve_device
from clasp_cli.errors import ClaspError
from clasp_cli.eval.angle import detect_angles
from clasp_cli.eval.latent import latent_report
from clasp_cli.eval.plots import pca_figure
from clasp_cli.media import read_frames, write_video
from clasp_cli.model.checkpoint import load_model
from clasp_cli.model.clasp import CLASP
from clasp_cli.packaged import resolve_checkpoint
from clasp_cli.transplant import transplant, transplant_eval


def fit_size(frames: np.ndarray, size: int, what: str, notes: list[str]) -> np.ndarray:
    """Resize frames to the model's size (area interpolation), noting it for the user."""
    h, w = frames.shape[1:3]
    if (h, w) == (size, size):
        return frames
    notes.append(f"{what} resized from {w}x{h} to {size}x{size}")
    return np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in frames])


def load(checkpoint: str | Path | None, device: str) -> tuple[CLASP, Path]:
    """A model from a checkpoint path or packaged name."""
    path = resolve_checkpoint(checkpoint)
    model, _ = load_model(path, resolve_device(device))
    return model, path


def transplant_files(
    donor: Path, recipient: Path, checkpoint: str | None, out: Path, side_by_side: bool, device: str
) -> dict:
    """Transplant a donor video's motion onto a recipient; write the video, return its JSON."""
    model, path = load(checkpoint, device)
    size = model.cfg.image_size
    notes: list[str] = []
    d = fit_size(read_frames(donor), size, "donor", notes)
    if len(d) < 2:
        raise ClaspError(f"donor {donor} has {len(d)} frame; a motion needs at least 2")
    r = fit_size(read_frames(recipient), size, "recipient", notes)
    result = transplant(model, d[None], r[None])[0]
    video = np.concatenate([r[-1:], result])  # the recipient's starting frame, then one per donor step
    if side_by_side:
        video = np.concatenate([d, video], axis=2)
    write_video(out, video)
    angles = detect_angles(np.concatenate([r[-1:], result]))
    steps = [None if np.isnan(a) else round(float(a), 3) for a in (np.diff(angles) + 180) % 360 - 180]
    donor_angles = detect_angles(d)
    return {
        "checkpoint": str(path),
        "out": str(out),
        "frames": int(len(video)),
        "angles": [None if np.isnan(a) else round(float(a), 3) for a in angles],
        "rotation_per_step": steps,
        "donor_rotation_per_step": [
            None if np.isnan(a) else round(float(a), 3) for a in (np.diff(donor_angles) + 180) % 360 - 180
        ],
        "notes": notes,
    }


def evaluate_transplant(data: Path, checkpoints: list[str | None], n: int, plot: Path | None, device: str) -> dict:
    """The model issue's bars on a dataset's test split: latent structure and transplant error."""
    ds = ReacherDataset(data)
    test = ds.split("test")
    if n <= 0:
        raise ClaspError(f"--sequences must be > 0, got {n}")
    results, panels = {}, []
    for spec in checkpoints:
        model, path = load(spec, device)
        if model.cfg.image_size != ds.image_size:
            raise ClaspError(
                f"checkpoint {path} is for {model.cfg.image_size}px frames, the dataset has {ds.image_size}px"
            )
        rep, pcs, u = latent_report(model, test, n=1000)
        tr = transplant_eval(model, test, n=n, steps=min(10, ds.seq_len - 1))
        name = path.parent.name if path.name == "last" else path.name  # a run folder's last/
        results[name] = {"checkpoint": str(path), "composable": model.cfg.composable, "latent": rep, "transplant": tr}
        panels.append((f"{name}: PC1 {rep['pca_var_ratio'][0]:.0%} var, |r| with u {rep['pc1_pearson_u']:.2f}", pcs, u))
    if plot is not None:
        lo, hi = ds.manifest["action_range_deg"]
        pca_figure(plot, panels, (lo, hi))
    return {
        "data": str(data),
        "split": "test",
        "sequences": n,
        "models": results,
        **({"plot": str(plot)} if plot else {}),
    }

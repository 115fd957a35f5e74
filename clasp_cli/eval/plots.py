"""Figures drawn with OpenCV (no plotting library needed): the latent PCA scatter of Fig. 3."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from clasp_cli.media import write_image


def _panel(x: np.ndarray, y: np.ndarray, c: np.ndarray, title: str, size: int = 360) -> np.ndarray:
    img = np.full((size, size, 3), 255, np.uint8)
    pad = 30

    def scale(v: np.ndarray) -> np.ndarray:
        lo, hi = np.percentile(v, 0.5), np.percentile(v, 99.5)
        return (np.clip((v - lo) / max(hi - lo, 1e-9), 0, 1) * (size - 2 * pad) + pad).astype(int)

    px, py = scale(x), size - scale(y)
    colors = cv2.applyColorMap(np.clip(c * 255, 0, 255).astype(np.uint8)[:, None], cv2.COLORMAP_VIRIDIS)[:, 0]
    for i in np.argsort(c):
        cv2.circle(img, (int(px[i]), int(py[i])), 3, tuple(int(v) for v in colors[i]), -1, cv2.LINE_AA)
    cv2.rectangle(img, (pad - 8, pad - 8), (size - pad + 8, size - pad + 8), (0, 0, 0), 1)
    cv2.putText(img, title, (pad - 8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "PC1", (size // 2 - 12, size - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "PC2", (2, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img[..., ::-1]  # BGR drawing → RGB


def pca_figure(path: Path, panels: list[tuple[str, np.ndarray, np.ndarray]], u_range: tuple[float, float]) -> None:
    """Side-by-side PCA scatters (title, pcs (n, 2), u (n,)) coloured by the true action, with a colour bar."""
    lo, hi = u_range
    imgs = [_panel(p[:, 0], p[:, 1], (u - lo) / max(hi - lo, 1e-9), title) for title, p, u in panels]
    row = np.concatenate(imgs, axis=1)
    bar = np.full((40, row.shape[1], 3), 255, np.uint8)
    ramp = cv2.applyColorMap(np.linspace(0, 255, 256).astype(np.uint8)[None], cv2.COLORMAP_VIRIDIS)[0, :, ::-1]
    w = min(300, row.shape[1] - 100)
    bar[10:22, 50 : 50 + w] = cv2.resize(ramp[None], (w, 1))[0]
    bar_bgr = np.ascontiguousarray(bar[..., ::-1])
    cv2.putText(bar_bgr, f"{lo:g} deg", (5, 36), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        bar_bgr,
        f"{hi:g} deg  (true action u)",
        (50 + w - 20, 36),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    write_image(path, np.concatenate([row, bar_bgr[..., ::-1]], axis=0))

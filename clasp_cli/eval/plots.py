"""Figures drawn with OpenCV (no plotting library needed): the latent PCA scatter of Fig. 3."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from clasp_cli.media import put_text, write_image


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
    put_text(img, title, (pad - 8, 20), size - pad, 0.5)
    cv2.putText(img, "PC1", (size // 2 - 12, size - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "PC2", (2, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img[..., ::-1]  # BGR drawing → RGB


def pca_figure(
    path: Path, panels: list[tuple[str, np.ndarray, np.ndarray]], u_range: tuple[float, float], unit: str = "deg"
) -> None:
    """Side-by-side PCA scatters (title, pcs (n, 2), u (n,)) coloured by the true action, with a colour bar."""
    lo, hi = u_range
    imgs = [_panel(p[:, 0], p[:, 1], (u - lo) / max(hi - lo, 1e-9), title) for title, p, u in panels]
    row = np.concatenate(imgs, axis=1)
    bar = np.full((40, row.shape[1], 3), 255, np.uint8)
    ramp = cv2.applyColorMap(np.linspace(0, 255, 256).astype(np.uint8)[None], cv2.COLORMAP_VIRIDIS)[0, :, ::-1]
    w = min(300, row.shape[1] - 100)
    bar[10:22, 50 : 50 + w] = cv2.resize(ramp[None], (w, 1))[0]
    put_text(bar, f"{lo:.3g} {unit}", (5, 36), 90, 0.4)
    put_text(bar, f"{hi:.3g} {unit}", (50 + w - 30, 36), 90, 0.4)
    label = "colour: the true action u"
    put_text(bar, label, (60 + w, 20), row.shape[1] - 70 - w, 0.4)
    write_image(path, np.concatenate([row, bar], axis=0))


def _round_ticks(lo: float, hi: float) -> list[float]:
    """Ticks at round values (1, 2 or 5 × a power of ten apart) from lo to hi: points' own values
    crowd where they are close (steps 110, 131, 147)."""
    raw = max(hi - lo, 1e-9) / 5
    unit = 10 ** np.floor(np.log10(raw))
    step = next(m * unit for m in (1, 2, 5, 10) if m * unit >= raw)
    return [float(v) for v in np.arange(np.ceil(lo / step) * step, hi + step * 1e-6, step)]


def efficiency_figure(
    path: Path,
    series: dict[str, list[tuple[int, float, float]]],
    ylabel: str,
    xlabel: str = "labeled training sequences",
    log_x: bool = True,
    y_max: float | None = None,
) -> None:
    """Fig. 6 right: mean ± std of an error against the number of labeled sequences (log x), one
    line per method. `series` maps a method to (x, mean, std) points; with `log_x` False and an
    `xlabel`, any quantity against any count (a measure against the training step)."""
    w, h, pad = 560, 380, 60
    img = np.full((h, w, 3), 255, np.uint8)  # drawn in BGR
    points = [p for pts in series.values() for p in pts]
    scale = np.log10 if log_x else np.asarray
    xs = scale(np.array([p[0] for p in points], np.float64))
    margin = 0.2 if log_x else 0.05 * (xs.max() - xs.min() or 1.0)
    x_lo, x_hi = xs.min() - margin, xs.max() + margin
    y_hi = y_max or max(p[1] + p[2] for p in points) * 1.1 or 1.0

    def to_px(n: float, y: float) -> tuple[int, int]:
        x = pad + (scale(np.float64(n)) - x_lo) / (x_hi - x_lo) * (w - 2 * pad)
        return int(x), int(h - pad - min(y, y_hi) / y_hi * (h - 2 * pad))

    cv2.rectangle(img, (pad, pad), (w - pad, h - pad), (0, 0, 0), 1)
    for n in sorted({p[0] for p in points}) if log_x else _round_ticks(xs.min(), xs.max()):
        x, _ = to_px(n, 0)
        cv2.putText(img, f"{n:g}", (x - 15, h - pad + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        _, y = to_px(points[0][0], frac * y_hi)
        cv2.putText(img, f"{frac * y_hi:.1f}", (8, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    put_text(img, xlabel, (w // 2 - 90, h - 15), w // 2 + 80, 0.45)
    cv2.putText(img, ylabel, (pad, pad - 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    colors = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148)]
    # the legend goes at the right, at the height the lines cross least (the top on a tie)
    lines = [[to_px(n, m) for n, m, _ in sorted(pts)] for pts in series.values()]
    widest = max(cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0] for name in series)
    tall = 18 * len(series) + 8
    top = pad + 6
    bottom = h - pad - tall - 4

    def crossings(y0: int) -> int:
        box_x = w - pad - 8 - widest
        hits = 0
        for px in lines:
            for a, b in zip(px, px[1:] or px, strict=False):
                for t in np.linspace(0.0, 1.0, 20):
                    x, y = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
                    hits += box_x <= x and y0 <= y <= y0 + tall
        return hits

    legend_y = min(range(top, max(top, bottom) + 1, 6), key=crossings)
    for i, (name, pts) in enumerate(series.items()):
        c = colors[i % len(colors)]
        pts = sorted(pts)
        px = [to_px(n, m) for n, m, _ in pts]
        for (n, m, s), (x, y) in zip(pts, px, strict=True):
            cv2.line(img, (x, to_px(n, max(m - s, 0.0))[1]), (x, to_px(n, m + s)[1]), c, 1, cv2.LINE_AA)
            cv2.circle(img, (x, y), 4, c, -1, cv2.LINE_AA)
        for a, b in zip(px, px[1:], strict=False):
            cv2.line(img, a, b, c, 2, cv2.LINE_AA)
        text_w = cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0]
        x0 = max(pad + 5, w - pad - 8 - text_w)  # inside the frame, right-aligned
        cv2.putText(img, name, (x0, legend_y + 14 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv2.LINE_AA)
    write_image(path, img[..., ::-1])

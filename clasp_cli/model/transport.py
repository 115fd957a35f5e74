"""A term beside the reconstruction that prices where each colour is drawn: the sliced
1-Wasserstein distance between a colour kind's pixels in a predicted frame and in the true one.

A pixel loss pays twice for a thin part drawn a pixel beside its place (where it is drawn, and
where it should be) and once for leaving it out, so under any doubt about its place it is left
out or drawn as a haze. A transport distance pays for a part drawn d px off about d, and for a
haze or a scatter of dots the distance its mass has to travel, so drawing the part whole near its
place is the cheaper answer. Unlike a Gaussian fitted to each kind's pixels (an experiment that was
gamed by a lattice of dots of the right spread, docs/dmc.md), the sliced distance sees the
shape: it is 0 only where every projection of the two kinds' pixels agrees."""

from __future__ import annotations

import math
from functools import lru_cache

import torch

from clasp_cli.model.motion import KIND_PRESENT, colour_distances

DIRECTIONS = 8  # projections, every 22.5°: a 2-px link at any angle is thin in some of them
CELLS = 32  # the kinds' masses are summed into CELLS × CELLS cells first: the cost a step stays that of 32 px
LEVELS = 32  # quantiles compared per projection
MIN_MASS = 1.0  # px: a kind drawn fainter than this is compared by the part of it there is
# A pixel's share of each kind is a softmax of its squared colour distances over 2σ², σ this times
# the distance from the kind to the nearest other: a floor pixel gives another kind 0.0003 of itself.
SHARE_WIDTH = 1 / 4


def kind_shares(frames: torch.Tensor, colours: torch.Tensor) -> torch.Tensor:
    """Each pixel's share of each colour kind, (N, K, S²) row-major, summing to 1 over the kinds,
    of frames (N, 3, S, S) on [0, 1]; `colours` (K, 3) on [0, 1]. A pixel blended between two kinds
    (a part moved by a fraction of a pixel) splits itself between them, so a part's mass is kept as
    it moves: motion.kind_members, made for reading the kinds' centres, is not."""
    colours = colours.to(frames.device, torch.float32)
    others = torch.cdist(colours, colours) + torch.eye(len(colours), device=frames.device) * 1e9
    sigma = SHARE_WIDTH * others.amin(1).clamp(1e-3, 1.0)  # (K,)
    d2 = colour_distances(frames.float().flatten(2), colours)  # (N, K, S²)
    return torch.softmax(-d2 / (2 * sigma[None, :, None] ** 2), dim=1)


@lru_cache(maxsize=8)
def _projection(device: str) -> tuple[torch.Tensor, int]:
    """A (DIRECTIONS·bins, CELLS²) matrix that spreads each cell's mass, row-major, over the
    1-cell bins of its place projected on each direction (linearly between the two nearest bins),
    and the bins a direction has."""
    grid = torch.arange(CELLS, dtype=torch.float64)
    x, y = grid.repeat(CELLS), grid.repeat_interleave(CELLS)
    theta = torch.arange(DIRECTIONS, dtype=torch.float64) * math.pi / DIRECTIONS
    proj = x[None] * theta.cos()[:, None] + y[None] * theta.sin()[:, None]  # (L, CELLS²)
    proj = proj - proj.amin(1, keepdim=True)
    bins = int(proj.max().ceil()) + 2
    low = proj.floor().long()
    frac = proj - low
    matrix = torch.zeros(DIRECTIONS, bins, CELLS * CELLS, dtype=torch.float64)
    matrix.scatter_add_(1, low[:, None], (1 - frac)[:, None])
    matrix.scatter_add_(1, (low + 1)[:, None], frac[:, None])
    return matrix.flatten(0, 1).float().to(device), bins


def _quantiles(cumulative: torch.Tensor) -> torch.Tensor:
    """The quantile function (..., LEVELS), in bins, of piecewise-linear cumulative masses (...,
    bins) that rise to 1 or less: where each of LEVELS evenly spaced levels is reached (the far
    end where it is not). Differentiable in the masses about the bin each level falls in."""
    levels = (torch.arange(LEVELS, device=cumulative.device, dtype=cumulative.dtype) + 0.5) / LEVELS
    levels = levels.expand(*cumulative.shape[:-1], LEVELS).contiguous()
    last = cumulative.shape[-1] - 1
    at = torch.searchsorted(cumulative.detach().contiguous(), levels).clamp(max=last)
    before = torch.cat([torch.zeros_like(cumulative[..., :1]), cumulative[..., :-1]], -1)
    low, high = before.gather(-1, at), cumulative.gather(-1, at)
    return at + ((levels - low) / (high - low).clamp(min=1e-6)).clamp(0, 1)


def kind_transport(x_hat: torch.Tensor, target: torch.Tensor, colours: torch.Tensor, power: int = 2) -> torch.Tensor:
    """How far each colour kind (`colours` (K, 3) on [0, 1], from motion.colour_kinds) of predicted
    frames (..., 3, S, S) is from where it is in the target frames, in px a frame: per kind the
    sliced `power`-Wasserstein distance between its pixels' places in the two (the mean over
    DIRECTIONS of the 1-D distance between the projections, at the resolution of CELLS cells a
    side) plus |√mass − √mass'|, counted by the kind's presence in the target (half at
    KIND_PRESENT px), summed over kinds, averaged over frames. Computed in fp32, differentiable in
    `x_hat`.

    Under doubt about a part's place the 1-distance is as low for its mass spread over the places
    as for the part drawn whole between them; the 2-distance is lower for the part drawn whole."""
    s = x_hat.shape[-1]
    if s % CELLS:
        raise ValueError(f"kind_transport needs frames whose side is a multiple of {CELLS} px, got {s}")
    pool = s // CELLS
    with torch.autocast(x_hat.device.type, enabled=False):
        matrix, bins = _projection(str(x_hat.device))

        def quantiles(frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            member = kind_shares(frames.reshape(-1, 3, s, s), colours)  # (N, K, S²)
            n, k = member.shape[:2]
            cells = torch.nn.functional.avg_pool2d(member.view(n * k, 1, s, s), pool).flatten(1) * pool**2
            mass = cells.sum(-1).view(n, k)
            share = (cells @ matrix.T).view(n, k, DIRECTIONS, bins) / mass.clamp(min=MIN_MASS)[..., None, None]
            return _quantiles(share.cumsum(-1)), mass

        q1, m1 = quantiles(x_hat)
        q2, m2 = quantiles(target)
        gap = (q1 - q2).abs() * pool  # (N, K, L, LEVELS), in px
        distance = (gap.pow(power).mean(-1) + 1e-6).pow(1 / power).mean(-1)  # (N, K)
        masses = ((m1 + 1e-6).sqrt() - (m2 + 1e-6).sqrt()).abs()
        present = m2 / (m2 + KIND_PRESENT)
        return ((distance + masses) * present).sum(-1).mean()

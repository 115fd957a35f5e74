"""What changes between consecutive frames, and what the model's losses and posterior read of
it: the changed pixels, the reconstruction's weights on them, and the shift costs that say how
the changed pixels moved, over the frame or pixel by pixel."""

from __future__ import annotations

import torch


def reconstruction(x_hat: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """The N(x̂, I) negative log-likelihood of frames (B, N, 3, S, S): 0.5·Σ w·(x − x̂)² over a
    frame's pixels and channels (w = 1, or per-pixel `weights` (B, N, 1, S, S) of mean 1), averaged
    over frames (per-pixel means make the KL win and z collapse)."""
    err = (x_hat - target).pow(2)
    if weights is not None:
        err = err * weights
    return 0.5 * err.flatten(2).sum(-1).mean()


# A pixel changes where some channel moves by more than this (on [0, 1]): above the noise of video
# codecs, below the contrast of any agent against its floor.
CHANGE = 0.05


def changed_pixels(target: torch.Tensor, source: torch.Tensor, dilate: bool = True) -> torch.Tensor:
    """Where frames (..., 3, S, S) change between `source` and `target` (where the agent was, and
    where it is), dilated by a pixel unless `dilate` is False: 1 there, 0 elsewhere, (..., 1, S, S)."""
    changed = ((target - source).abs().amax(dim=-3, keepdim=True) > CHANGE).to(target.dtype)
    if not dilate:
        return changed
    flat = changed.reshape(-1, 1, *changed.shape[-2:])
    return torch.nn.functional.max_pool2d(flat, 3, 1, 1).view_as(changed)


def motion_weights(
    target: torch.Tensor, source: torch.Tensor, lam: float, colours: torch.Tensor | None = None
) -> torch.Tensor:
    """Per-pixel weights (B, N, 1, S, S) of mean 1 in each frame: 1 + λ where the pixel changes
    between `source` and `target` (changed_pixels: to erase the agent where it was and draw it
    where it is), 1 elsewhere.

    With colour kinds `colours` (K, 3), the λ of a frame's changed pixels is shared among the kinds
    they show instead, each kind in `target` and each in `source` an equal part, spread over its
    changed pixels (each pixel of its nearest kind): a small agent's few changed pixels then weigh
    as much as the many of a larger body it pushes, whose move the reconstruction would otherwise
    favour (docs/experiments.md)."""
    changed = changed_pixels(target, source)
    if colours is not None:
        colours = colours.to(target.device, torch.float32)
        flat = changed.flatten(-3)  # (B, N, S²)
        share = torch.zeros_like(flat)
        for frame in (target, source):
            # min's indices, not argmin: the same first nearest kind, 8× faster along a middle dim
            kind = colour_distances(frame.float().flatten(-2), colours).min(-2).indices  # (B, N, S²)
            count = torch.zeros(*flat.shape[:-1], len(colours), device=flat.device).scatter_add_(-1, kind, flat)
            share += flat / count.gather(-1, kind).clamp(min=1)
        share = share.view_as(changed)
        total = changed.sum((-2, -1), keepdim=True)
        changed = share * total / share.sum((-2, -1), keepdim=True).clamp(min=1e-6)
    w = 1.0 + lam * changed
    return w / w.mean(dim=(-2, -1), keepdim=True)


# Softmin temperature of the shift costs, in squared colour (on [0, 1]) per changed pixel. On
# PushT's AV1 frames neighbouring shifts differ by ~0.01: at 0.05 the softmin is flat (the linear
# R² of the move from its expected shift 0.01), at 0.003 it peaks (0.33; 0.001: 0.35).
SHIFT_TEMPERATURE = 0.003


def shift_costs(cur: torch.Tensor, prev: torch.Tensor, changed: torch.Tensor, reach: int) -> torch.Tensor:
    """How well each whole-pixel shift of `prev` explains the pixels of `cur` that changed: for
    frames (B, 3, S, S) and their changed-pixel mask (B, 1, S, S), softmin over the (2r+1)² shifts
    d = (dy, dx), |dy|, |dx| ≤ r, of the mean over changed pixels p of ‖cur(p) − prev(p − d)‖².
    Returns (B, (2r+1)²), row-major from (−r, −r), scaled by 2r+1 so that a layer initialised for
    its (2r+1)² inputs sees a peak at unit scale; uniform where nothing changed.

    A small agent's move is then read off the pixels that show it, not learned through the decoder
    that must first draw it (docs/pusht.md). The three sums of the squared difference are
    correlations over lags ≤ r, taken by FFT over frames padded with r zeros."""
    cur, prev = cur.float(), prev.float()  # no FFT in half precision
    s = cur.shape[-1]
    n = s + reach

    def lagged(a: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Σ_p a(p)·x(p − d) for every lag d (negative lags wrapped to the end)."""
        return torch.fft.irfft2(torch.fft.rfft2(a, s=(n, n)) * torch.fft.rfft2(x, s=(n, n)).conj(), s=(n, n))

    m = changed.to(cur.dtype)
    cross = lagged(m * cur, prev).sum(1)  # (B, n, n)
    sq = lagged(m, prev.pow(2).sum(1, keepdim=True))[:, 0]
    own = (m * cur.pow(2)).flatten(1).sum(-1)[:, None, None]
    lags = torch.arange(-reach, reach + 1, device=cur.device) % n
    err = (own - 2 * cross + sq)[:, lags][:, :, lags]  # (B, 2r+1, 2r+1)
    err = err / m.flatten(1).sum(-1).clamp(min=1.0)[:, None, None]
    return (-err.flatten(1) / SHIFT_TEMPERATURE).softmax(-1) * (2 * reach + 1)


# Shifts that explain a 3×3 neighbourhood within this of the best share its pixel's vote: less than
# the change threshold in every channel of every neighbour. A pixel of a plain floor, which many
# shifts explain, then spreads its vote thin instead of giving all of it to the first of them.
VOTE_TIE = 27 * CHANGE**2


def shift_votes(
    cur: torch.Tensor, prev: torch.Tensor, changed: torch.Tensor, reach: int, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Each pixel of `cur` that changed votes for the whole-pixel shift d = (dy, dx), |dy|, |dx| ≤ r,
    of `prev` that best explains its 3×3 neighbourhood: the d of least Σ ‖cur(q) − prev(q − d)‖²
    over the neighbours q (the frame's edge replicated in `prev`, left out in `cur`), its vote
    shared equally with the shifts within VOTE_TIE of that. For frames (B, 3, S, S) and their
    undilated changed-pixel mask (B, 1, S, S): the share of a frame's votes each shift takes,
    (B, (2r+1)²) in shift_costs' order and scale; uniform where nothing changed.

    A count, where shift_costs is a mean: a small agent's pixels keep their own peak where it
    pushes a larger body whose pixels move otherwise (docs/experiments.md). The costs are taken at
    the changed pixels and their neighbours only (about 4% of a PushT frame's).

    `weights` (B, 1, S, S), positive: each pixel's vote counts by its weight, and the shares are of
    the frame's total weight. The gradient reaches the weights (not the costs, a function of the
    data), so that what q(z) learns to weigh is which changed pixels' motion matters."""
    cur, prev = cur.float(), prev.float()
    b, c, s, _ = cur.shape
    n, sp = 2 * reach + 1, s + 2 * reach
    votes = torch.zeros(b, n * n, device=cur.device)
    near = torch.nn.functional.max_pool2d(changed.float(), 3, 1, 1)[:, 0].nonzero()  # (K', 3): frame, y, x
    if len(near) == 0:
        return torch.ones_like(votes) / n
    k, y, x = near.unbind(1)
    flat_cur = cur.permute(0, 2, 3, 1).reshape(-1, c)
    flat_prev = torch.nn.functional.pad(prev, (reach,) * 4, mode="replicate").permute(0, 2, 3, 1).reshape(-1, c)
    d = torch.arange(-reach, reach + 1, device=cur.device)
    lag = ((reach - d)[:, None] * sp + (reach - d)[None, :]).flatten()  # prev(q − d) in the padded frame
    moved = flat_prev[((k * sp + y) * sp + x)[:, None] + lag] - flat_cur[(k * s + y) * s + x][:, None]
    cost = torch.cat([moved.pow_(2).sum(-1), torch.zeros(1, n * n, device=cur.device)])  # (K' + 1, n²)
    index = torch.full((b, s + 2, s + 2), len(near), device=cur.device)  # a neighbour off the frame: the zero row
    index[k, y + 1, x + 1] = torch.arange(len(near), device=cur.device)
    pk, py, px = changed[:, 0].nonzero().unbind(1)
    err = sum(cost[index[pk, py + oy, px + ox]] for oy in range(3) for ox in range(3))
    best = (err <= err.amin(-1, keepdim=True) + VOTE_TIE).to(votes.dtype)
    share = best / best.sum(-1, keepdim=True)
    if weights is not None:
        w = weights[pk, 0, py, px].float()[:, None]
        total = torch.zeros(b, 1, device=cur.device).index_add(0, pk, w)
        votes = votes.index_add(0, pk, w * share)
        return torch.where(total > 0, votes / total.clamp(min=1e-12), 1.0 / (n * n)) * n
    votes.index_add_(0, pk, share)
    total = votes.sum(-1, keepdim=True)
    votes = torch.where(total > 0, votes / total.clamp(min=1), 1.0 / (n * n))
    return votes * n


# A pixel is of a colour kind by exp(−d²/2σ²) of its colour's distance d to the kind's, σ this share
# of the distance to the nearest other kind: a pixel halfway between two kinds counts little to
# either, so that the antialiased edge between two bodies moves neither's centre.
KIND_WIDTH = 1 / 3
KIND_UNIT = 4.0  # px: q(z) reads a kind's move in these, a PushT step (3.4 px at 64 px) near 1
KIND_PRESENT = 4.0  # px of a kind in both frames at which its move counts half


def colour_distances(x: torch.Tensor, colours: torch.Tensor) -> torch.Tensor:
    """Squared distances (..., K, P) of pixels x (..., 3, P) to colours (K, 3), all in [0, 1]."""
    # ‖x − c‖² = ‖x‖² − 2 x·c + ‖c‖², by one product (a third of the time of the differences)
    return (x.pow(2).sum(-2, keepdim=True) - 2 * colours @ x + colours.pow(2).sum(1)[:, None]).clamp(min=0)


def colour_kinds(frames: torch.Tensor, k: int, samples: int = 50_000) -> torch.Tensor:
    """The k colours (k, 3) of what moves in frames (N, T, 3, S, S) in [0, 1]: k-means (k-means++
    seeds, a fixed generator) on the colours of the pixels that change between consecutive frames,
    in both frames. Their centres are what `kind_moves` follows, learned from the data, not from the
    reconstruction: a small agent of its own colour is a kind even where a larger body it pushes
    has more pixels."""
    cur, prev = frames[:, 1:].flatten(0, 1), frames[:, :-1].flatten(0, 1)
    changed = changed_pixels(cur, prev, dilate=False)[:, 0].bool()
    colours = torch.cat([cur.movedim(1, -1)[changed], prev.movedim(1, -1)[changed]]).float()
    if len(colours) < k:
        raise ValueError(f"colour kinds: {len(colours)} changed pixels in the frames, fewer than the {k} kinds")
    gen = torch.Generator().manual_seed(0)
    colours = colours[torch.randperm(len(colours), generator=gen)[:samples]]
    centres = colours[:1]
    for _ in range(k - 1):  # k-means++: each next seed far from those chosen
        d = torch.cdist(colours, centres).amin(1).pow(2)
        centres = torch.cat([centres, colours[torch.multinomial(d + 1e-12, 1, generator=gen)]])
    for _ in range(30):
        nearest = torch.cdist(colours, centres).argmin(1)
        for j in range(k):
            if (nearest == j).any():
                centres[j] = colours[nearest == j].mean(0)
    return centres


def kind_moves(frames: torch.Tensor, colours: torch.Tensor) -> torch.Tensor:
    """How far the centre of each colour kind moved between consecutive frames (B, T, 3, S, S):
    (B, T-1, 3K), per kind (Δx, Δy) in KIND_UNIT px times its presence, and the presence, a share
    in [0, 1) that rises with the kind's pixels in the less of the two frames (half at
    KIND_PRESENT). `colours` (K, 3) in [0, 1], from `colour_kinds`.

    The centre of a body's colour moves with the body to a fraction of a pixel where it is the only
    one of that colour, which whole-pixel shifts and codec noise do not allow (docs/experiments.md)."""
    b, t, _, s, _ = frames.shape
    colours = colours.to(frames.device, torch.float32)
    others = torch.cdist(colours, colours) + torch.eye(len(colours), device=frames.device) * 1e9
    sigma = KIND_WIDTH * others.amin(1).clamp(1e-3, 1.0)  # (K,); one kind alone: as if another were 1 away
    d2 = colour_distances(frames.float().flatten(0, 1).flatten(2), colours)  # (BT, K, S²)
    near = torch.exp(-d2 / (2 * sigma[None, :, None] ** 2))
    # and in proportion to how much nearer it is to this kind than to the others: a floor of
    # thousands of pixels, faintly near every kind, would otherwise pull each kind's centre to it
    member = near * near / near.sum(1, keepdim=True).clamp(min=1e-6)
    grid = torch.arange(s, device=frames.device, dtype=torch.float32)
    xs, ys = grid.repeat(s), grid.repeat_interleave(s)  # row-major: x varies fastest
    mass = member.sum(-1)  # (BT, K)
    centre = torch.stack([member @ xs, member @ ys], -1) / mass.clamp(min=1e-6)[..., None]  # (BT, K, 2)
    mass, centre = mass.view(b, t, -1), centre.view(b, t, -1, 2)
    least = torch.minimum(mass[:, 1:], mass[:, :-1])
    present = least / (least + KIND_PRESENT)
    move = (centre[:, 1:] - centre[:, :-1]) / KIND_UNIT * present[..., None]
    return torch.cat([move, present[..., None]], -1).flatten(2)


def kinds_by_motion(frames: torch.Tensor, colours: torch.Tensor, chunk: int = 20) -> torch.Tensor:
    """The colour kinds' indices (K,), most moving first: by the share of consecutive pairs of frames
    (N, T, 3, S, S) in which the kind's centre moves by more than a pixel (`kind_moves`). An agent
    moves in nearly every frame, what it pushes only when pushed: on PushT the agent's blue moves in
    87% of pairs, the T's colours in 34–56%, the floor's in none."""
    moved = []
    for part in frames.split(chunk):
        moves = kind_moves(part, colours).unflatten(-1, (-1, 3))[..., :2]
        moved.append((moves.norm(dim=-1) * KIND_UNIT > 1).flatten(0, 1).float())
    return torch.argsort(torch.cat(moved).mean(0), descending=True, stable=True)

"""Building blocks: the DCGAN encoder and decoder (SVG's), the pixel mover (CDNA's), Gaussian MLPs,
the LSTM stack."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import nn

from clasp_cli.model.config import base_size

LEAK = 0.2


class Encoder(nn.Module):
    """CNN_e: image (B, channels, S, S) → g (B, g_dim) in (-1, 1), plus per-resolution features for
    skips. `channels` 6: a pair of frames stacked, for a posterior that reads them (ModelConfig)."""

    def __init__(self, image_size: int, widths: tuple[int, ...], g_dim: int, channels: int = 3) -> None:
        super().__init__()
        base = base_size(image_size, widths)
        layers, c_in = [], channels
        for i, w in enumerate(widths):
            block = [nn.Conv2d(c_in, w, 4, 2, 1, bias=i == 0)]
            if i > 0:
                block.append(nn.BatchNorm2d(w))
            block.append(nn.LeakyReLU(LEAK, inplace=True))
            layers.append(nn.Sequential(*block))
            c_in = w
        self.stages = nn.ModuleList(layers)
        self.out = nn.Sequential(nn.Conv2d(c_in, g_dim, base, 1, 0, bias=False), nn.BatchNorm2d(g_dim), nn.Tanh())

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return self.out(x).flatten(1), feats


class Decoder(nn.Module):
    """CNN_d: g (B, g_dim) → image (B, 3, S, S) in [0, 1]; optional skips from an encoded frame.

    `mask_bias` adds one mask logit per value as channels after the image (B, 3 + masks, S, S),
    each starting at that value: the pixel mover composites with them."""

    def __init__(
        self, image_size: int, widths: tuple[int, ...], g_dim: int, skips: bool, mask_bias: tuple[float, ...] = ()
    ) -> None:
        super().__init__()
        base = base_size(image_size, widths)
        self.skips = skips
        masks = len(mask_bias)
        rev = list(reversed(widths))
        self.inp = nn.Sequential(
            nn.ConvTranspose2d(g_dim, rev[0], base, 1, 0, bias=False),
            nn.BatchNorm2d(rev[0]),
            nn.LeakyReLU(LEAK, inplace=True),
        )
        ups = []
        for i, w in enumerate(rev):
            c_in = w * (2 if skips else 1)
            if i + 1 < len(rev):
                ups.append(
                    nn.Sequential(
                        nn.ConvTranspose2d(c_in, rev[i + 1], 4, 2, 1, bias=False),
                        nn.BatchNorm2d(rev[i + 1]),
                        nn.LeakyReLU(LEAK, inplace=True),
                    )
                )
            else:
                ups.append(nn.Sequential(nn.ConvTranspose2d(c_in, 3 + masks, 4, 2, 1)))
        self.ups = nn.ModuleList(ups)
        with torch.no_grad():
            self.ups[-1][0].bias[3:] += torch.tensor(mask_bias)

    def forward(self, g: torch.Tensor, skip_feats: list[torch.Tensor] | None = None) -> torch.Tensor:
        x = self.inp(g[:, :, None, None])
        for i, up in enumerate(self.ups):
            if self.skips:
                x = torch.cat([x, skip_feats[-1 - i]], dim=1)
            x = up(x)
        if x.shape[1] == 3:
            return x.sigmoid()
        return torch.cat([x[:, :3].sigmoid(), x[:, 3:]], dim=1)


# The copy mask's head start: the first prediction is the previous frame (the start state's error)
# rather than a blur of it, and the masks open where moving pixels pays.
COPY_BIAS = 3.0
# Carried frames start with nothing picked up and nothing drawn over (sigmoid(-4) ≈ 0.02): the
# previous frame as it was.
CARRY_BIAS = -4.0


class PixelMover(nn.Module):
    """Draw by moving pixels, after CDNA (Finn et al. 2016): `kernels` normalised k×k kernels,
    read from g, each moving the previous frame; masks from the decoder say per pixel what the
    frame is made of.

    `carry` False (CDNA's compositing): the masks choose per pixel between the previous frame as
    it was, each moved copy, and the pixels the decoder drew (a softmax). The mask must then
    say where the object will be, which needs its position and its move together.
    `carry` True: one mask per kernel picks pixels up from the previous frame, where the object
    *is* (its colour, read from that frame), and the kernel carries them with their mask, as a
    layer over the previous frame; where pixels were picked up, the decoder's drawing fills in
    what was under them; one last mask draws over everything. The object then moves as a whole
    and the mask needs no knowledge of the move.

    A small object moves as a whole, so it costs the decoder only a mask around it, where drawing
    it costs the global state its position to a pixel. Each kernel is separable, a horizontal
    times a vertical one: any move of up to k//2 px. Each 1-D pass is a product with a banded S×S
    matrix, so its cost does not grow with k (a per-sample k×k convolution made a step 2.6× slower,
    docs/benchmarks.md). A moved copy repeats the frame's border pixels; a carried layer takes
    nothing from beyond the frame: repeated, an agent picked up at the edge and carried inward drew
    a streak from the edge to it (docs/pusht.md).

    `whole`: each kernel moves by whole pixels (its largest tap, the softmax's gradient passed
    straight through). A sub-pixel move is a blend, and blends compound over a rollout: a small
    agent fades within a few frames (docs/pusht.md).
    `rigid` (with `carry`): each kernel is a rigid motion of the plane instead, a turn and a shift
    read from g (zero at first: the identity), so that what turns about a joint is carried whole;
    its pixels are sampled bilinearly, or at the nearest pixel when `rounded` and predicting. Not
    any affine map: that may also shrink or shear a body, which a rigid link never does.
    `rounded`: when predicting (not training), each mask says yes or no per pixel. Trained, a mask
    of 0.5 that carries half an agent and leaves half behind halves the error of an uncertain
    move; rolled out, such halves compound and the agent and the T dissolve into haze within a few
    frames. Rounded in training too (the gradient passed straight through), the decoder learned to
    draw every pixel anew instead (docs/experiments.md)."""

    def __init__(
        self,
        g_dim: int,
        kernels: int,
        size: int,
        image_size: int,
        whole: bool = True,
        carry: bool = False,
        rounded: bool = False,
        rigid: bool = False,
    ) -> None:
        super().__init__()
        self.kernels, self.size, self.whole, self.carry, self.rounded = kernels, size, whole, carry, rounded
        self.rigid = rigid
        self.head = nn.Linear(g_dim, (3 if rigid else 2 * size) * kernels)
        if rigid:  # every motion starts as none, for every g: the previous frame as it was
            nn.init.zeros_(self.head.weight)
            nn.init.zeros_(self.head.bias)
        if carry:  # the pick-up masks also read the previous frame's own pixels: an object's colour
            self.pick = nn.Conv2d(3, kernels, 3, 1, 1)
            nn.init.zeros_(self.pick.weight)
            nn.init.zeros_(self.pick.bias)
        if not rigid:
            r, s = size // 2, image_size
            band = torch.zeros(size, s, s)  # band[d, src, dst] = 1 where dst reads src at tap d
            dst = torch.arange(s)
            for d in range(size):
                src = dst + d - r
                if carry:  # a carried layer is what was picked up, and nothing beyond the frame was
                    inside = (src >= 0) & (src < s)
                    band[d, src[inside], dst[inside]] = 1.0
                else:  # a moved copy of the whole frame: its border continues
                    band[d, src.clamp(0, s - 1), dst] += 1.0
            self.register_buffer("band", band, persistent=False)

    @property
    def mask_bias(self) -> tuple[float, ...]:
        """The decoder's mask channels and where each starts. Composited: the copy, one per kernel,
        the drawn pixels. Carried: one pick-up per kernel, the drawing over all."""
        if self.carry:
            return (CARRY_BIAS,) * (self.kernels + 1)
        return (COPY_BIAS,) + (0.0,) * (self.kernels + 1)

    def forward(self, decoded: torch.Tensor, g: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        """The frame (B, 3, S, S): `decoded` (B, 3 + masks, S, S) the decoder's image and mask
        logits, g (B, g_dim) the step's state, prev (B, 3, S, S) the frame before."""
        b, _, s, _ = prev.shape
        n = self.kernels
        drawn = decoded[:, :3]
        if not self.carry:
            mx, my = self._shifts(g, s)
            # out[i, j] = Σ_d wy[d]·Σ_e wx[e]·prev[i + d − r, j + e − r]: along x, then along y.
            moved = my.transpose(-1, -2) @ (prev[:, None].contiguous() @ mx)  # (B, n, 3, S, S)
            layers = torch.cat([prev[:, None], moved, drawn[:, None]], dim=1)  # (B, n + 2, 3, S, S)
            masks = decoded[:, 3:].softmax(1)
            if self.rounded and not self.training:
                # max's indices, not argmax: the same first largest, 10× faster along dim 1
                masks = F.one_hot(masks.max(1).indices, n + 2).movedim(-1, 1).to(masks.dtype)
            return (masks[:, :, None] * layers).sum(1)  # masks (B, n + 2, 1, S, S)
        alpha = self._decided((decoded[:, 3 : 3 + n] + self.pick(prev)).sigmoid())[:, :, None]  # (B, n, 1, S, S)
        layers = torch.cat([alpha * prev[:, None], alpha], dim=2)  # premultiplied colour and cover
        if self.rigid:
            moved = self._turned(layers, g)
        else:
            mx, my = self._shifts(g, s)
            moved = my.transpose(-1, -2) @ (layers @ mx)  # (B, n, 4, S, S)
        kept = (1 - alpha).prod(1)  # what no kernel picked up stays; the rest is drawn anew
        out = kept * prev + (1 - kept) * drawn
        for i in range(n):
            out = moved[:, i, :3] + (1 - moved[:, i, 3:]) * out
        over = self._decided(decoded[:, 3 + n :].sigmoid())
        return over * drawn + (1 - over) * out

    def _shifts(self, g: torch.Tensor, s: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Each kernel's horizontal and vertical pass as banded matrices, (B, n, 1, S, S) each."""
        k, n = self.size, self.kernels
        w = self.head(g).view(-1, k).softmax(-1)  # (B·2·n, k)
        if self.whole:  # straight through: whole pixels moved, the softmax's gradient
            w = F.one_hot(w.argmax(-1), k).to(w.dtype) + w - w.detach()
        mx, my = (w @ self.band.view(k, s * s)).view(-1, 2, n, 1, s, s).unbind(1)
        return mx, my

    def _turned(self, layers: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """`layers` (B, n, C, S, S) each carried by its kernel's rigid motion: the output at q is
        the layer at R(a)·q + t, for the turn a and shift t read from g (normalised coordinates, the
        frame's centre at 0; what comes from outside the frame is empty)."""
        b, n, c, s, _ = layers.shape
        a, tx, ty = self.head(g).view(b * n, 3).unbind(-1)
        cos, sin = a.cos(), a.sin()
        theta = torch.stack([cos, -sin, tx, sin, cos, ty], dim=-1).view(b * n, 2, 3)
        grid = F.affine_grid(theta, [b * n, c, s, s], align_corners=False)
        mode = "nearest" if self.rounded and not self.training else "bilinear"
        flat = layers.reshape(b * n, c, s, s)
        return F.grid_sample(flat, grid, mode=mode, padding_mode="zeros", align_corners=False).view(b, n, c, s, s)

    def _decided(self, mask: torch.Tensor) -> torch.Tensor:
        """A sigmoid mask as it is, or rounded to 0 or 1 (`rounded`, when predicting)."""
        if self.rounded and not self.training:
            return (mask > 0.5).to(mask.dtype)
        return mask


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with leaky ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.LeakyReLU(LEAK, inplace=True))
    return nn.Sequential(*layers)


class GaussianMLP(nn.Module):
    """An MLP that outputs a diagonal Gaussian: (mean, log-variance); `unit`: the mean starting at
    its inputs' scale, the standard deviation at 1 for every input."""

    def __init__(self, d_in: int, hidden: tuple[int, ...], d_out: int, unit: bool = False) -> None:
        super().__init__()
        self.net = mlp([d_in, *hidden, 2 * d_out])
        with torch.no_grad():
            if unit:  # variance-preserving layers: the mean varies over inputs as much as they do
                for layer in self.net:
                    if isinstance(layer, nn.Linear):
                        nn.init.kaiming_normal_(layer.weight, a=LEAK)
                        nn.init.zeros_(layer.bias)
                self.net[-1].weight[d_out:] = 0.0  # the same σ for every input

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = self.net(x).chunk(2, dim=-1)
        return mu, logvar.clamp(-12.0, 8.0)


class LSTMStack(nn.Module):
    """The generator's recurrent core: embed → stacked LSTM cells → g-space output in (-1, 1)."""

    def __init__(self, d_in: int, hidden: int, layers: int, d_out: int) -> None:
        super().__init__()
        self.embed = nn.Linear(d_in, hidden)
        self.cells = nn.ModuleList(nn.LSTMCell(hidden, hidden) for _ in range(layers))
        self.out = nn.Sequential(nn.Linear(hidden, d_out), nn.Tanh())
        self.hidden = hidden

    def init_state(self, batch: int, device: torch.device) -> list[tuple[torch.Tensor, torch.Tensor]]:
        zero = torch.zeros(batch, self.hidden, device=device)
        return [(zero, zero) for _ in self.cells]

    def forward(self, x: torch.Tensor, state: list) -> tuple[torch.Tensor, list]:
        h = self.embed(x)
        new_state = []
        for cell, (hc, cc) in zip(self.cells, state, strict=True):
            hc, cc = cell(h, (hc, cc))
            new_state.append((hc, cc))
            h = hc
        return self.out(h), new_state


class ActionTransform(nn.Module):
    """Oh et al. 2015's action-conditional transformation: W_dec((W_enc h) ⊙ (W_a a)) + b.

    Their actions are one-hot; a continuous action enters through its embedding `a`.
    """

    def __init__(self, d_state: int, d_action: int, factors: int) -> None:
        super().__init__()
        self.enc = nn.Linear(d_state, factors, bias=False)
        self.act = nn.Linear(d_action, factors, bias=False)
        self.dec = nn.Sequential(nn.Linear(factors, d_state), nn.Tanh())

    def forward(self, h: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.dec(self.enc(h) * self.act(a))


def kl_std_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)), summed over the last dim, in fp32 whatever the inputs'
    precision: under bf16 autocast, exp(logvar) − 1 − logvar of a dimension near the prior would
    cancel to bf16's rounding, and the sum keep three digits."""
    mu, logvar = mu.float(), logvar.float()
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)


def sample(mu: torch.Tensor, logvar: torch.Tensor, noise: float | torch.Tensor = 1.0) -> torch.Tensor:
    """Reparameterised sample, its noise scaled by `noise` (0: the mean)."""
    return mu + noise * torch.randn_like(mu) * (0.5 * logvar).exp()


@contextmanager
def frozen(module: nn.Module, on: bool = True) -> Iterator[None]:
    """Within it (where `on`), `module`'s parameters act as constants: the gradient flows through the
    module to its inputs but not into its parameters. So one loss can hold terms that train
    different parts of a model (the critic's and the generator's; L_comp's that trains z alone)."""
    saved = [(m, name, p) for m in module.modules() for name, p in m._parameters.items() if p is not None] if on else []
    for m, name, p in saved:
        m._parameters[name] = p.detach()
    try:
        yield
    finally:
        for m, name, p in saved:
            m._parameters[name] = p

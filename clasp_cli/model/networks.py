"""Building blocks: the DCGAN 64×64 encoder and decoder (SVG's), Gaussian MLPs, the LSTM stack."""

from __future__ import annotations

import math

import torch
from torch import nn

LEAK = 0.2


def _stages(image_size: int, widths: tuple[int, ...]) -> None:
    n = int(math.log2(image_size)) - 2
    if 2 ** (n + 2) != image_size or len(widths) != n:
        raise ValueError(f"image size {image_size} needs {n} widths halving down to 4×4, got {len(widths)}")


class Encoder(nn.Module):
    """CNN_e: image (B, 3, S, S) → g (B, g_dim) in (-1, 1), plus per-resolution features for skips."""

    def __init__(self, image_size: int, widths: tuple[int, ...], g_dim: int) -> None:
        super().__init__()
        _stages(image_size, widths)
        layers, c_in = [], 3
        for i, w in enumerate(widths):
            block = [nn.Conv2d(c_in, w, 4, 2, 1, bias=i == 0)]
            if i > 0:
                block.append(nn.BatchNorm2d(w))
            block.append(nn.LeakyReLU(LEAK, inplace=True))
            layers.append(nn.Sequential(*block))
            c_in = w
        self.stages = nn.ModuleList(layers)
        self.out = nn.Sequential(nn.Conv2d(c_in, g_dim, 4, 1, 0, bias=False), nn.BatchNorm2d(g_dim), nn.Tanh())

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return self.out(x).flatten(1), feats


class Decoder(nn.Module):
    """CNN_d: g (B, g_dim) → image (B, 3, S, S) in [0, 1]; optional skips from an encoded frame."""

    def __init__(self, image_size: int, widths: tuple[int, ...], g_dim: int, skips: bool) -> None:
        super().__init__()
        _stages(image_size, widths)
        self.skips = skips
        rev = list(reversed(widths))
        self.inp = nn.Sequential(
            nn.ConvTranspose2d(g_dim, rev[0], 4, 1, 0, bias=False),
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
                ups.append(nn.Sequential(nn.ConvTranspose2d(c_in, 3, 4, 2, 1), nn.Sigmoid()))
        self.ups = nn.ModuleList(ups)

    def forward(self, g: torch.Tensor, skip_feats: list[torch.Tensor] | None = None) -> torch.Tensor:
        x = self.inp(g[:, :, None, None])
        for i, up in enumerate(self.ups):
            if self.skips:
                x = torch.cat([x, skip_feats[-1 - i]], dim=1)
            x = up(x)
        return x


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with leaky ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.LeakyReLU(LEAK, inplace=True))
    return nn.Sequential(*layers)


class GaussianMLP(nn.Module):
    """An MLP that outputs a diagonal Gaussian: (mean, log-variance)."""

    def __init__(self, d_in: int, hidden: tuple[int, ...], d_out: int) -> None:
        super().__init__()
        self.net = mlp([d_in, *hidden, 2 * d_out])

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
    """KL(N(mu, exp(logvar)) || N(0, I)), summed over the last dim."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)


def sample(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """Reparameterised sample."""
    return mu + torch.randn_like(mu) * (0.5 * logvar).exp()

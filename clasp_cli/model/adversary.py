"""An adversarial term beside the reconstruction (after SAVP, Lee et al. 2018): a small patch
discriminator tells true frames from predicted ones, each beside the true frame it is predicted
from (the one before it; for CLASP's composed frame, the first), and the generator is asked to
fool it. A pixel loss under uncertainty draws the mean of the possible frames, in which a thin
link is a faint haze or gone; a frame without its arm, or with a haze in its place, is easy to
tell from a true one, so the adversary does not let that pass."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from clasp_cli.model.networks import LEAK, frozen


class PatchCritic(nn.Module):
    """Logits (N, 1, S/8, S/8), one a patch, that a frame (N, 3, S, S) is the true successor of the
    frame beside it (N, 3, S, S)."""

    def __init__(self, widths: tuple[int, ...] = (16, 32, 64)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = 6
        for w in widths:
            layers += [nn.Conv2d(c, w, 4, 2, 1), nn.LeakyReLU(LEAK)]
            c = w
        layers.append(nn.Conv2d(c, 1, 3, 1, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, frame: torch.Tensor, before: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([frame, before], dim=1))


def adversarial_term(
    critic: PatchCritic, weight: float, x_hat: torch.Tensor, target: torch.Tensor, before: torch.Tensor
) -> torch.Tensor:
    """For predicted frames x_hat (B, N, 3, S, S), their true frames and the true frames before
    them: `weight` times the generator's term (the non-saturating softplus(−D(x̂)), the critic
    frozen) plus the critic's own (softplus(−D(x)) + softplus(D(x̂)), x̂ detached), means over
    patches. One loss for both players: each term's gradient reaches only its own player."""
    x_hat, target, before = (t.flatten(0, 1).float() for t in (x_hat, target, before))
    with frozen(critic):
        fool = F.softplus(-critic(x_hat, before)).mean()
    tell = F.softplus(-critic(target, before)).mean() + F.softplus(critic(x_hat.detach(), before)).mean()
    return weight * fool + tell

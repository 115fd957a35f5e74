"""Feature extractors for the servoing cost: the cosine distance between the features of a
predicted frame and of the goal (paper App. C uses VGG16).

- `encoder`: the video model's own encoder CNN_e on the decoded last frame (ships with every checkpoint);
- `pixels`: the frame itself, centred on the mean grey;
- `vgg16:PATH`: VGG16's convolutional features from a weights file the user supplies
  (torchvision's layout, `features.N.weight`; .pth or .safetensors), built without torchvision;
- `agent`: PushT's agent position, read by its colour detector (perceive/pusht.py); the cost is then
  the distance between the positions in px, and a frame that lost the agent costs the frame's side;
- `fingertip`: DeepMind Control reacher's fingertip, where the ruler's fit of the arm puts it
  (perceive/dmc.py; 15 ms a frame), the same way; `finger`: finger-turn_easy's fingertip, where
  its ruler's fit of the finger puts it (perceive/finger.py).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import nn

from clasp_cli.errors import ClaspError
from clasp_cli.model.clasp import CLASP
from clasp_cli.model.forward_inverse import ForwardInverse
from clasp_cli.model.tensors import to_frames
from clasp_cli.perceive.dmc_rulers import RULERS
from clasp_cli.perceive.pusht import detect_agent

VGG16_LAYERS = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")
# Costs that are a distance between positions a detector reads (px), by name.
POSITIONS = {"agent": detect_agent, **{r.cost: r.read_tip for r in RULERS.values()}}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def vgg16_features() -> nn.Sequential:
    """VGG16's convolutional part with torchvision's module indices (so its weights load as they are)."""
    layers: list[nn.Module] = []
    c_in = 3
    for v in VGG16_LAYERS:
        if v == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(c_in, int(v), 3, padding=1), nn.ReLU(inplace=True)]
            c_in = int(v)
    return nn.Sequential(*layers)


def load_vgg16(path: Path) -> nn.Sequential:
    """VGG16 features from a torchvision-layout weights file (only the `features.` tensors are used)."""
    path = Path(path)
    if not path.is_file():
        raise ClaspError(f"VGG16 weights not found: {path}")
    try:
        if path.suffix == ".safetensors":
            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)  # no arbitrary pickles
    except (OSError, RuntimeError, SafetensorError, ValueError, pickle.UnpicklingError) as e:
        raise ClaspError(f"cannot read VGG16 weights {path} ({str(e).splitlines()[0]})") from None
    state = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    net = vgg16_features()
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise ClaspError(f"{path} is not a VGG16 weights file ({str(e).splitlines()[0]})") from None
    return net.eval()


class Features(nn.Module):
    """Frames (B, 3, S, S) in [0, 1] → feature vectors (B, D) for the cosine cost."""

    def __init__(self, kind: str, model: CLASP | ForwardInverse) -> None:
        super().__init__()
        self.kind = kind
        self.lost = model.cfg.image_size  # the agent cost of a frame that lost it
        if kind == "encoder":
            self.net = model.encoder
        elif kind.startswith("vgg16:"):
            self.net = load_vgg16(Path(kind.split(":", 1)[1]))
            self.register_buffer("mean", torch.tensor(IMAGENET_MEAN)[:, None, None])
            self.register_buffer("std", torch.tensor(IMAGENET_STD)[:, None, None])
        elif kind not in ("pixels", *POSITIONS):
            raise ClaspError(f"unknown cost {kind!r}: choose encoder, pixels, {', '.join(POSITIONS)} or vgg16:PATH")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "encoder":
            return self.net(x)[0]
        if self.kind == "pixels":
            return (x - 0.5).flatten(1)
        if self.kind in POSITIONS:
            return torch.from_numpy(POSITIONS[self.kind](to_frames(x))).float().to(x.device)
        return self.net((x - self.mean) / self.std).flatten(1)

    def distance(self, f: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The cost of each row of f (B, D) against the goal's features (D,)."""
        if self.kind in POSITIONS:
            d = (f - goal[None]).norm(dim=1)
            return torch.nan_to_num(d, nan=float(self.lost))
        return cosine_distance(f, goal)


def cosine_distance(f: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """1 − cos(f_i, goal) for each row of f (B, D) against one goal vector (D,)."""
    return 1.0 - nn.functional.cosine_similarity(f, goal[None], dim=1)

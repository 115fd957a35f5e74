"""The one conversion between frames (uint8 arrays, channels last) and the models' tensors."""

from __future__ import annotations

import numpy as np
import torch


def to_tensor(frames: np.ndarray, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 (..., S, S, 3) → float (..., 3, S, S) in [0, 1]."""
    t = torch.from_numpy(np.require(frames, requirements=["C", "W"])).to(device)  # memmaps are read-only
    return t.movedim(-1, -3).float().div_(255.0)


def to_frames(x: torch.Tensor) -> np.ndarray:
    """float (..., 3, S, S) in [0, 1] (clipped) → uint8 (..., S, S, 3), rounded."""
    return (x.movedim(-3, -1).clamp(0, 1) * 255 + 0.5).byte().cpu().numpy()

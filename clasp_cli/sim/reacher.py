"""The one-degree-of-freedom reacher, simulated in pybullet and rendered with TinyRenderer.

The arm pivots at the image centre and is seen from straight above. Angles are in degrees,
counter-clockwise as displayed, 0° = pointing right, everywhere in clasp. pybullet draws only the arm
(and its hub); the background is composited underneath with the renderer's segmentation mask,
so that any static background (uniform, texture, photo) costs nothing extra to render.
Anti-aliasing comes from rendering at `supersample`× the output size and area-averaging.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from types import ModuleType

import cv2
import numpy as np

# Half the width of the visible square, in world units: the arm pivot is at the centre.
HALF_EXTENT = 1.1
# Camera height: far away with a narrow field of view, so the projection is nearly orthographic
# (the arm's 0.04 thickness changes its scale by < 0.05%).
CAMERA_HEIGHT = 100.0
ARM_COLOR = (0.95, 0.55, 0.15)  # orange: far from the blue background in hue and in grey level
HUB_COLOR = (0.35, 0.35, 0.38)
HUB_RADIUS = 0.12
BACKGROUND_RGB = (35, 65, 160)  # the plain variant's uniform blue


@dataclass(frozen=True)
class Appearance:
    """What the arm looks like: length and half-width in world units (1.1 = half the image)."""

    arm_length: float = 0.9
    arm_half_width: float = 0.08

    def length_px(self, size: int) -> float:
        """Arm length from the pivot to the tip, in pixels of a `size`×`size` image."""
        return self.arm_length * size / (2 * HALF_EXTENT)

    def to_dict(self) -> dict:
        """Plain-dict form, for JSON."""
        return asdict(self)


def _pybullet() -> ModuleType:
    """Import pybullet on first use, without the build-time banner its C module prints to stderr."""
    import sys

    if "pybullet" not in sys.modules:
        sys.stderr.flush()
        saved = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        try:
            import pybullet  # noqa: F401
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            os.close(devnull)
    return sys.modules["pybullet"]


def wrap_deg(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [0, 360)."""
    return np.mod(a, 360.0)


class Reacher:
    """A pybullet reacher: reset to an angle, step by a CCW rotation, render a frame.

    One instance owns one pybullet DIRECT client (no display), so several can run in parallel
    processes. `background` is an (size, size, 3) uint8 image; None means the plain blue.
    """

    def __init__(
        self,
        appearance: Appearance | None = None,
        size: int = 64,
        supersample: int = 3,
        background: np.ndarray | None = None,
    ) -> None:
        if size < 8:
            raise ValueError(f"image size must be at least 8 pixels, got {size}")
        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        self.size = size
        self.supersample = supersample
        pb = self._pb = _pybullet()
        self._client = pb.connect(pb.DIRECT)
        self._render_size = size * supersample
        # Centre the pivot exactly on the image centre: TinyRenderer samples pixel k at
        # coordinate k (not k + 0.5), so shift the camera by half a render pixel.
        half_px = HALF_EXTENT / self._render_size
        target = [half_px, half_px, 0.0]
        self._view = pb.computeViewMatrix(
            [target[0], target[1], CAMERA_HEIGHT], target, [0, 1, 0], physicsClientId=self._client
        )
        fov = 2 * math.degrees(math.atan(HALF_EXTENT / CAMERA_HEIGHT))
        self._proj = pb.computeProjectionMatrixFOV(
            fov, 1.0, CAMERA_HEIGHT - 1, CAMERA_HEIGHT + 1, physicsClientId=self._client
        )
        self._arm: int | None = None
        self._hub: int | None = None
        self.angle = 0.0
        self.appearance = appearance or Appearance()
        self.set_appearance(self.appearance)
        self.set_background(background)

    def set_appearance(self, appearance: Appearance) -> None:
        """Rebuild the arm with a new length and width."""
        pb = self._pb
        c = self._client
        if self._arm is not None:
            pb.removeBody(self._arm, physicsClientId=c)
            pb.removeBody(self._hub, physicsClientId=c)
        length, hw = appearance.arm_length, appearance.arm_half_width
        arm_vis = pb.createVisualShape(
            pb.GEOM_BOX,
            halfExtents=[length / 2, hw, 0.02],
            visualFramePosition=[length / 2, 0, 0],
            rgbaColor=[*ARM_COLOR, 1],
            physicsClientId=c,
        )
        # The arm is a kinematic body: the reacher's actions are exact rotations, so there is no
        # dynamics to integrate; pybullet is the scene graph and the renderer.
        self._arm = pb.createMultiBody(baseMass=0, baseVisualShapeIndex=arm_vis, physicsClientId=c)
        hub_vis = pb.createVisualShape(
            pb.GEOM_CYLINDER, radius=HUB_RADIUS, length=0.02, rgbaColor=[*HUB_COLOR, 1], physicsClientId=c
        )
        self._hub = pb.createMultiBody(
            baseMass=0, baseVisualShapeIndex=hub_vis, basePosition=[0, 0, 0.03], physicsClientId=c
        )
        self.appearance = appearance
        self.reset(self.angle)

    def set_background(self, background: np.ndarray | None) -> None:
        """Set the static background (uint8 RGB, size×size); None is the plain blue."""
        if background is None:
            bg = np.empty((self.size, self.size, 3), np.float32)
            bg[:] = BACKGROUND_RGB
        else:
            if background.shape != (self.size, self.size, 3):
                raise ValueError(f"background must be {self.size}x{self.size}x3, got {background.shape}")
            bg = background.astype(np.float32)
        self._background = bg

    def reset(self, angle: float) -> None:
        """Put the arm at an absolute angle (degrees)."""
        pb = self._pb
        self.angle = float(wrap_deg(angle))
        quat = pb.getQuaternionFromEuler([0, 0, math.radians(self.angle)])
        pb.resetBasePositionAndOrientation(self._arm, [0, 0, 0], quat, physicsClientId=self._client)

    @property
    def state(self) -> float:
        """What servoing measures: the arm's angle (degrees)."""
        return self.angle

    def step(self, action: float) -> float:
        """Rotate counter-clockwise by `action` degrees; returns the new absolute angle."""
        self.reset(self.angle + float(action))
        return self.angle

    def render(self) -> np.ndarray:
        """Render the current state as a (size, size, 3) uint8 RGB frame."""
        pb = self._pb
        s = self._render_size
        _, _, rgba, _, seg = pb.getCameraImage(
            s,
            s,
            self._view,
            self._proj,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            lightDirection=[0, 0, 1],
            physicsClientId=self._client,
        )
        rgb = np.asarray(rgba, np.uint8).reshape(s, s, 4)[..., :3].astype(np.float32)
        mask = (np.asarray(seg).reshape(s, s) >= 0).astype(np.float32)
        if self.supersample > 1:
            out = (self.size, self.size)
            alpha = cv2.resize(mask, out, interpolation=cv2.INTER_AREA)
            fg = cv2.resize(rgb * mask[..., None], out, interpolation=cv2.INTER_AREA)
        else:
            alpha, fg = mask, rgb * mask[..., None]
        frame = fg + self._background * (1.0 - alpha[..., None])
        return np.clip(frame + 0.5, 0, 255).astype(np.uint8)

    def close(self) -> None:
        """Disconnect the pybullet client."""
        pb = self._pb
        if self._client >= 0 and pb.isConnected(self._client):
            pb.disconnect(self._client)
        self._client = -1

    def __enter__(self) -> Reacher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Pinhole camera with KITTI-like intrinsics and its pose in the street's world frame.

World frame: x to the right of the street, y along the street (forward), z up; the road
surface is the plane z = 0. Camera frame (OpenCV): x right, y down, z forward. A camera
ray for pixel (u, v) (integer = pixel centre) has the camera-frame direction
((u - cx) / fx, (v - cy) / fy, 1), so the ray parameter t of a hit *is* its depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# camera axes expressed in world coordinates at zero yaw/pitch/roll (columns x_c, y_c, z_c)
_BASE = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))


def _mul(a, b) -> tuple:
    """3 x 3 matrix product of nested tuples, in a fixed summation order."""
    return tuple(tuple(a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j]
                       for j in range(3)) for i in range(3))

CAMERA_HEIGHT = 1.65  # metres above the road, as KITTI's left colour camera


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of `height` x `width`."""

    fx: float
    fy: float
    cx: float
    cy: float
    height: int
    width: int

    @classmethod
    def kitti_like(cls, height: int, width: int) -> Intrinsics:
        """fx = fy = 0.58 W, principal point slightly left of and above the centre (KITTI)."""
        f = 0.58 * width
        return cls(fx=f, fy=f, cx=0.491 * width, cy=0.461 * height, height=height, width=width)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "height": self.height, "width": self.width}


@dataclass(frozen=True)
class CameraPose:
    """Camera position (world, metres) and orientation: yaw about world z (left positive,
    0 = looking along +y), pitch about the camera x axis (positive = nose down), roll."""

    x: float
    y: float
    z: float
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    def rotation(self) -> np.ndarray:
        """R_wc: camera-frame vectors -> world-frame vectors (3 x 3, float64).

        Multiplied out in plain Python floats (no BLAS), so it is bit-identical on every
        machine."""
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        rz = ((cy, -sy, 0.0), (sy, cy, 0.0), (0.0, 0.0, 1.0))
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        # pitch positive = looking down: rotates camera +z towards camera +y
        rxt = ((1.0, 0.0, 0.0), (0.0, cp, sp), (0.0, -sp, cp))
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        rzc = ((cr, -sr, 0.0), (sr, cr, 0.0), (0.0, 0.0, 1.0))
        m = _mul(_mul(_mul(rz, _BASE), rxt), rzc)
        return np.array(m, dtype=np.float64)

    def origin(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    def to_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "z": self.z, "yaw": self.yaw, "pitch": self.pitch,
                "roll": self.roll}


def world_to_camera(points: np.ndarray, pose: CameraPose) -> np.ndarray:
    """(..., 3) world points -> camera-frame points (elementwise, no BLAS)."""
    r = pose.rotation()
    d = points - pose.origin()
    return np.stack([d[..., 0] * r[0, j] + d[..., 1] * r[1, j] + d[..., 2] * r[2, j]
                     for j in range(3)], -1)

"""Capture domain: a camera rig and light other than the default KITTI-like capture.

The bundled model is trained on scenes seen through one camera (fx = 0.58 W, 1.65 m above
the road, level) in daylight. A `CaptureDomain` changes what a fleet's own camera would
change: focal length, mounting height and pitch, a colour cast of the sensor, exposure, and
dusk light (low sun, dim ambient light, an orange horizon, a warm cast). The default
instance changes nothing, and the renderer skips every domain step for it, so default output
stays byte-identical (the training cache and synth-val stay valid). Used by
`semarflow synth --bag ... --focal-scale ...` and the domain-shift benchmark
(docs/training.md, "Adapting to your camera").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from semarflow_core.errors import InputError

from .camera import CAMERA_HEIGHT, Intrinsics
from .scene import Scene

F32 = np.float32
DUSK_SUN_ELEVATION = math.radians(4.0)  # sun elevation at dusk = 1
DUSK_SKY_TOP = (0.14, 0.17, 0.34)
DUSK_SKY_HORIZON = (0.95, 0.55, 0.30)
DUSK_CAST = (1.0, 0.82, 0.62)  # warm light, multiplied into the colour cast at dusk = 1


@dataclass(frozen=True)
class CaptureDomain:
    """How the camera and the light differ from the default capture (all neutral here).

    focal_scale: focal length relative to the default 0.58 x image width;
    camera_height: metres above the road; pitch_deg: added nose-down pitch in degrees;
    color_cast: per-channel gain (R, G, B) on linear colour; exposure: overall gain;
    dusk: 0 = the scene's own daylight .. 1 = sun at 4 degrees, dim ambient, dusk sky."""

    focal_scale: float = 1.0
    camera_height: float = CAMERA_HEIGHT
    pitch_deg: float = 0.0
    color_cast: tuple[float, float, float] = (1.0, 1.0, 1.0)
    exposure: float = 1.0
    dusk: float = 0.0

    def __post_init__(self) -> None:
        checks = [
            (0.3 <= self.focal_scale <= 3.0, f"focal scale must be in [0.3, 3], got "
             f"{self.focal_scale}"),
            (0.3 <= self.camera_height <= 5.0, f"camera height must be in [0.3, 5] m, got "
             f"{self.camera_height}"),
            (-20.0 <= self.pitch_deg <= 20.0, f"camera pitch must be in [-20, 20] degrees, "
             f"got {self.pitch_deg}"),
            (len(self.color_cast) == 3 and all(0.0 < c <= 3.0 for c in self.color_cast),
             f"colour cast must be three gains in (0, 3], got {self.color_cast}"),
            (0.0 < self.exposure <= 4.0, f"exposure must be in (0, 4], got {self.exposure}"),
            (0.0 <= self.dusk <= 1.0, f"dusk must be in [0, 1], got {self.dusk}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise InputError(msg)
        object.__setattr__(self, "color_cast", tuple(float(c) for c in self.color_cast))

    @property
    def is_default(self) -> bool:
        return self == CaptureDomain()

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "color_cast": list(self.color_cast)}

    @classmethod
    def from_dict(cls, data: dict | None) -> CaptureDomain:
        """A domain from `to_dict` output (or None = the default)."""
        if not data:
            return cls()
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise InputError(f"unknown capture-domain option(s): {', '.join(sorted(unknown))}")
        return cls(**{k: (tuple(v) if k == "color_cast" else float(v)) for k, v in data.items()})

    def intrinsics(self, height: int, width: int) -> Intrinsics:
        """The default intrinsics with the focal length scaled (principal point kept)."""
        k = Intrinsics.kitti_like(height, width)
        if self.focal_scale == 1.0:
            return k
        return dataclasses.replace(k, fx=k.fx * self.focal_scale, fy=k.fy * self.focal_scale)

    def apply_scene(self, scene: Scene) -> Scene:
        """The scene with the camera mounted as this domain says and dusk light."""
        if self.is_default:
            return scene
        ego = dataclasses.replace(scene.ego, height=float(self.camera_height),
                                  pitch0=scene.ego.pitch0 + math.radians(self.pitch_deg))
        changes: dict = {"ego": ego}
        if self.dusk > 0:
            d = self.dusk
            sx, sy, sz = scene.sun
            elev = math.asin(max(-1.0, min(1.0, sz / math.sqrt(sx * sx + sy * sy + sz * sz))))
            azim = math.atan2(sy, sx)
            elev = elev + d * (DUSK_SUN_ELEVATION - elev)
            changes["sun"] = (math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim),
                              math.sin(elev))
            changes["ambient"] = scene.ambient * (1.0 - 0.5 * d)

            def mix(a, b):
                return tuple(x + d * (y - x) for x, y in zip(a, b, strict=True))

            changes["sky_top"] = mix(scene.sky_top, DUSK_SKY_TOP)
            changes["sky_horizon"] = mix(scene.sky_horizon, DUSK_SKY_HORIZON)
        return dataclasses.replace(scene, **changes)

    def channel_gains(self) -> np.ndarray:
        """Per-channel gain (3,) on linear colour: cast x exposure x dusk's warm light."""
        warm = [1.0 + self.dusk * (c - 1.0) for c in DUSK_CAST]
        return np.array([c * w * self.exposure for c, w in zip(self.color_cast, warm,
                                                               strict=True)], F32)

    def apply_color(self, rgb: np.ndarray) -> np.ndarray:
        """Linear colours (H x W x 3 float32) as this domain's sensor records them."""
        if self.is_default:
            return rgb
        return rgb * self.channel_gains()


DEFAULT_DOMAIN = CaptureDomain()

"""Scene description: rigid objects made of boxes and ellipsoids, their planar motion, the
ground layout, the sun and the ego trajectory; and the flat per-frame primitive table the
ray caster reads.

Every object moves rigidly in the ground plane (x, y, yaw as functions of time), so a
surface point's motion between two frames is exactly the object's pose change; that is what
makes the ground-truth flow exact. Object 0 is the static world (ground, buildings, poles...).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .camera import CAMERA_HEIGHT, CameraPose

FRAME_RATE_HZ = 10.0
FRAME_DT = 1.0 / FRAME_RATE_HZ

# primitive shapes
BOX, ELLIPSOID, PLANE = 0, 1, 2

# materials (how a surface is textured; the class is carried separately as a trainId)
M_GROUND, M_SIDEWALK, M_BUILDING, M_WALL, M_FENCE, M_POLE, M_SIGN, M_TLIGHT = range(8)
M_FOLIAGE, M_TRUNK, M_CAR_BODY, M_CAR_CABIN, M_TRUCK, M_BUS, M_CLOTH, M_SKIN = range(8, 16)
M_BIKE = 16
NUM_MATERIALS = 17


@dataclass
class Prim:
    """One box or ellipsoid in its object's frame (half extents / radii in metres).

    `params` are material parameters (meaning per material, see textures.py)."""

    shape: int
    center: tuple[float, float, float]
    half: tuple[float, float, float]
    material: int
    train_id: int
    color: tuple[float, float, float]
    color2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    tex_seed: int = 0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    casts_shadow: bool = False


@dataclass
class Motion:
    """Planar rigid motion: start pose (x0, y0, yaw0) at t = 0, constant speed along the
    heading (local +x axis, world direction (cos yaw, sin yaw)) and constant yaw rate."""

    x0: float = 0.0
    y0: float = 0.0
    yaw0: float = 0.0
    speed: float = 0.0
    yaw_rate: float = 0.0

    @property
    def moving(self) -> bool:
        return self.speed != 0.0 or self.yaw_rate != 0.0

    def pose(self, t: float) -> tuple[float, float, float]:
        """(x, y, yaw) at time t seconds (a circular arc, or a line when yaw_rate = 0)."""
        yaw = self.yaw0 + self.yaw_rate * t
        if abs(self.yaw_rate) < 1e-9:
            return (self.x0 + self.speed * t * math.cos(self.yaw0),
                    self.y0 + self.speed * t * math.sin(self.yaw0), yaw)
        r = self.speed / self.yaw_rate
        return (self.x0 + r * (math.sin(yaw) - math.sin(self.yaw0)),
                self.y0 - r * (math.cos(yaw) - math.cos(self.yaw0)), yaw)


@dataclass
class SceneObject:
    """A rigid object: primitives in its own frame plus its motion."""

    kind: str
    prims: list[Prim]
    motion: Motion = field(default_factory=Motion)


@dataclass
class EgoMotion:
    """Camera trajectory: start pose, forward speed (m/s), yaw rate (rad/s) and a small
    pitch oscillation (amplitude rad, frequency Hz, phase rad) around `pitch0`."""

    x0: float = 0.0
    y0: float = 0.0
    yaw0: float = 0.0
    speed: float = 10.0
    yaw_rate: float = 0.0
    pitch0: float = 0.0
    pitch_amp: float = 0.0
    pitch_freq: float = 1.0
    pitch_phase: float = 0.0
    height: float = CAMERA_HEIGHT
    # set by generators 2 and 3 (0 = none, the pose is then exactly that of generator 1): roll
    # oscillation (amplitude rad, Hz, phase) and vertical bounce of the camera (m, Hz, phase)
    roll_amp: float = 0.0
    roll_freq: float = 1.0
    roll_phase: float = 0.0
    bounce_amp: float = 0.0
    bounce_freq: float = 1.0
    bounce_phase: float = 0.0

    def pose(self, t: float) -> CameraPose:
        # heading angle yaw measured from +y; the direction of travel is (-sin yaw, cos yaw)
        m = Motion(self.x0, self.y0, self.yaw0 + math.pi / 2, self.speed, self.yaw_rate)
        x, y, heading = m.pose(t)
        pitch = self.pitch0 + self.pitch_amp * math.sin(
            2.0 * math.pi * self.pitch_freq * t + self.pitch_phase)
        roll, z = 0.0, self.height
        if self.roll_amp:
            roll = self.roll_amp * math.sin(2.0 * math.pi * self.roll_freq * t + self.roll_phase)
        if self.bounce_amp:
            z = z + self.bounce_amp * math.sin(
                2.0 * math.pi * self.bounce_freq * t + self.bounce_phase)
        return CameraPose(x, y, z, yaw=heading - math.pi / 2, pitch=pitch, roll=roll)


@dataclass
class GroundLayout:
    """Where the ground plane (z = 0) is road and where terrain, and its markings.

    Road: x in [road_left, road_right] for every y, plus the crossing street
    y in [cross_y0, cross_y1] (when has_crossing). Lane lines at `lane_lines` (x), dashed
    where `dashed` is True; solid edge lines at the road borders."""

    road_left: float = -7.0
    road_right: float = 3.5
    lane_lines: tuple[float, ...] = (-1.75,)
    dashed: tuple[bool, ...] = (True,)
    has_crossing: bool = False
    cross_y0: float = 0.0
    cross_y1: float = 0.0
    asphalt: tuple[float, float, float] = (0.32, 0.32, 0.33)
    terrain: tuple[float, float, float] = (0.30, 0.38, 0.18)
    tex_seed: int = 1
    zebra: bool = False

    def to_dict(self) -> dict:
        return {"road_left": self.road_left, "road_right": self.road_right,
                "lane_lines": list(self.lane_lines), "has_crossing": self.has_crossing,
                "cross_y": [self.cross_y0, self.cross_y1]}


@dataclass
class Scene:
    """Everything needed to render any frame of a scene."""

    objects: list[SceneObject]
    ground: GroundLayout
    ego: EgoMotion
    sun: tuple[float, float, float] = (0.4, 0.3, 0.866)
    ambient: float = 0.5
    sky_seed: int = 3
    sky_top: tuple[float, float, float] = (0.35, 0.55, 0.85)
    sky_horizon: tuple[float, float, float] = (0.80, 0.85, 0.90)
    cloudiness: float = 0.5
    seed: int = 0
    # number of the generator that built the scene (training.synth.generators): its
    # materials, sky and light model render it
    version: int = 1
    # coloured light (lighting.COLOURED_LIGHT, generators 2 and 3): sun and sky-light
    # colours (linear RGB gains) and the distance (m) at which aerial haze reaches half
    # strength (0 = no haze)
    sun_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    sky_light: tuple[float, float, float] = (1.0, 1.0, 1.0)
    haze_dist: float = 0.0
    # camera tone curve (tone.py; generator 3 draws it per scene); 1.0, 1.0 = linear
    tone_contrast: float = 1.0
    tone_gamma: float = 1.0

    def frozen(self) -> Scene:
        """The same scene with every object standing still (the ego camera still moves)."""
        objs = [SceneObject(o.kind, o.prims, Motion(*o.motion.pose(0.0)))
                for o in self.objects]
        return dataclasses.replace(self, objects=objs)

    def table(self, t: float) -> PrimTable:
        return PrimTable.build(self, t)


@dataclass
class PrimTable:
    """All primitives of a scene at one instant, as flat arrays (index = primitive id).

    Primitive 0 is the ground plane. World pose per primitive: centre (P x 3), yaw as
    cos/sin; `obj` = owning object index; `obj_pose` = (x, y, yaw) of every object."""

    shape: np.ndarray
    center: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    half: np.ndarray
    material: np.ndarray
    train_id: np.ndarray
    color: np.ndarray
    color2: np.ndarray
    tex_seed: np.ndarray
    params: np.ndarray
    shadow: np.ndarray
    obj: np.ndarray
    obj_pose: np.ndarray
    obj_moving: np.ndarray
    geo: np.ndarray = None  # 8 x P float32 rows: cos, sin, cx, cy, cz, hx, hy, hz

    def __post_init__(self) -> None:
        if self.geo is None:
            self.geo = np.stack([self.cos, self.sin, *self.center.T, *self.half.T]).astype(
                np.float32)
        # the same as Python floats per primitive, for the ray caster's per-primitive setup
        self.rows = [(int(sh), *g) for sh, g in zip(
            self.shape.tolist(), np.stack([self.cos, self.sin, *self.center.T,
                                           *self.half.T], 1).tolist(), strict=True)]

    @classmethod
    def build(cls, scene: Scene, t: float) -> PrimTable:
        rows = [(PLANE, (0.0, 0.0, 0.0), 1.0, 0.0, (0.0, 0.0, 0.0), M_GROUND, 0,
                 scene.ground.asphalt, scene.ground.terrain, scene.ground.tex_seed,
                 (0.0, 0.0, 0.0, 0.0), False, 0)]
        poses, moving = [], []
        for oi, obj in enumerate(scene.objects):
            ox, oy, oyaw = obj.motion.pose(t)
            poses.append((ox, oy, oyaw))
            moving.append(obj.motion.moving)
            co, so = math.cos(oyaw), math.sin(oyaw)
            for p in obj.prims:
                cx, cy, cz = p.center
                wc = (ox + co * cx - so * cy, oy + so * cx + co * cy, cz)
                yaw = oyaw + p.yaw
                rows.append((p.shape, wc, math.cos(yaw), math.sin(yaw), p.half, p.material,
                             p.train_id, p.color, p.color2, p.tex_seed, p.params,
                             p.casts_shadow, oi))
        cols = list(zip(*rows, strict=True))
        f32 = np.float32
        return cls(
            shape=np.array(cols[0], np.int8), center=np.array(cols[1], np.float64),
            cos=np.array(cols[2], np.float64), sin=np.array(cols[3], np.float64),
            half=np.array(cols[4], np.float64), material=np.array(cols[5], np.int16),
            train_id=np.array(cols[6], np.uint8), color=np.array(cols[7], f32),
            color2=np.array(cols[8], f32), tex_seed=np.array(cols[9], np.int64),
            params=np.array(cols[10], f32), shadow=np.array(cols[11], bool),
            obj=np.array(cols[12], np.int32), obj_pose=np.array(poses, np.float64),
            obj_moving=np.array(moving, bool))

    def __len__(self) -> int:
        return len(self.shape)

"""Road scenes for drivable free-space segmentation: the configuration, the camera and the scene layout.

A scene is drawn from a seed by :func:`road_scene` and rendered by :mod:`freespace.synth.road_render`.

Frames (metres):

* **world**: origin on the ground straight below the camera, x right, y down (gravity), z forward along the
  car's heading (horizontal). The ground is the plane y = 0; the camera centre is at (0, -h, 0).
* **camera** (sensor frame): x right, y down, z along the optical axis. ``world_from_camera`` rotates by the
  pitch (positive looks down) about x, then the roll (positive turns the camera's x axis towards its y axis, so the
  scene appears turned anticlockwise) about z, and translates by (0, -h, 0).
* **road**: ``s`` the arc length along the road's reference line (the line between the ego-direction lanes and
  the opposite lanes), ``d`` the lateral offset from it, positive to the right. The reference line is an arc of
  constant curvature ``kappa`` (1/m, positive bends right; 0 straight). The camera stands at ``s = 0``,
  ``d = d_cam`` with its heading turned ``yaw`` (positive to the right) from the road's tangent.

Right-hand traffic: the ego-direction lanes are at ``d > 0`` (the ego lane among them), the opposite lanes at
``d < 0``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np

from freespace.core import validate
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import RoadCamera

#: BDD100K ``scene`` values the simulator draws.
SCENES: tuple[str, ...] = ("city street", "highway", "residential")
#: Conditions the simulator renders (``glare`` is BDD100K's timeofday ``dawn/dusk`` with a low sun ahead).
CONDITIONS: tuple[str, ...] = ("night", "glare", "rain", "unmarked", "construction")
#: BDD100K categories of the objects the simulator places.
CATEGORIES: tuple[str, ...] = ("car", "truck", "bus", "person", "traffic cone", "traffic sign")

#: 2018 BDD100K drivable ids.
BACKGROUND, DIRECT, ALTERNATIVE = 0, 1, 2

Range = tuple[float, float]
#: A linear RGB colour (or light), each channel >= 0.
RGB = tuple[float, float, float]


# --- configuration ---


def _range(value: object, name: str, low: float, high: float, *, integer: bool = False) -> tuple[Any, Any]:
    return validate.pair("", name, value, low, high, integer=integer)


def _prob(value: object, name: str) -> float:
    return validate.probability("", name, value)


def _nonneg(value: object, name: str, high: float) -> float:
    return validate.number("", name, value, 0.0, high)


@dataclass(frozen=True)
class RoadConfig:
    """How road frames are drawn. Ranges are ``(low, high)`` and sampled uniformly per frame.

    Attributes:
        width, height: image size, pixels (16..8192 each; BDD100K frames are 1280 x 720).
        hfov_deg: horizontal field of view, degrees; square pixels, ``fx = fy = (W / 2) / tan(hfov / 2)``, the
            principal point at the image centre ``((W - 1) / 2, (H - 1) / 2)`` (pixel centres at integers).
        intrinsics: ``(fx, fy, cx, cy)`` pixels, used instead of ``hfov_deg`` when given.
        camera_height_m: camera height above the ground, metres.
        pitch_deg: downward tilt of the optical axis, degrees (positive looks down).
        roll_deg: roll about the optical axis, degrees.
        yaw_deg: heading relative to the road's tangent, degrees (positive to the right).
        lateral_offset_m: the camera's offset from the ego lane's centre, metres (positive right).
        lane_width_m: lane width, metres.
        lanes_ego_side: lanes in the ego direction (the ego lane is one of them), integers >= 1.
        lanes_other_side: opposite-direction lanes, integers >= 0.
        max_curvature: the largest |curvature| drawn, 1/m (1/150: a 150 m radius).
        p_straight: probability of a straight road (curvature 0).
        scene_weights: relative weights of ``city street``, ``highway``, ``residential``.
        scene: draw only this scene (one of :data:`SCENES`), or None.
        conditions: render exactly these conditions (a subset of :data:`CONDITIONS`; ``()`` a clear day), or
            None to draw them with the probabilities below.
        p_night, p_glare, p_rain, p_unmarked, p_construction: probability of each condition.
        p_hood: probability that the car's hood shows at the bottom (BDD100K: most frames).
        vehicle_density, pedestrian_density: multipliers of the numbers of vehicles and pedestrians (0: none).
        p_lead_vehicle: probability of a vehicle ahead in the ego lane.
        lead_distance_m: how far ahead that vehicle's rear is, metres.
        Which road is ``alternative`` follows what the image shows (BDD100K's annotators mark the lanes one may
        move into): lanes of the ego direction beside the ego lane always; the opposite lanes when the centre
        line may be crossed (dashed, dashed on the ego side of a double line, no centre line, or no markings at
        all), never behind a solid double line, a painted, grass or barrier median; parking strips (2.1-2.6 m of
        asphalt beyond the outer lane) when their side's lanes are alternative. Highway shoulders, the narrow
        asphalt strips at a kerb and everything off the road are background.
        p_intersection: probability of a crossing street (labelled ``alternative``) in city and residential scenes.
        parking_scale: multiplies the probability of a parking strip on each side of a city street (0.7) or a
            residential street (0.45); 0: none.
        p_parking_alternative: probability that a parking strip beside alternative lanes is labelled
            ``alternative`` (1: always, as the simulator has done; below 1 the rest are background).
        drivable_under_objects: False (BDD100K's convention, and the data sets' default): the drivable map holds
            the visible road only, objects occlude it, and the loader's default ``"standing"`` policy makes each
            object standing on the drivable area an obstacle (class 3). True: the road hidden by vehicles, people
            and cones is labelled too, so the loader's ``"drivable"`` policy turns exactly those object pixels
            into obstacles.
        ego_stops_at_lead: the ego lane's label ends at the rear of the vehicle ahead in it (BDD100K's habit).
        jpeg_quality: JPEG quality range the data set writer draws from (BDD100K frames look like ~75..90).
        noise: sensor noise multiplier (0: none).
        max_distance_m: the road and the scenery end this far ahead, metres.
    """

    width: int = 640
    height: int = 360
    hfov_deg: Range = (60.0, 70.0)
    intrinsics: tuple[float, float, float, float] | None = None
    camera_height_m: Range = (1.2, 1.6)
    pitch_deg: Range = (-1.0, 4.0)
    roll_deg: Range = (-1.5, 1.5)
    yaw_deg: Range = (-2.0, 2.0)
    lateral_offset_m: Range = (-0.35, 0.35)
    lane_width_m: Range = (3.0, 3.7)
    lanes_ego_side: tuple[int, int] = (1, 3)
    lanes_other_side: tuple[int, int] = (1, 3)
    max_curvature: float = 1.0 / 150.0
    p_straight: float = 0.4
    scene_weights: tuple[float, float, float] = (0.5, 0.25, 0.25)
    scene: str | None = None
    conditions: tuple[str, ...] | None = None
    p_night: float = 0.3
    p_glare: float = 0.1
    p_rain: float = 0.15
    p_unmarked: float = 0.1
    p_construction: float = 0.1
    p_hood: float = 0.8
    vehicle_density: float = 1.0
    pedestrian_density: float = 1.0
    p_lead_vehicle: float = 0.6
    lead_distance_m: Range = (7.0, 45.0)
    p_intersection: float = 0.15
    parking_scale: float = 1.0
    p_parking_alternative: float = 1.0
    drivable_under_objects: bool = False
    ego_stops_at_lead: bool = True
    jpeg_quality: tuple[int, int] = (75, 92)
    noise: float = 1.0
    max_distance_m: float = 400.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 16 <= v <= 8192:
                raise FreespaceInputError(f"RoadConfig.{name} must be an integer in [16, 8192] pixels, got {v!r}")
        set_ = object.__setattr__
        set_(self, "hfov_deg", _range(self.hfov_deg, "RoadConfig.hfov_deg", 10.0, 150.0))
        if self.intrinsics is not None:
            k = self.intrinsics
            if (
                not isinstance(k, tuple | list)
                or len(k) != 4
                or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in k)
            ):
                raise FreespaceInputError(f"RoadConfig.intrinsics must be (fx, fy, cx, cy) pixels, got {k!r}")
            if k[0] <= 0 or k[1] <= 0:
                raise FreespaceInputError(f"RoadConfig.intrinsics fx and fy must be > 0, got {k!r}")
            set_(self, "intrinsics", tuple(float(v) for v in k))
        set_(self, "camera_height_m", _range(self.camera_height_m, "RoadConfig.camera_height_m", 0.3, 5.0))
        set_(self, "pitch_deg", _range(self.pitch_deg, "RoadConfig.pitch_deg", -20.0, 20.0))
        set_(self, "roll_deg", _range(self.roll_deg, "RoadConfig.roll_deg", -10.0, 10.0))
        set_(self, "yaw_deg", _range(self.yaw_deg, "RoadConfig.yaw_deg", -20.0, 20.0))
        set_(self, "lateral_offset_m", _range(self.lateral_offset_m, "RoadConfig.lateral_offset_m", -1.5, 1.5))
        set_(self, "lane_width_m", _range(self.lane_width_m, "RoadConfig.lane_width_m", 2.0, 6.0))
        set_(self, "lead_distance_m", _range(self.lead_distance_m, "RoadConfig.lead_distance_m", 3.0, 200.0))
        set_(self, "lanes_ego_side", _range(self.lanes_ego_side, "RoadConfig.lanes_ego_side", 1, 6, integer=True))
        set_(self, "lanes_other_side", _range(self.lanes_other_side, "RoadConfig.lanes_other_side", 0, 6, integer=True))
        set_(self, "max_curvature", _nonneg(self.max_curvature, "RoadConfig.max_curvature", 0.05))
        for name in (
            "p_straight", "p_night", "p_glare", "p_rain", "p_unmarked", "p_construction", "p_hood",
            "p_lead_vehicle", "p_intersection", "p_parking_alternative",
        ):  # fmt: skip
            set_(self, name, _prob(getattr(self, name), f"RoadConfig.{name}"))
        w = self.scene_weights
        if (
            not isinstance(w, tuple | list)
            or len(w) != len(SCENES)
            or not all(isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v < math.inf for v in w)
            or sum(w) <= 0
        ):
            raise FreespaceInputError(
                f"RoadConfig.scene_weights must be {len(SCENES)} numbers >= 0 (for {', '.join(SCENES)}) with a "
                f"positive sum, got {w!r}"
            )
        set_(self, "scene_weights", tuple(float(v) for v in w))
        if self.scene is not None and self.scene not in SCENES:
            raise FreespaceInputError(f"RoadConfig.scene must be one of {SCENES} or None, got {self.scene!r}")
        if self.conditions is not None:
            c = self.conditions
            if isinstance(c, str) or not isinstance(c, tuple | list) or not all(x in CONDITIONS for x in c):
                raise FreespaceInputError(f"RoadConfig.conditions must be None or a tuple of {CONDITIONS}, got {c!r}")
            set_(self, "conditions", tuple(x for x in CONDITIONS if x in c))
        set_(self, "vehicle_density", _nonneg(self.vehicle_density, "RoadConfig.vehicle_density", 10.0))
        set_(self, "pedestrian_density", _nonneg(self.pedestrian_density, "RoadConfig.pedestrian_density", 10.0))
        set_(self, "noise", _nonneg(self.noise, "RoadConfig.noise", 10.0))
        set_(self, "parking_scale", _nonneg(self.parking_scale, "RoadConfig.parking_scale", 1.0 / 0.7))
        for name in ("drivable_under_objects", "ego_stops_at_lead"):
            if not isinstance(getattr(self, name), bool):
                raise FreespaceInputError(f"RoadConfig.{name} must be True or False, got {getattr(self, name)!r}")
        set_(self, "jpeg_quality", _range(self.jpeg_quality, "RoadConfig.jpeg_quality", 1, 100, integer=True))
        m = self.max_distance_m
        if isinstance(m, bool) or not isinstance(m, int | float) or not 20.0 <= m <= 5000.0:
            raise FreespaceInputError(f"RoadConfig.max_distance_m must be in [20, 5000] metres, got {m!r}")
        set_(self, "max_distance_m", float(m))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (tuples as lists); :meth:`from_dict` reads them back."""
        out = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RoadConfig:
        """Build from :meth:`to_dict`'s form; missing keys take their defaults.

        Raises:
            FreespaceInputError: unknown keys or invalid values.
        """
        if not isinstance(data, Mapping):
            raise FreespaceInputError(f"a RoadConfig must be given as an object, got {type(data).__name__}")
        unknown, known = validate.unknown_keys(cls, data)
        if unknown:
            raise FreespaceInputError(f"RoadConfig has no fields {unknown}; known: {known}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


# --- camera ---


# --- road geometry ---


@dataclass(frozen=True)
class Band:
    """A strip of ground between lateral offsets ``d0 < d1`` (metres) along the whole road.

    Attributes:
        d0, d1: lateral extent, metres (positive right of the reference line).
        material: ``asphalt``, ``shoulder``, ``gutter``, ``sidewalk``, ``grass``, ``dirt``, ``median``, ``gravel``.
        label: 2018 BDD100K drivable id (0 background, 1 direct, 2 alternative).
    """

    d0: float
    d1: float
    material: str
    label: int


@dataclass(frozen=True)
class Marking:
    """A painted line along the road at lateral offset ``d`` (its centre), metres.

    Attributes:
        d: centre, metres.
        width: metres.
        color: ``white`` or ``yellow``.
        dash: dash length, metres; 0 for a solid line.
        gap: gap length between dashes, metres.
        phase: arc length where the first dash starts, metres.
    """

    d: float
    width: float
    color: str
    dash: float = 0.0
    gap: float = 0.0
    phase: float = 0.0


@dataclass(frozen=True)
class Wall:
    """A vertical surface following the road at lateral offset ``d`` (metres): kerb faces, barriers, tree lines.

    Attributes:
        d: lateral offset, metres.
        y_top, y_bottom: vertical extent in the world frame (y down: ``y_top < y_bottom <= 0``), metres.
        material: ``kerb``, ``barrier``, ``guardrail``, ``treeline``, ``hedge``, ``noisewall``.
        s0, s1: extent along the road, metres.
        gaps: ``(s_start, s_end)`` intervals without the wall (a crossing street), metres.
        jag: for ``treeline`` and ``hedge``: amplitude of the height's variation along the road, metres.
        seed: texture seed.
    """

    d: float
    y_top: float
    y_bottom: float
    material: str
    s0: float
    s1: float
    gaps: tuple[tuple[float, float], ...] = ()
    jag: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class Road:
    """The road: reference arc, the camera's place on it, lateral bands, markings and walls.

    Attributes:
        curvature: 1/m, positive bends right.
        d_cam: the camera's lateral offset from the reference line, metres.
        yaw: the camera's heading relative to the road tangent at s = 0, radians, positive right.
        bands: lateral strips, sorted by ``d0``, contiguous.
        outside: material beyond the outermost bands.
        markings: painted lines.
        walls: road-following vertical surfaces.
        ego_lane: ``(d0, d1)`` of the ego lane, metres.
        lead_s: arc length of the rear of the vehicle ahead in the ego lane, metres (inf: none).
        crossing: ``(s0, s1)`` of a crossing street (labelled alternative), or None.
        s_end: the road and its scenery end at this arc length, metres.
        crosswalk: ``(s0, s1)`` of zebra stripes across the road, or None.
        lanes: ``(d0, d1)`` of every ego-direction lane (the ego lane among them), metres.
        opposite_lanes: ``(d0, d1)`` of every opposite-direction lane, metres.
    """

    curvature: float
    d_cam: float
    yaw: float
    bands: tuple[Band, ...]
    outside: str
    markings: tuple[Marking, ...]
    walls: tuple[Wall, ...]
    ego_lane: tuple[float, float]
    lead_s: float
    crossing: tuple[float, float] | None
    s_end: float
    crosswalk: tuple[float, float] | None = None
    lanes: tuple[tuple[float, float], ...] = ()
    opposite_lanes: tuple[tuple[float, float], ...] = ()

    def to_road(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ground coordinates x, z (any shape, metres) -> road s, d (same shape, metres)."""
        c, sn = math.cos(self.yaw), math.sin(self.yaw)
        X = self.d_cam + x * c + z * sn
        Z = -x * sn + z * c
        return arc_sd(self.curvature, X, Z)

    def to_world(self, s: np.ndarray | float, d: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Road s, d (metres) -> world ground x, z (metres)."""
        k = self.curvature
        s = np.asarray(s, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        a = k * s
        if k == 0.0:
            x0, z0 = np.zeros_like(s), s
        else:
            x0, z0 = (1.0 - np.cos(a)) / k, np.sin(a) / k
        X = x0 + d * np.cos(a)
        Z = z0 - d * np.sin(a)
        c, sn = math.cos(self.yaw), math.sin(self.yaw)
        return (X - self.d_cam) * c - Z * sn, (X - self.d_cam) * sn + Z * c

    def heading(self, s: np.ndarray | float) -> np.ndarray:
        """World heading (radians from +z towards +x) of the road's tangent at arc length ``s``."""
        return self.curvature * np.asarray(s, dtype=np.float64) - self.yaw


def arc_sd(kappa: float, X: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Road-aligned ground coordinates (X right, Z forward at s = 0; metres) -> arc length s and offset d.

    For the arc of curvature ``kappa`` through the origin with tangent +Z, ``d = (1 - q) / kappa`` with
    ``q = sqrt((1 - kappa X)^2 + (kappa Z)^2)`` (the signed distance from the arc), written as
    ``(2 X - kappa (X^2 + Z^2)) / (1 + q)`` so that ``kappa = 0`` gives ``d = X`` without cancellation;
    ``s = atan2(kappa Z, 1 - kappa X) / kappa`` (``Z`` when straight).
    """
    if kappa == 0.0:
        return Z.copy(), X.copy()
    u = 1.0 - kappa * X
    w = kappa * Z
    q = np.sqrt(u * u + w * w)
    d = (2.0 * X - kappa * (X * X + Z * Z)) / (1.0 + q)
    s = np.arctan2(w, u) / kappa
    return s, d


# --- objects ---


@dataclass(frozen=True)
class Part:
    """One solid of an object or of the scenery, in the world frame (metres).

    Attributes:
        shape: ``box`` (size = full extents x, y, z in its own frame), ``hull`` (a box with its top front and top
            rear edges and its four vertical edges cut off by planes: see ``cuts``), ``cyl`` (vertical cylinder:
            size = (radius, height, radius)), ``wheel`` (cylinder along its x axis: size = (width, radius,
            radius)), ``cone`` (vertical: size = (bottom radius, height, top radius)), ``ellipsoid`` (radii x, y, z).
        center: the part's centre (box, ellipsoid, wheel) or the centre of its base (cyl, cone), world, metres.
        yaw: rotation about the world's vertical axis, radians: the part's z axis is (sin yaw, 0, cos yaw).
        size: see ``shape``.
        material: texture and shading: ``body``, ``cabin``, ``tyre``, ``cargo``, ``bus``, ``skin``, ``cloth``,
            ``cone``, ``building``, ``house``, ``foliage``, ``bark``, ``pole``, ``lamp``, ``sign``, ``base``.
        color: linear RGB albedo, 0..1.
        obj: index of the object (in :attr:`RoadScene.objects`) it belongs to, or -1 for scenery.
        seed: texture seed.
        front: for vehicles: +1 when the part's +z is the vehicle's front.
        lights: for vehicles: 1 when its lights are on (night or brake lights), else 0.
        cuts: ``hull`` only: (front, rear, corner) metres: the top face is shortened by ``front`` at the front and
            ``rear`` at the back by planes through the bottom front and rear edges (windscreen, rear window), and
            the vertical edges are chamfered by ``corner``.
    """

    shape: str
    center: tuple[float, float, float]
    yaw: float
    size: tuple[float, float, float]
    material: str
    color: tuple[float, float, float]
    obj: int = -1
    seed: int = 0
    front: int = 1
    lights: float = 0.0
    cuts: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SceneObject:
    """An object with a BDD100K category, made of parts.

    Attributes:
        category: ``car``, ``truck``, ``bus``, ``person``, ``traffic cone``, ``traffic sign``.
        s, d: its footprint centre on the road, metres.
        length, width, height: metres.
        yaw: world heading, radians.
        oncoming: True when it drives towards the camera.
    """

    category: str
    s: float
    d: float
    length: float
    width: float
    height: float
    yaw: float
    oncoming: bool = False


@dataclass(frozen=True)
class Light:
    """A point light (street lamp, head lamps), world metres; ``intensity`` in linear radiance units at 1 m."""

    position: tuple[float, float, float]
    color: tuple[float, float, float]
    intensity: float
    spot: tuple[float, float, float] | None = None  # unit direction of a spot light's axis
    spot_width: float = 0.0  # radians (Gaussian width); 0: omni


@dataclass(frozen=True)
class Look:
    """Per-frame appearance: light, sky, materials, camera response.

    Angles in radians; colours linear RGB; ``sun_dir`` points from the ground towards the sun (world, y down).
    """

    timeofday: str
    weather: str
    sun_dir: tuple[float, float, float]
    sun_color: tuple[float, float, float]
    sky_zenith: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    ambient: tuple[float, float, float]
    clouds: float
    haze_m: float
    asphalt: tuple[float, float, float]
    asphalt_var: float
    wet: float
    exposure_bias: float
    white_balance: tuple[float, float, float]
    saturation: float
    noise: float
    hood: tuple[float, float, float, float] | None  # (top row fraction, side drop fraction, asymmetry, shade)
    hood_color: tuple[float, float, float]
    rain: float
    glare: float
    shadows: bool
    jpeg_quality: int
    headlights: bool
    seed: int


@dataclass(frozen=True)
class RoadScene:
    """Everything :func:`~freespace.synth.road_render.render_road` needs to draw one frame."""

    camera: RoadCamera
    road: Road
    parts: tuple[Part, ...]
    objects: tuple[SceneObject, ...]
    lights: tuple[Light, ...]
    look: Look
    scene: str
    conditions: tuple[str, ...]
    seed: int

    @property
    def attributes(self) -> dict[str, Any]:
        """BDD100K frame attributes: weather, scene, timeofday, tags (``unmarked``, ``construction``, ...)."""
        tags = [c for c in ("unmarked", "construction", "glare") if c in self.conditions]
        return {"weather": self.look.weather, "scene": self.scene, "timeofday": self.look.timeofday, "tags": tags}


# --- sampling ---


def _u(rng: np.random.Generator, r: Range) -> float:
    return float(r[0]) if r[0] == r[1] else float(rng.uniform(r[0], r[1]))


def _choice(rng: np.random.Generator, items: tuple[Any, ...], weights: tuple[float, ...] | None = None) -> Any:
    if weights is None:
        return items[int(rng.integers(len(items)))]
    p = np.asarray(weights, dtype=np.float64)
    return items[int(rng.choice(len(items), p=p / p.sum()))]


def _srgb(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """sRGB 0..255 -> linear 0..1."""
    out = []
    for c in rgb:
        x = c / 255.0
        out.append(x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4)
    return (out[0], out[1], out[2])


def _jitter(rng: np.random.Generator, rgb: tuple[float, float, float], amount: float) -> tuple[float, float, float]:
    f = 1.0 + amount * rng.uniform(-1.0, 1.0, 3)
    g = 1.0 + amount * rng.uniform(-1.0, 1.0)
    return tuple(float(min(max(c * fi * g, 0.0), 1.0)) for c, fi in zip(rgb, f, strict=True))  # type: ignore[return-value]


# Car paints, sRGB (share of cars on the road: white, black, grey, silver, blue, red, other).
_PAINTS: tuple[tuple[tuple[int, int, int], float], ...] = (
    ((225, 226, 228), 0.24), ((22, 23, 26), 0.2), ((95, 98, 103), 0.17), ((165, 168, 172), 0.15),
    ((30, 50, 95), 0.09), ((140, 20, 22), 0.08), ((70, 30, 20), 0.02), ((40, 70, 45), 0.02), ((190, 170, 130), 0.03),
)  # fmt: skip
_CLOTHES: tuple[tuple[int, int, int], ...] = (
    (25, 25, 30), (40, 45, 60), (60, 60, 65), (110, 30, 30), (30, 50, 90), (150, 140, 120), (200, 200, 200),
    (70, 90, 60),
)  # fmt: skip
_SKIN: tuple[tuple[int, int, int], ...] = ((230, 190, 160), (200, 150, 110), (150, 100, 70), (90, 60, 40))
_BUILDINGS: tuple[tuple[int, int, int], ...] = (
    (150, 70, 50), (120, 60, 45), (190, 175, 150), (160, 150, 140), (120, 120, 125), (215, 210, 200),
    (90, 85, 80), (175, 160, 120), (100, 110, 120),
)  # fmt: skip
_HOUSES: tuple[tuple[int, int, int], ...] = (
    (225, 222, 215), (200, 190, 170), (170, 180, 185), (150, 120, 95), (210, 200, 160), (120, 130, 140),
)  # fmt: skip


def _paint(rng: np.random.Generator) -> tuple[float, float, float]:
    colors = tuple(c for c, _ in _PAINTS)
    weights = tuple(w for _, w in _PAINTS)
    return _jitter(rng, _srgb(_choice(rng, colors, weights)), 0.08)


def sample_camera(rng: np.random.Generator, config: RoadConfig) -> RoadCamera:
    """Draw the camera's intrinsics, height, pitch and roll from ``config``."""
    w, h = config.width, config.height
    hfov = math.radians(_u(rng, config.hfov_deg))
    if config.intrinsics is not None:
        fx, fy, cx, cy = config.intrinsics
    else:
        fx = fy = (w / 2.0) / math.tan(hfov / 2.0)
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    height_m = _u(rng, config.camera_height_m)
    pitch_deg, roll_deg = _u(rng, config.pitch_deg), _u(rng, config.roll_deg)
    intrinsics = PinholeIntrinsics(float(fx), float(fy), float(cx), float(cy), w, h)
    return RoadCamera(intrinsics, height_m, math.radians(pitch_deg), math.radians(roll_deg))


def sample_conditions(rng: np.random.Generator, config: RoadConfig) -> tuple[str, ...]:
    """Draw the frame's conditions (a subset of :data:`CONDITIONS`), or take ``config.conditions``."""
    draws = {
        "night": rng.random() < config.p_night,
        "glare": rng.random() < config.p_glare,
        "rain": rng.random() < config.p_rain,
        "unmarked": rng.random() < config.p_unmarked,
        "construction": rng.random() < config.p_construction,
    }
    if config.conditions is not None:
        return config.conditions
    if draws["night"] or draws["rain"]:
        draws["glare"] = False  # a low sun ahead needs daylight and a clear sky
    return tuple(c for c in CONDITIONS if draws[c])


def _look(rng: np.random.Generator, config: RoadConfig, scene: str, conditions: tuple[str, ...]) -> Look:
    """The frame's look: time of day, sun, sky, weather and colours, drawn for its conditions.

    The draws come in one order (the helpers' and then the rest, top to bottom, the ``Look`` fields included):
    the same-seed-same-bytes guarantee rests on it.
    """
    night = "night" in conditions
    glare = "glare" in conditions
    rain = "rain" in conditions
    timeofday, weather = _time_and_weather(rng, night, glare, rain)
    sun_dir = _sun_direction(rng, glare, timeofday)
    overcast = weather in ("overcast", "rainy")
    light = _sky_light(rng, night, timeofday == "dawn/dusk", overcast, rain)
    if overcast or night:
        clouds = 0.0
    else:
        clouds = rng.uniform(0.3, 0.7) if weather == "partly cloudy" else rng.uniform(0.0, 0.25)
    haze = rng.uniform(150.0, 400.0) if rain else rng.uniform(500.0, 2000.0)
    grey = rng.uniform(0.07, 0.14) if scene != "highway" else rng.uniform(0.08, 0.17)
    asphalt = _jitter(rng, (grey, grey * 1.0, grey * 0.97), 0.04)
    hood = None
    if rng.random() < config.p_hood:
        hood = (rng.uniform(0.82, 0.93), rng.uniform(0.02, 0.09), rng.uniform(-0.3, 0.3), rng.uniform(0.5, 1.0))
    hood_color = _srgb(_choice(rng, ((18, 18, 20), (30, 32, 36), (60, 62, 66), (25, 30, 45), (120, 122, 126))))
    wb = _jitter(rng, (0.9, 1.0, 0.98), 0.05)  # dashcams of BDD100K lean green-cyan
    return Look(
        timeofday=timeofday,
        weather=weather,
        sun_dir=sun_dir,
        **light._asdict(),
        clouds=float(clouds),
        haze_m=float(haze),
        asphalt=asphalt,
        asphalt_var=float(rng.uniform(0.15, 0.4)),
        wet=float(rng.uniform(0.6, 1.0)) if rain else 0.0,
        exposure_bias=float(rng.uniform(-0.25, 0.25)),
        white_balance=wb,
        saturation=float(rng.uniform(0.95, 1.3)),
        noise=float(config.noise * (rng.uniform(0.8, 1.6) if night else rng.uniform(0.6, 1.4))),
        hood=hood,
        hood_color=hood_color,
        rain=float(rng.uniform(0.4, 1.0)) if rain else 0.0,
        glare=float(rng.uniform(0.6, 1.0)) if glare else 0.0,
        shadows=not overcast and not night,
        jpeg_quality=int(rng.integers(config.jpeg_quality[0], config.jpeg_quality[1] + 1)),
        headlights=night or (rain and rng.random() < 0.5),
        seed=int(rng.integers(1 << 31)),
    )


def _time_and_weather(rng: np.random.Generator, night: bool, glare: bool, rain: bool) -> tuple[str, str]:
    """(time of day, weather) for the conditions: BDD100K's names, drawn where the conditions leave a choice."""
    if night:
        timeofday = "night"
    elif glare:
        timeofday = "dawn/dusk"
    else:
        timeofday = _choice(rng, ("daytime", "dawn/dusk"), (0.93, 0.07))
    if rain:
        weather = "rainy"
    elif glare:  # the sun must shine
        weather = _choice(rng, ("clear", "partly cloudy"), (0.8, 0.2))
    else:
        weather = _choice(rng, ("clear", "overcast", "partly cloudy"), (0.6, 0.25, 0.15))
    return timeofday, weather


def _sun_direction(rng: np.random.Generator, glare: bool, timeofday: str) -> tuple[float, float, float]:
    """The unit vector towards the sun (road frame, y down): its elevation and azimuth (from +z towards +x) drawn
    for the time of day; with glare low and within the view ahead."""
    if glare:
        elev = math.radians(rng.uniform(2.0, 9.0))
        azim = math.radians(rng.uniform(-16.0, 16.0))
    elif timeofday == "dawn/dusk":
        elev = math.radians(rng.uniform(3.0, 12.0))
        azim = math.radians(rng.uniform(-180.0, 180.0))
    else:
        elev = math.radians(rng.uniform(20.0, 70.0))
        azim = math.radians(rng.uniform(-180.0, 180.0))
    return (math.cos(elev) * math.sin(azim), -math.sin(elev), math.cos(elev) * math.cos(azim))


class _SkyLight(NamedTuple):
    """A frame's light from the sun and the sky, linear RGB (the :class:`Look` fields of the same names)."""

    sun_color: RGB
    sky_zenith: RGB
    sky_horizon: RGB
    ambient: RGB


def _sky_light(rng: np.random.Generator, night: bool, low: bool, overcast: bool, rain: bool) -> _SkyLight:
    """The sun colour, the sky at the zenith and at the horizon and the ambient light for night, a low sun
    (dawn or dusk) or day, under an overcast sky when ``overcast``."""
    if night:
        sun_color = (0.0, 0.0, 0.0)
        sky_zenith = _jitter(rng, (0.0004, 0.0005, 0.0008), 0.3)
        glow = rng.uniform(0.5, 2.0)  # city light pollution near the horizon
        sky_horizon = _jitter(rng, (0.0025 * glow, 0.002 * glow, 0.0014 * glow), 0.2)
        ambient = _jitter(rng, (0.004, 0.0037, 0.0033), 0.3)
        return _SkyLight(sun_color, sky_zenith, sky_horizon, ambient)
    if low:
        sun_color = _jitter(rng, (2.4, 1.5, 0.8), 0.1)
        sky_zenith = _jitter(rng, (0.12, 0.2, 0.42), 0.15)
        sky_horizon = _jitter(rng, (0.85, 0.62, 0.42), 0.12)
    else:
        sun_color = _jitter(rng, (2.6, 2.45, 2.2), 0.05)
        sky_zenith = _jitter(rng, (0.06, 0.2, 0.62), 0.15)
        sky_horizon = _jitter(rng, (0.45, 0.62, 0.85), 0.08)
    # Sky light, less blue than the sky itself: the camera's white balance takes some of it out.
    sky_mean = [0.22 * z + 0.28 * h for z, h in zip(sky_zenith, sky_horizon, strict=True)]
    grey = sum(sky_mean) / 3.0
    ambient = tuple(0.5 * c + 0.5 * grey + 0.03 for c in sky_mean)  # type: ignore[assignment]
    if overcast:
        grey = rng.uniform(0.45, 0.75) * (0.7 if rain else 1.0)
        sun_color = tuple(0.15 * c for c in sun_color)  # type: ignore[assignment]
        sky_zenith = _jitter(rng, (grey * 0.85, grey * 0.9, grey), 0.04)
        sky_horizon = _jitter(rng, (grey * 1.05, grey * 1.07, grey * 1.1), 0.04)
        ambient = (grey * 1.2, grey * 1.22, grey * 1.28)
    return _SkyLight(sun_color, sky_zenith, sky_horizon, ambient)


@dataclass
class _Layout:
    """Lateral layout while it is being built (right-hand traffic)."""

    bands: list[Band]
    markings: list[Marking]
    walls: list[Wall]
    ego_lanes: list[tuple[float, float]]  # lanes in the ego direction (d0, d1)
    other_lanes: list[tuple[float, float]]  # opposite lanes
    right_edge: float  # outer edge of the drivable road surface on the right (kerb line)
    left_edge: float
    right_far: float  # where the roadside scenery (buildings, trees) may start, right
    left_far: float
    parking_right: tuple[float, float] | None
    parking_left: tuple[float, float] | None
    sidewalk_right: tuple[float, float] | None
    sidewalk_left: tuple[float, float] | None

    def road_fields(self) -> dict[str, Any]:
        """The layout's part of a :class:`Road`: its bands, markings, ego-direction and opposite lanes, as tuples
        (the road's walls come with the buildings)."""
        return {
            "bands": tuple(self.bands),
            "markings": tuple(self.markings),
            "lanes": tuple(self.ego_lanes),
            "opposite_lanes": tuple(self.other_lanes),
        }


def _layout(
    rng: np.random.Generator, config: RoadConfig, scene: str, unmarked: bool, s_end: float, gaps: tuple
) -> _Layout:
    """Lanes, shoulders, kerbs, sidewalks and markings, outwards from the reference line.

    The draws come in one order (lanes, line style, median, centre line, the right side, the left side): the
    same-seed-same-bytes guarantee rests on it.
    """
    lane_w, n_ego, n_other = _lane_counts(rng, config, scene)
    # Two draws that once picked the opposite lanes' and shoulders' labels at random, kept so that a seed's
    # scenes stay as they were; the labels now follow the markings (below).
    rng.random()
    rng.random()
    pieces = _Pieces(s_end, gaps)
    lines = _LineStyle.draw(rng, scene)
    median_kind, median = _median(rng, scene, n_other)
    half = median / 2.0
    # Ego direction (right side).
    ego_lanes = [(half + i * lane_w, half + (i + 1) * lane_w) for i in range(n_ego)]
    other_lanes = [(-half - (i + 1) * lane_w, -half - i * lane_w) for i in range(n_other)]
    for i, (a, b) in enumerate(ego_lanes):
        pieces.bands.append(Band(a, b, "asphalt", ALTERNATIVE))  # the ego lane is relabelled below
        if i > 0:
            pieces.marks.append(Marking(a, lines.width, "white", lines.dash, lines.gap, lines.phase))
    if median > 0:
        _median_pieces(pieces, median_kind, half, n_other, unmarked, lines)
    centre = _centre_line(rng, pieces, lines) if median == 0 and n_other > 0 else "none"
    # The opposite lanes are alternative where the image shows that one may cross into them.
    crossable = n_other > 0 and (
        (median == 0 and centre in ("dashed", "double_dashed", "none"))
        or (unmarked and median_kind in ("none", "painted"))
    )
    opp_label = ALTERNATIVE if crossable else BACKGROUND
    for i, (a, b) in enumerate(other_lanes):
        pieces.bands.append(Band(a, b, "asphalt", opp_label))
        if i > 0:
            pieces.marks.append(Marking(b, lines.width, "white", lines.dash, lines.gap, lines.phase + 3.0))
    right = ego_lanes[-1][1]
    left = other_lanes[-1][0] if other_lanes else (ego_lanes[0][0] if median == 0 else -half)
    if not other_lanes and median == 0:
        left = 0.0
    r_edge, r_far, park_r, walk_r = _roadside(rng, config, scene, pieces, lines, +1, right, True)
    l_edge, l_far, park_l, walk_l = _roadside(
        rng, config, scene, pieces, lines, -1, left, opp_label == ALTERNATIVE or n_other == 0
    )
    bands = sorted(pieces.bands, key=lambda b: b.d0)
    marks = [] if unmarked else pieces.marks
    return _Layout(bands, marks, pieces.walls, ego_lanes, other_lanes, r_edge, l_edge, r_far, l_far, park_r, park_l,
                   walk_r, walk_l)  # fmt: skip


@dataclass
class _Pieces:
    """The bands, markings and walls of a layout being built; its walls run to ``s_end`` but for ``gaps``."""

    s_end: float
    gaps: tuple
    bands: list[Band] = field(default_factory=list)
    marks: list[Marking] = field(default_factory=list)
    walls: list[Wall] = field(default_factory=list)

    def wall(self, d: float, y_top: float, y_bottom: float, material: str) -> None:
        """A wall along the whole road at lateral offset ``d`` (metres; :class:`Wall`)."""
        self.walls.append(Wall(d, y_top, y_bottom, material, 0.0, self.s_end, self.gaps))


@dataclass(frozen=True)
class _LineStyle:
    """The frame's painted lines: yellow centre lines (else white), dash and gap lengths and the ego side's dash
    phase, metres, and the line width, metres."""

    yellow: bool
    dash: float
    gap: float
    phase: float
    width: float

    @classmethod
    def draw(cls, rng: np.random.Generator, scene: str) -> _LineStyle:
        """Draw the style (colour, dashes but on highways, phase, width, in that order)."""
        yellow = rng.random() < 0.85  # US-style yellow centre lines
        dash, gap = (3.0, 9.0) if scene == "highway" else _choice(rng, ((3.0, 9.0), (3.0, 6.0), (2.0, 4.0)))
        phase = float(rng.uniform(0.0, dash + gap))
        return cls(yellow, dash, gap, phase, float(rng.uniform(0.1, 0.16)))

    @property
    def centre_color(self) -> str:
        return "yellow" if self.yellow else "white"


def _lane_counts(rng: np.random.Generator, config: RoadConfig, scene: str) -> tuple[float, int, int]:
    """(lane width, metres; lanes in the ego direction; opposite lanes) for the scene: highways have at least two
    ego lanes of 3.5 m where the config allows, residential streets the fewest lanes, city streets up to two."""
    lane_w = _u(rng, config.lane_width_m)
    lo_e, hi_e = config.lanes_ego_side
    lo_o, hi_o = config.lanes_other_side
    if scene == "highway":
        lane_w = max(lane_w, min(3.5, config.lane_width_m[1]))
        n_ego = int(rng.integers(max(lo_e, min(2, hi_e)), hi_e + 1))
        n_other = int(rng.integers(lo_o, hi_o + 1))
    elif scene == "residential":
        n_ego = lo_e
        n_other = min(max(lo_o, 1), hi_o)
    else:
        n_ego = int(rng.integers(lo_e, min(hi_e, 2) + 1)) if hi_e >= lo_e else lo_e
        n_other = int(rng.integers(lo_o, min(hi_o, 2) + 1)) if hi_o >= lo_o else lo_o
    return lane_w, n_ego, n_other


def _median(rng: np.random.Generator, scene: str, n_other: int) -> tuple[str, float]:
    """(kind, width in metres) of the median between the directions: on highways with opposite lanes a barrier,
    grass or a painted one; elsewhere none (0 m)."""
    if scene == "highway" and n_other > 0:
        kind = _choice(rng, ("barrier", "grass", "painted"), (0.45, 0.35, 0.2))
        width = {"barrier": rng.uniform(1.2, 3.0), "grass": rng.uniform(6.0, 16.0), "painted": rng.uniform(0.5, 1.5)}
        return kind, width[kind]
    return "none", 0.0


def _median_pieces(pieces: _Pieces, kind: str, half: float, n_other: int, unmarked: bool, lines: _LineStyle) -> None:
    """The median's band (``half`` its half width, metres), its barrier, and the lines along its edges."""
    mat = {"barrier": "shoulder", "grass": "grass", "painted": "asphalt"}[kind]
    # unmarked, a painted median is asphalt like the lanes either side of it
    pieces.bands.append(Band(-half, half, mat, ALTERNATIVE if unmarked and kind == "painted" else BACKGROUND))
    if kind == "barrier":
        pieces.wall(0.0, -0.81, 0.0, "barrier")
    color = lines.centre_color
    if kind != "grass":
        pieces.marks.append(Marking(half + 0.25, lines.width, color))
        if n_other:
            pieces.marks.append(Marking(-half - 0.25, lines.width, color))
    else:
        pieces.marks.append(Marking(half + 0.3, lines.width, color))
        pieces.marks.append(Marking(-half - 0.3, lines.width, color))


def _centre_line(rng: np.random.Generator, pieces: _Pieces, lines: _LineStyle) -> str:
    """Draw the centre line of a road without a median (``double``, ``dashed``, ``none``, ``double_dashed``: a
    dashed line on the ego side of a solid one) and paint it; returns its kind."""
    centre = _choice(rng, ("double", "dashed", "none", "double_dashed"), (0.55, 0.25, 0.12, 0.08))
    color, w = lines.centre_color, lines.width
    if centre == "double":
        pieces.marks += [Marking(-0.1 - w / 2, w, color), Marking(0.1 + w / 2, w, color)]
    elif centre == "dashed":
        pieces.marks.append(Marking(0.0, w, color, lines.dash, lines.gap, lines.phase))
    elif centre == "double_dashed":
        pieces.marks += [Marking(-0.1 - w / 2, w, color), Marking(0.1 + w / 2, w, color, lines.dash, lines.gap)]
    return centre


def _roadside(
    rng: np.random.Generator,
    config: RoadConfig,
    scene: str,
    pieces: _Pieces,
    lines: _LineStyle,
    sign: int,
    edge: float,
    labelled: bool,
) -> tuple[float, float, tuple | None, tuple | None]:
    """Shoulder or parking strip, kerb, sidewalk, verge, outwards from ``edge`` on the right (``sign`` +1) or the
    left (-1); ``labelled``: a parking strip here may be alternative. Returns (road edge, far edge, the parking
    strip's (d0, d1) or None, the sidewalk's or None)."""
    d = edge
    parking = None
    sidewalk = None

    def band(width: float, material: str, label: int) -> tuple[float, float]:
        nonlocal d
        a, b = (d, d + width) if sign > 0 else (d - width, d)
        pieces.bands.append(Band(a, b, material, label))
        d = d + sign * width
        return (a, b)

    if scene == "highway":
        edge_line = (lines.width + 0.05, "white" if sign > 0 or not lines.yellow else "yellow")
        pieces.marks.append(Marking(d - sign * 0.15 - sign * edge_line[0] / 2, edge_line[0], edge_line[1]))
        sh = rng.uniform(2.4, 3.6) if sign > 0 else rng.uniform(0.8, 2.0)
        band(sh, "shoulder", BACKGROUND)
        road_edge = d
        if rng.random() < 0.5:
            pieces.wall(d + sign * 0.6, -0.78, -0.45, "guardrail")
        band(rng.uniform(2.0, 8.0), _choice(rng, ("grass", "dirt", "gravel"), (0.6, 0.25, 0.15)), BACKGROUND)
        return road_edge, d, parking, sidewalk
    if rng.random() < (0.7 if scene == "city street" else 0.45) * config.parking_scale:
        width = rng.uniform(2.1, 2.6)
        # the draw only when it can say no, so that the default config's frames stay the same bytes
        if labelled and config.p_parking_alternative < 1.0:
            labelled = rng.random() < config.p_parking_alternative
        parking = band(width, "asphalt", ALTERNATIVE if labelled else BACKGROUND)
        if rng.random() < 0.5:
            pieces.marks.append(Marking(parking[0] if sign > 0 else parking[1], lines.width, "white"))
    else:
        band(rng.uniform(0.2, 0.8), "asphalt", BACKGROUND)
    road_edge = d
    band(0.3, "gutter", BACKGROUND)
    pieces.wall(d - sign * 0.3, -rng.uniform(0.12, 0.18), 0.0, "kerb")
    if scene == "residential" and rng.random() < 0.7:
        band(rng.uniform(1.0, 3.0), "grass", BACKGROUND)
    sidewalk = band(rng.uniform(1.5, 4.0), "sidewalk", BACKGROUND)
    if scene == "residential":
        band(rng.uniform(3.0, 10.0), _choice(rng, ("grass", "dirt"), (0.8, 0.2)), BACKGROUND)
    else:
        band(rng.uniform(0.0, 2.0), "sidewalk", BACKGROUND)
    return road_edge, d, parking, sidewalk


def _vehicle_parts(
    rng: np.random.Generator, road: Road, obj: int, category: str, s: float, d: float, oncoming: bool,
    lights: float, dims: tuple[float, float, float], yaw_offset: float = 0.0,
) -> tuple[list[Part], SceneObject]:  # fmt: skip
    """Boxes and wheels of a car, truck or bus whose footprint centre is at road (s, d)."""
    length, width, height = dims
    x, z = road.to_world(s, d)
    yaw = float(road.heading(s)) + yaw_offset + (math.pi if oncoming else 0.0)
    fwd = np.array([math.sin(yaw), 0.0, math.cos(yaw)])
    right = np.array([math.cos(yaw), 0.0, -math.sin(yaw)])
    base = np.array([float(x), 0.0, float(z)])
    seed = int(rng.integers(1 << 30))
    parts: list[Part] = []

    def box(
        off_fwd: float, y0: float, y1: float, lng: float, wid: float, material: str, color: tuple,
        cuts: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:  # fmt: skip
        c = base + off_fwd * fwd + np.array([0.0, -(y0 + y1) / 2.0, 0.0])
        shape = "hull" if any(cuts) else "box"
        parts.append(Part(shape, tuple(c), yaw, (wid, y1 - y0, lng), material, color, obj, seed, 1, lights, cuts))

    r_wheel = 0.33 if category == "car" else 0.5
    if category == "car":
        paint = _paint(rng)
        clearance = rng.uniform(0.28, 0.38)
        body_top = rng.uniform(0.85, 1.05) if height < 1.6 else rng.uniform(1.0, 1.2)
        box(0.0, clearance, body_top, length, width, "body", paint, (0.35, 0.12, 0.3))
        cabin_len = length * rng.uniform(0.55, 0.68)
        cab_h = height - body_top
        hatch = rng.random() < 0.4 or height > 1.6  # SUVs, vans, hatchbacks: an upright rear window
        box(-length * rng.uniform(0.0, 0.06), body_top - 0.01, height, cabin_len, width * 0.88, "cabin", paint,
            (cab_h * rng.uniform(1.2, 1.7), cab_h * (rng.uniform(0.2, 0.5) if hatch else rng.uniform(0.9, 1.4)),
             0.22))  # fmt: skip
        axle = length / 2.0 - rng.uniform(0.75, 0.95)
    elif category == "truck":
        paint = _paint(rng)
        cab = rng.uniform(1.9, 2.4)
        box(
            length / 2.0 - cab / 2.0,
            0.55,
            height * rng.uniform(0.75, 0.85),
            cab,
            width,
            "cabin",
            paint,
            (0.35, 0.0, 0.15),
        )
        cargo_color = _jitter(rng, _srgb(_choice(rng, ((225, 225, 222), (200, 200, 198), (150, 150, 150),
                                                       (180, 60, 40), (60, 80, 120)))), 0.05)  # fmt: skip
        box(-cab / 2.0 - 0.05, 0.6, height, length - cab - 0.1, width, "cargo", cargo_color)
        axle = length / 2.0 - 1.0
    else:  # bus
        paint = _jitter(rng, _srgb(_choice(rng, ((225, 225, 220), (210, 170, 40), (40, 80, 150), (160, 40, 40)))), 0.05)
        box(0.0, 0.35, height, length, width, "bus", paint, (0.15, 0.05, 0.2))
        axle = length / 2.0 - 2.5
    tyre = (0.025, 0.025, 0.027)
    if math.hypot(float(x), float(z)) > 45.0:  # far away the wheels are a few dark pixels under the body
        return parts, SceneObject(category, s, d, length, width, height, yaw, oncoming)
    for f in (axle, -axle + (0.0 if category == "car" else 0.8)):
        for side in (-1.0, 1.0):
            c = base + f * fwd + side * (width / 2.0 - 0.12) * right + np.array([0.0, -r_wheel, 0.0])
            parts.append(Part("wheel", tuple(c), yaw, (0.24, r_wheel, r_wheel), "tyre", tyre, obj, seed))
    return parts, SceneObject(category, s, d, length, width, height, yaw, oncoming)


def _vehicle_dims(rng: np.random.Generator, category: str) -> tuple[float, float, float]:
    if category == "car":
        kind = _choice(rng, ("sedan", "suv", "van"), (0.55, 0.38, 0.07))
        if kind == "sedan":
            return rng.uniform(4.2, 4.9), rng.uniform(1.75, 1.88), rng.uniform(1.38, 1.5)
        if kind == "suv":
            return rng.uniform(4.4, 5.1), rng.uniform(1.85, 2.0), rng.uniform(1.65, 1.85)
        return rng.uniform(4.8, 5.4), rng.uniform(1.9, 2.05), rng.uniform(1.9, 2.1)
    if category == "truck":
        return rng.uniform(6.5, 10.0), rng.uniform(2.3, 2.55), rng.uniform(3.0, 3.9)
    return rng.uniform(10.5, 12.5), rng.uniform(2.5, 2.6), rng.uniform(3.0, 3.3)


def road_scene(seed: int, config: RoadConfig = RoadConfig()) -> RoadScene:
    """Draw one road scene: camera, road layout, vehicles, people, cones, scenery, lights and appearance.

    The scene draws from five streams of the seed (camera, conditions, road, objects, look), the objects' stream
    in one order: cones, traffic, people, buildings and tree lines, trees, poles and lamps, signs. The
    same-seed-same-bytes guarantee rests on that order.

    Args:
        seed: integer >= 0; the same seed and config give the same scene.
        config: the distributions.

    Returns:
        The scene (frames in the module notes).

    Raises:
        FreespaceInputError: a seed that is not an integer >= 0, or a config that is not a RoadConfig.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise FreespaceInputError(f"seed must be an integer >= 0, got {seed!r}")
    if not isinstance(config, RoadConfig):
        raise FreespaceInputError(f"config must be a RoadConfig, got {type(config).__name__}")
    streams = np.random.SeedSequence(int(seed)).spawn(5)
    rng_cam, rng_cond, rng_road, rng_obj, rng_look = (np.random.default_rng(s) for s in streams)
    camera = sample_camera(rng_cam, config)
    conditions = sample_conditions(rng_cond, config)
    scene = config.scene if config.scene is not None else _choice(rng_cond, SCENES, config.scene_weights)
    look = _look(rng_look, config, scene, conditions)
    road, lay, ego_index = _road(rng_road, config, scene, conditions)
    pl = _Placer(rng_obj, road, "night" in conditions)
    if "construction" in conditions:
        _place_cones(pl, lay, ego_index)
    _place_traffic(pl, config, scene, lay)
    if config.ego_stops_at_lead:  # the rear of the nearest vehicle in the ego lane
        ego = road.ego_lane
        rears = [ob.s - ob.length / 2.0 for ob in pl.objects if ego[0] < ob.d < ego[1] and ob.s > 0.0]
        pl.road = replace(pl.road, lead_s=min(rears, default=math.inf))
    _place_people(pl, config, scene, lay)
    walls = [*lay.walls, *_place_buildings(pl, scene, lay)]
    _place_trees(pl, scene, lay)
    _place_lamps(pl, scene, lay)
    _place_signs(pl, lay)
    if look.headlights:
        pl.lights.append(Light((0.0, -0.7, 1.8), (1.0, 0.97, 0.9), 14.0, (0.0, 0.06, 1.0), 0.3))
    road = replace(pl.road, walls=tuple(walls))
    return RoadScene(
        camera, road, tuple(pl.parts), tuple(pl.objects), tuple(pl.lights), look, scene, conditions, int(seed)
    )


def _road(
    rng: np.random.Generator, config: RoadConfig, scene: str, conditions: tuple[str, ...]
) -> tuple[Road, _Layout, int]:
    """(the road: curvature, crossing street, layout, the camera's lane, offset and yaw, crosswalk; its layout;
    the index of the ego lane among the layout's ego-direction lanes), drawn from the road's stream."""
    if rng.random() < config.p_straight or config.max_curvature == 0.0:
        kappa = 0.0
    else:
        kmin = min(1.0 / 2000.0, config.max_curvature)
        kappa = float(rng.uniform(kmin, config.max_curvature)) * (1.0 if rng.random() < 0.5 else -1.0)
    s_end = config.max_distance_m
    if kappa != 0.0:
        s_end = min(s_end, 0.5 * math.pi / abs(kappa))
    crossing = None
    if scene != "highway" and rng.random() < config.p_intersection:
        s0 = float(rng.uniform(15.0, 70.0))
        crossing = (s0, s0 + float(rng.uniform(9.0, 16.0)))
    gaps = ((crossing[0] - 1.0, crossing[1] + 1.0),) if crossing else ()
    lay = _layout(rng, config, scene, "unmarked" in conditions, s_end, gaps)
    ego_index = int(rng.integers(len(lay.ego_lanes)))
    ego = lay.ego_lanes[ego_index]
    d_cam = (ego[0] + ego[1]) / 2.0 + _u(rng, config.lateral_offset_m)
    yaw = math.radians(_u(rng, config.yaw_deg))
    crosswalk = None
    if crossing is not None and "unmarked" not in conditions and rng.random() < 0.7:
        crosswalk = (crossing[0] - 4.0, crossing[0] - 1.0)
    road = Road(
        curvature=kappa,
        d_cam=d_cam,
        yaw=yaw,
        outside="grass",
        walls=(),  # road_scene sets them once the buildings are placed
        ego_lane=ego,
        lead_s=math.inf,  # road_scene sets it once the traffic is placed (ego_stops_at_lead)
        crossing=crossing,
        s_end=s_end,
        crosswalk=crosswalk,
        **lay.road_fields(),
    )
    return road, lay, ego_index


@dataclass
class _Placer:
    """What a scene's objects are placed into, with the objects' random stream: parts, objects, lights, and the
    footprints taken so far ``(s0, s1, d0, d1)`` (road metres, with margins) that later objects keep out of."""

    rng: np.random.Generator
    road: Road
    night: bool
    parts: list[Part] = field(default_factory=list)
    objects: list[SceneObject] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    occupied: list[tuple[float, float, float, float]] = field(default_factory=list)

    def free(self, s0: float, s1: float, d0: float, d1: float) -> bool:
        """Whether the footprint overlaps none taken so far."""
        return all(s1 < a or s0 > b or d1 < c or d0 > e for a, b, c, e in self.occupied)

    def in_crossing(self, s0: float, s1: float) -> bool:
        """Whether the stretch ``s0 .. s1`` reaches the crossing street (1 m around it)."""
        crossing = self.road.crossing
        return crossing is not None and not (s1 < crossing[0] - 1.0 or s0 > crossing[1] + 1.0)

    def add_vehicle(
        self, category: str, s: float, d: float, oncoming: bool, yaw_off: float = 0.0, rear: bool = False
    ) -> float | None:
        """Place a vehicle centred at (s, d), or with its rear at s; returns its rear's arc length or None."""
        rng, road, objects, night = self.rng, self.road, self.objects, self.night
        dims = _vehicle_dims(rng, category)
        length, width = dims[0], dims[1]
        if rear:
            s = s + length / 2.0
        s0, s1 = s - length / 2.0, s + length / 2.0
        taken = not self.free(s0 - 1.0, s1 + 1.0, d - width / 2.0, d + width / 2.0)
        if taken or self.in_crossing(s0, s1) or s1 > road.s_end:
            return None
        self.occupied.append((s0 - 1.0, s1 + 1.0, d - width / 2.0 - 0.2, d + width / 2.0 + 0.2))
        lit = 1.0 if night or (not oncoming and rng.random() < 0.2) else 0.0
        p, ob = _vehicle_parts(rng, road, len(objects), category, s, d, oncoming, lit, dims, yaw_off)
        self.parts.extend(p)
        objects.append(ob)
        if night and oncoming and s0 < 120.0:  # oncoming head lamps light the road in front of them
            hx, hz = road.to_world(s0 - 0.3, d)
            self.lights.append(Light((float(hx), -0.7, float(hz)), (1.0, 0.95, 0.85), 8.0,
                               (-math.sin(ob.yaw + math.pi), 0.12, -math.cos(ob.yaw + math.pi)), 0.35))  # fmt: skip
        return s0


def _place_cones(pl: _Placer, lay: _Layout, ego_index: int) -> None:
    """Construction: a line of cones along a lane boundary (closing the lane beside the ego lane, or the
    shoulder)."""
    rng, road, parts, objects, occupied = pl.rng, pl.road, pl.parts, pl.objects, pl.occupied
    s_end, ego = road.s_end, road.ego_lane
    lanes = lay.ego_lanes
    choices = [i for i in range(len(lanes)) if i != ego_index]
    closed = None
    if choices:
        k = choices[int(rng.integers(len(choices)))]
        closed = lanes[k]
        d_line = lanes[k][1] if k < ego_index else lanes[k][0]
        d_line += 0.3 if k < ego_index else -0.3
    else:
        d_line = ego[1] + 0.35
    s = s_first = float(rng.uniform(6.0, 15.0))
    step = float(rng.uniform(3.0, 6.0))
    while s < min(90.0, s_end - 5.0):
        d = d_line + float(rng.normal(0.0, 0.05))
        if pl.free(s - 0.3, s + 0.3, d - 0.3, d + 0.3):
            x, z = road.to_world(s, d)
            obj = len(objects)
            h_c = float(rng.uniform(0.7, 0.9))
            orange = _jitter(rng, (0.85, 0.18, 0.02), 0.08)
            parts.append(Part("cone", (float(x), -0.04, float(z)), 0.0, (0.17, h_c - 0.04, 0.03), "cone", orange,
                              obj, int(rng.integers(1 << 30))))  # fmt: skip
            yaw_c = float(road.heading(s))
            parts.append(Part("box", (float(x), -0.02, float(z)), yaw_c, (0.42, 0.04, 0.42), "base",
                              (0.02, 0.02, 0.02), obj))  # fmt: skip
            objects.append(SceneObject("traffic cone", s, d, 0.42, 0.42, h_c, yaw_c))
            occupied.append((s - 0.3, s + 0.3, d - 0.3, d + 0.3))
        s += step
    if closed is not None:  # no traffic in the closed lane
        occupied.append((s_first - 8.0, s, closed[0], closed[1]))


def _place_traffic(pl: _Placer, config: RoadConfig, scene: str, lay: _Layout) -> None:
    """The vehicle ahead (without one, the ego lane is clear for the first 50 m), traffic in every lane, and
    cars parked along the kerbs."""
    rng, ego, s_end = pl.rng, pl.road.ego_lane, pl.road.s_end
    density = config.vehicle_density
    vehicle_kinds = ("car", "truck", "bus")
    weights = {"highway": (0.8, 0.17, 0.03), "city street": (0.86, 0.08, 0.06), "residential": (0.95, 0.05, 0.0)}[scene]
    has_lead = density > 0 and rng.random() < config.p_lead_vehicle
    if has_lead:
        d_lead = (ego[0] + ego[1]) / 2.0 + float(rng.normal(0.0, 0.15))
        kind = _choice(rng, vehicle_kinds, weights)  # before the distance: the draws' order is the frame's bytes
        pl.add_vehicle(kind, float(rng.uniform(*config.lead_distance_m)), d_lead, False, rear=True)
    spacing = {"highway": 35.0, "city street": 22.0, "residential": 45.0}[scene] / max(density, 1e-6)
    for lanes, oncoming in ((lay.ego_lanes, False), (lay.other_lanes, True)):
        for a, b in lanes:
            if density <= 0:
                break
            s = float(rng.uniform(4.0, spacing))
            while s < min(160.0, s_end - 10.0):
                cat = _choice(rng, vehicle_kinds, weights)
                d = (a + b) / 2.0 + float(rng.normal(0.0, 0.15))
                if (a, b) != ego or has_lead or s > 50.0:
                    pl.add_vehicle(cat, s, d, oncoming)
                s += float(rng.exponential(spacing)) + 8.0
    for strip in (lay.parking_right, lay.parking_left):
        if strip is None or density <= 0:
            continue
        s = float(rng.uniform(-10.0, 6.0))
        while s < min(90.0, s_end - 10.0):
            if rng.random() < 0.75:
                oncoming = strip is lay.parking_left and rng.random() < 0.8
                pl.add_vehicle("car", s, (strip[0] + strip[1]) / 2.0 + float(rng.normal(0, 0.1)), oncoming,
                               float(rng.normal(0.0, 0.02)))  # fmt: skip
            s += float(rng.uniform(5.2, 9.0))


def _place_people(pl: _Placer, config: RoadConfig, scene: str, lay: _Layout) -> None:
    """Pedestrians on the sidewalks, and some crossing the road (on the crosswalk where there is one)."""
    rng, road, parts, objects, occupied = pl.rng, pl.road, pl.parts, pl.objects, pl.occupied
    crosswalk = road.crosswalk
    n_people = 0
    if config.pedestrian_density > 0:
        rate = {"city street": 4.0, "residential": 1.0, "highway": 0.0}[scene] * config.pedestrian_density
        n_people = int(rng.poisson(rate))
    for _ in range(n_people):
        walks = [w for w in (lay.sidewalk_right, lay.sidewalk_left) if w is not None]
        crossing_road = rng.random() < 0.15
        if crossing_road or not walks:
            s = float(rng.uniform(8.0, 40.0)) if crosswalk is None else float(rng.uniform(*crosswalk))
            d = float(rng.uniform(lay.left_edge, lay.right_edge))
        else:
            w = walks[int(rng.integers(len(walks)))]
            s = float(rng.uniform(3.0, 70.0))
            d = float(rng.uniform(w[0] + 0.3, w[1] - 0.3))
        if not pl.free(s - 0.5, s + 0.5, d - 0.5, d + 0.5) or s > road.s_end:
            continue
        occupied.append((s - 0.5, s + 0.5, d - 0.5, d + 0.5))
        height = float(rng.uniform(1.55, 1.9))
        x, z = road.to_world(s, d)
        obj = len(objects)
        yaw_p = float(rng.uniform(-math.pi, math.pi))
        seed_p = int(rng.integers(1 << 30))
        legs = _jitter(rng, _srgb(_choice(rng, _CLOTHES)), 0.1)
        shirt = _jitter(rng, _srgb(_choice(rng, _CLOTHES)), 0.1)
        skin = _srgb(_choice(rng, _SKIN))
        leg_h = height * 0.47
        parts.append(Part("cyl", (float(x), 0.0, float(z)), yaw_p, (0.16, leg_h, 0.16), "cloth", legs, obj, seed_p))
        parts.append(Part("cyl", (float(x), -leg_h, float(z)), yaw_p, (0.2, height * 0.38, 0.2), "cloth", shirt, obj,
                          seed_p))  # fmt: skip
        head_r = height * 0.065
        parts.append(Part("ellipsoid", (float(x), -(height - head_r), float(z)), yaw_p, (head_r * 0.85, head_r,
                          head_r * 0.9), "skin", skin, obj, seed_p))  # fmt: skip
        objects.append(SceneObject("person", s, d, 0.4, 0.4, height, yaw_p))


def _place_buildings(pl: _Placer, scene: str, lay: _Layout) -> list[Wall]:
    """Buildings or houses along both sides (a tree line and maybe a noise wall beside a highway); returns the
    scenery's walls (tree lines, noise walls)."""
    rng, road, parts = pl.rng, pl.road, pl.parts
    s_end, crossing = road.s_end, road.crossing
    walls: list[Wall] = []
    for sign, far in ((1, lay.right_far), (-1, lay.left_far)):
        if scene == "highway":
            dist = far + sign * float(rng.uniform(4.0, 40.0))
            walls.append(Wall(dist, -float(rng.uniform(5.0, 12.0)), 0.0, "treeline", 0.0, s_end, (),
                              float(rng.uniform(1.0, 3.0)), int(rng.integers(1 << 30))))  # fmt: skip
            if rng.random() < 0.25:
                walls.append(Wall(far + sign * 1.0, -float(rng.uniform(3.0, 5.0)), 0.0, "noisewall", 0.0, s_end,
                                  (), 0.0, int(rng.integers(1 << 30))))  # fmt: skip
            continue
        s = float(rng.uniform(-30.0, -5.0))
        house = scene == "residential"
        while s < min(s_end, 250.0):
            length = float(rng.uniform(8.0, 14.0) if house else rng.uniform(8.0, 35.0))
            if pl.in_crossing(s, s + length):
                s = crossing[1] + 2.0  # type: ignore[index]
                continue
            setback = float(rng.uniform(4.0, 14.0) if house else rng.uniform(0.0, 2.0))
            depth = float(rng.uniform(8.0, 14.0) if house else rng.uniform(12.0, 30.0))
            height = float(rng.uniform(5.0, 8.5) if house else rng.choice([rng.uniform(5, 12), rng.uniform(10, 40)]))
            if rng.random() < (0.75 if house else 0.92):
                dc = far + sign * (setback + depth / 2.0)
                sc = s + length / 2.0
                x, z = road.to_world(sc, dc)
                color = _jitter(rng, _srgb(_choice(rng, _HOUSES if house else _BUILDINGS)), 0.08)
                parts.append(Part("box", (float(x), -height / 2.0, float(z)), float(road.heading(sc)),
                                  (depth, height, length), "house" if house else "building", color, -1,
                                  int(rng.integers(1 << 30)), sign))  # fmt: skip
            s += length + float(rng.uniform(1.0, 8.0) if house else rng.uniform(0.0, 3.0))
        walls.append(Wall(far + sign * 40.0, -float(rng.uniform(8.0, 20.0)), 0.0, "treeline", 0.0, s_end, (),
                          float(rng.uniform(3.0, 6.0)), int(rng.integers(1 << 30))))  # fmt: skip
    return walls


def _place_trees(pl: _Placer, scene: str, lay: _Layout) -> None:
    """Trees near the road: beside the highway's verges, else along the sidewalks' outer edges."""
    rng, road, parts, occupied = pl.rng, pl.road, pl.parts, pl.occupied
    n_trees = {"highway": 4, "city street": 6, "residential": 14}[scene]
    for _ in range(int(rng.poisson(n_trees))):
        sign = 1 if rng.random() < 0.5 else -1
        if scene == "highway":
            d = (lay.right_far if sign > 0 else lay.left_far) + sign * float(rng.uniform(0.0, 6.0))
        else:
            walk = lay.sidewalk_right if sign > 0 else lay.sidewalk_left
            base = walk[1] - 0.6 if (walk and sign > 0) else walk[0] + 0.6 if walk else lay.right_far
            d = base + sign * float(rng.uniform(0.0, 4.0 if scene == "residential" else 0.5))
        s = float(rng.uniform(-5.0, 120.0))
        if pl.in_crossing(s - 3.0, s + 3.0) or not pl.free(s - 1.0, s + 1.0, d - 1.0, d + 1.0) or s > road.s_end:
            continue
        x, z = road.to_world(s, d)
        trunk_h = float(rng.uniform(2.0, 4.0))
        r = float(rng.uniform(1.8, 4.0))
        parts.append(Part("cyl", (float(x), 0.0, float(z)), 0.0, (float(rng.uniform(0.12, 0.3)), trunk_h + r * 0.5,
                          0.2), "bark", _jitter(rng, (0.06, 0.045, 0.035), 0.2)))  # fmt: skip
        green = _jitter(rng, (0.035, 0.06, 0.022), 0.25)
        if rng.random() < 0.2:
            green = _jitter(rng, (0.12, 0.08, 0.03), 0.2)  # autumn / dry
        parts.append(Part("ellipsoid", (float(x), -(trunk_h + r * 0.8), float(z)), float(rng.uniform(0, 6.28)),
                          (r, r * float(rng.uniform(0.8, 1.2)), r * float(rng.uniform(0.85, 1.15))), "foliage", green,
                          -1, int(rng.integers(1 << 30))))  # fmt: skip
        occupied.append((s - 1.0, s + 1.0, d - 1.0, d + 1.0))


def _place_lamps(pl: _Placer, scene: str, lay: _Layout) -> None:
    """Poles and street lamps along the right or both kerbs (lit, with a light each, at night)."""
    rng, road, parts, occupied, night = pl.rng, pl.road, pl.parts, pl.occupied, pl.night
    spacing_p = float(rng.uniform(25.0, 45.0))
    lamp_color = _choice(rng, ((1.0, 0.62, 0.28), (0.95, 0.95, 1.0), (1.0, 0.85, 0.6)))
    lamp_sides = (1, -1) if scene == "city street" else (1,) if rng.random() < 0.6 else (-1,)
    for sign in lamp_sides:
        edge = lay.right_edge if sign > 0 else lay.left_edge
        s = float(rng.uniform(0.0, spacing_p))
        while s < min(road.s_end, 220.0):
            d = edge + sign * float(rng.uniform(0.6, 1.2))
            if not pl.in_crossing(s - 1.0, s + 1.0) and pl.free(s - 0.4, s + 0.4, d - 0.4, d + 0.4):
                x, z = road.to_world(s, d)
                h_p = float(rng.uniform(7.0, 10.0))
                wood = scene == "residential" and rng.random() < 0.6
                color = (0.1, 0.075, 0.05) if wood else (0.18, 0.18, 0.19)
                parts.append(Part("cyl", (float(x), 0.0, float(z)), 0.0, (0.12, h_p, 0.12), "pole", color))
                head_d = d - sign * 1.8
                hx, hz = road.to_world(s, head_d)
                parts.append(Part("box", ((float(x) + float(hx)) / 2.0, -h_p + 0.15, (float(z) + float(hz)) / 2.0),
                                  float(road.heading(s)), (1.9, 0.12, 0.12), "pole", color))  # fmt: skip
                parts.append(Part("box", (float(hx), -h_p + 0.05, float(hz)), float(road.heading(s)), (0.7, 0.18, 0.35),
                                  "lamp", (0.3, 0.3, 0.3), -1, 0, 1, 1.0 if night else 0.0))  # fmt: skip
                if night and s < 160.0:
                    pl.lights.append(Light((float(hx), -h_p + 0.2, float(hz)), lamp_color, float(rng.uniform(15, 45)),
                                           (0.0, 1.0, 0.0), 0.9))  # fmt: skip
                occupied.append((s - 0.4, s + 0.4, d - 0.4, d + 0.4))
            s += spacing_p


def _place_signs(pl: _Placer, lay: _Layout) -> None:
    """Traffic signs on posts beside the road, most on the right."""
    rng, road, parts, objects, occupied = pl.rng, pl.road, pl.parts, pl.objects, pl.occupied
    for _ in range(int(rng.poisson(1.2))):
        sign = 1 if rng.random() < 0.75 else -1
        s = float(rng.uniform(10.0, 80.0))
        d = (lay.right_edge if sign > 0 else lay.left_edge) + sign * float(rng.uniform(0.8, 2.0))
        if pl.in_crossing(s - 1.0, s + 1.0) or not pl.free(s - 0.4, s + 0.4, d - 0.4, d + 0.4) or s > road.s_end:
            continue
        x, z = road.to_world(s, d)
        obj = len(objects)
        post_h = float(rng.uniform(2.0, 2.8))
        plate = float(rng.uniform(0.6, 1.0))
        parts.append(Part("cyl", (float(x), 0.0, float(z)), 0.0, (0.04, post_h, 0.04), "pole", (0.3, 0.3, 0.31)))
        color = _srgb(_choice(rng, ((200, 30, 30), (20, 90, 50), (230, 230, 230), (230, 190, 20), (30, 60, 150))))
        yaw_s = float(road.heading(s)) + math.pi
        parts.append(Part("box", (float(x), -post_h - plate / 2.0, float(z)), yaw_s, (plate, plate, 0.04), "sign",
                          color, obj, int(rng.integers(1 << 30))))  # fmt: skip
        objects.append(SceneObject("traffic sign", s, d, 0.04, plate, post_h + plate, yaw_s))
        occupied.append((s - 0.4, s + 0.4, d - 0.4, d + 0.4))

"""A monocular road camera: pinhole intrinsics plus its pose over a flat road (height, pitch, roll, yaw).

Frames (metres):

* **camera** (freespace's sensor frame): x right, y down, z forward (optical axis), origin at the optical centre;
  pixel (u, v) has the ray ``((u - cx) / fx, (v - cy) / fy, 1)``, pixel centres at integer (u, v), the top-left
  pixel's centre at (0, 0) (as :class:`~freespace.core.camera.PinholeIntrinsics`).
* **road**: X right (lateral), Y forward (longitudinal), Z up, right-handed, origin on the road surface directly
  below the optical centre, so the camera centre is at (0, 0, ``height_m``) and the road is the plane Z = 0.

Orientation (radians), applied as intrinsic rotations from a level camera (optical axis along road Y, image x
along road X): first ``yaw_rad`` about the road's Z axis (> 0 turns the optical axis toward +X, to the right),
then ``pitch_rad`` about the camera's x axis (> 0 tilts the optical axis down), then ``roll_rad`` about the optical
axis (> 0 lowers the camera's right side: the image x axis tilts toward +y). Every positive angle turns an axis
toward the camera's positive x or y axis. As a matrix (road from camera)::

    R = R_yaw(yaw) @ R_LEVEL @ R_x(pitch) @ R_z(roll),    p_road = R @ p_cam + (0, 0, height_m)

The car's hood: ``hood_rows`` is how many bottom rows of the image the car's own hood covers (0: none), or
``"auto"``: found in each frame's segmentation (:func:`freespace.predict.measure.detect_hood_rows`). Measurements
skip those rows.

Loaders: :meth:`RoadCamera.from_json` (our calibration JSON, below), :meth:`RoadCamera.from_kitti` (a KITTI
calibration text file), :meth:`RoadCamera.preset` (a named camera: ``bdd100k``, ``kitti``, ``sim``;
:data:`PRESETS`), and :class:`CalibrationSource`, which takes any of them by name or path and fits it to each
image's size. Every loader checks every number it reads (finite, in range, plausible for the image: see
:func:`check_intrinsics`) and raises :class:`~freespace.core.errors.FreespaceInputError` naming the file and the
field. The user's guide is ``docs/calibration.md``.

Calibration JSON (``format`` ``"freespace.road_camera"``, version 1; what :meth:`RoadCamera.to_json` writes)::

    {
      "format": "freespace.road_camera", "version": 1,           (optional on input)
      "width": 1280, "height": 720,                              (image size, pixels)
      "fx": 1000.0, "fy": 1000.0, "cx": 639.5, "cy": 359.5,      (pixels)
      "height_m": 1.5,                                           (camera over the road, metres)
      "pitch_deg": 2.0, "roll_deg": 0.0, "yaw_deg": 0.0,         (or pitch_rad, roll_rad, yaw_rad; roll, yaw
      "hood_rows": 0                                             optional, default 0; hood_rows optional, 0)
    }

Instead of the four numbers the file may give ``"intrinsics": {"fx", "fy", "cx", "cy", "width", "height"}`` or
``"K"`` (3x3, zero skew, last row 0 0 1); the image size may be ``"image_size": [width, height]``, and may be left
out when the caller knows it (``image_size=`` of :meth:`RoadCamera.from_dict`: the commands take each image's
own). ``"name"``, ``"source"`` and ``"comment"`` are accepted and ignored; any other key is an error (a misspelt
``"roll_dg"`` must not silently become roll 0).

The road simulator's calibration (:meth:`RoadCamera.to_simulator_dict`) is read as well, told apart
by its ``"camera_height_m"`` key: ``"width"``, ``"height"``, ``"fx"``, ``"fy"``, ``"cx"``, ``"cy"`` (pixels),
``"camera_height_m"``, ``"pitch_deg"``, ``"roll_deg"``, and the redundant ``"intrinsics"`` (3x3) and
``"world_from_camera"`` (4x4, its world frame x right, y down, z forward: our road frame is ``R_LEVEL`` of it),
which must agree with the numbers; its descriptive strings are ignored, and ``"distortion"`` must be ``"none"``.
Its angle conventions are ours (pitch > 0 looks down, roll > 0 turns the x axis toward y, no yaw). Either form may
also sit in a ``"camera"`` member of a larger object (a frame's metadata).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Generic, Literal, TypeVar, overload

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io.calib import calib_number, read_calibration_json, read_kitti_calib, shown_value

_T = TypeVar("_T")

#: The ``format`` tag of our calibration JSON, and its version.
JSON_FORMAT = "freespace.road_camera"
JSON_VERSION = 1
#: Largest |pitch| and |roll| accepted, degrees (exclusive): beyond, a road camera is mounted wrong or the angle
#: was given in the wrong unit.
MAX_PITCH_DEG = 45.0
MAX_ROLL_DEG = 45.0
#: Largest |yaw| accepted, degrees (exclusive): the camera must look ahead, not sideways.
MAX_YAW_DEG = 90.0
#: Largest camera height accepted, metres.
MAX_HEIGHT_M = 100.0
#: Field of view accepted along each image axis, degrees (exclusive): outside it a focal length is not in pixels
#: of this image (a normalised K, millimetres, another resolution's pixels).
MIN_FOV_DEG = 2.0
MAX_FOV_DEG = 175.0
#: Largest fy / fx (and fx / fy) accepted: road cameras have near-square pixels.
MAX_PIXEL_ASPECT = 2.0
#: How far outside the image the principal point may lie, as a fraction of the image's width (cx) or height (cy):
#: a crop moves it off centre, but 1e6 pixels is a typing error.
PRINCIPAL_POINT_MARGIN = 0.5
#: Largest image side accepted, pixels.
MAX_IMAGE_SIDE = 100_000
#: ``hood_rows`` may cover at most this share of the image's rows.
MAX_HOOD_FRACTION = 0.5
#: ``hood_rows`` value meaning "find the hood in each frame's segmentation".
HOOD_AUTO = "auto"
#: Largest relative aspect-ratio difference a preset is fitted across (KITTI's drives crop 1224..1242 x 370..376).
PRESET_ASPECT_TOLERANCE = 0.05

#: KITTI's recording set-up (Geiger et al., "Vision meets Robotics: The KITTI Dataset", IJRR 2013, Fig. 3):
#: the Velodyne HDL-64E is mounted 1.73 m above the road, the cameras 1.65 m.
KITTI_VELODYNE_HEIGHT_M = 1.73
KITTI_CAMERA_HEIGHT_M = 1.65
#: Most common KITTI colour image size (width, height), pixels; individual drives differ by a few pixels
#: (1224x370 .. 1242x376), so pass the real size when it is known.
KITTI_IMAGE_SIZE = (1242, 375)

#: Assumed BDD100K dashcam (no calibration is published; see :meth:`RoadCamera.bdd_default`).
BDD_FOCAL_PX_AT_1280 = 1000.0
BDD_HEIGHT_M = 1.3
#: Its pitch, degrees down: the horizon 0.40 of the height from the top, above every drivable pixel in 90 % of
#: 1,923 real BDD100K drivable maps (a level camera, the horizon at mid-height, is contradicted by 40 % of them).
BDD_PITCH_DEG = 4.0

#: Level camera -> road: X = x, Y = z, Z = -y (rows of the matrix).
R_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: KITTI velodyne (x forward, y left, z up) -> road (X right, Y forward, Z up), rotation part.
R_ROAD_FROM_VELO = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

_META_KEYS = frozenset({"format", "version", "name", "source", "comment", "seed"})  # "seed": the simulator writes it
#: Keys of the road simulator's camera calibration (:meth:`RoadCamera.to_simulator_dict`).
_SIM_KEYS = frozenset(
    {"width", "height", "intrinsics", "fx", "fy", "cx", "cy", "camera_height_m", "pitch_deg", "roll_deg", "yaw_deg",
     "world_from_camera", "pixel_convention", "camera_frame", "world_frame", "distortion", "hood_rows"}
)  # fmt: skip
#: How a KITTI file's intrinsics are named in messages.
_P2_NAMES = {"fx": "P2[0][0] (fx)", "fy": "P2[1][1] (fy)", "cx": "P2[0][2] (cx)", "cy": "P2[1][2] (cy)",
             "width": "image width", "height": "image height"}  # fmt: skip
#: The four intrinsic numbers, pixels, as top-level keys (our flat form and the simulator's).
_FLAT_INTRINSICS = ("fx", "fy", "cx", "cy")
_ANGLE_NAMES = ("pitch", "roll", "yaw")


def _rot_x(a: float) -> np.ndarray:
    """Pitch: the optical axis (0, 0, 1) goes to (0, sin a, cos a), i.e. down for a > 0."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _rot_z(a: float) -> np.ndarray:
    """Roll: the image x axis (1, 0, 0) goes to (cos a, sin a, 0), i.e. its right end down for a > 0."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_yaw(a: float) -> np.ndarray:
    """Yaw about road Z: the forward axis (0, 1, 0) goes to (sin a, cos a, 0), i.e. right for a > 0."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_road_from_camera(pitch_rad: float, roll_rad: float = 0.0, yaw_rad: float = 0.0) -> np.ndarray:
    """The (3, 3) rotation taking camera-frame vectors to road-frame vectors (see the module docstring)."""
    return _rot_yaw(yaw_rad) @ R_LEVEL @ _rot_x(pitch_rad) @ _rot_z(roll_rad)


def angles_from_rotation(rotation: np.ndarray) -> tuple[float, float, float]:
    """Invert :func:`rotation_road_from_camera`: (pitch, roll, yaw) radians of a (3, 3) road-from-camera rotation.

    Exact for |pitch| < 90 deg; the rotation must be orthonormal (not checked here).
    """
    r = np.asarray(rotation, dtype=np.float64)
    # Row 3 (road Z in camera coordinates) is -(cos p sin r, cos p cos r, sin p), whatever the yaw.
    pitch = math.asin(min(1.0, max(-1.0, -float(r[2, 2]))))
    roll = math.atan2(-float(r[2, 0]), -float(r[2, 1]))
    r_yaw = r @ (R_LEVEL @ _rot_x(pitch) @ _rot_z(roll)).T
    yaw = math.atan2(float(r_yaw[0, 1]), float(r_yaw[0, 0]))
    return pitch, roll, yaw


def _finite_number(value: object, what: str, path: str | os.PathLike[str] | None) -> float:
    try:
        return calib_number(value, what)
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, path) from None


HoodRows = int | Literal["auto"]


def check_intrinsics(intrinsics: PinholeIntrinsics, names: Mapping[str, str] | None = None) -> None:
    """Refuse intrinsics no road camera has: an image side of 0 or over 100000 pixels, a field of view outside
    (2, 175) degrees along either axis, fy / fx beyond 2 (or below 1/2), a principal point more than half the
    image outside it.

    Args:
        intrinsics: fx, fy, cx, cy (pixels) and the image size (pixels).
        names: the fields' names as a file spells them (``{"fx": "intrinsics.fx"}``), for the message.

    Raises:
        FreespaceInputError: ``"<field> ..."``, one line naming the field.
    """
    names = names or {}
    k = intrinsics

    def name(key: str) -> str:
        return names.get(key, key)

    for key, side in (("width", k.width), ("height", k.height)):
        if not 0 < side <= MAX_IMAGE_SIDE:
            raise FreespaceInputError(f"{name(key)} must be an image size of 1..{MAX_IMAGE_SIDE} pixels, got {side}")
    for key, focal, side in (("fx", k.fx, k.width), ("fy", k.fy, k.height)):
        calib_number(focal, name(key), 0.0, None, low_open=True, unit="pixels")
        fov = math.degrees(2.0 * math.atan(side / (2.0 * focal)))
        if not MIN_FOV_DEG < fov < MAX_FOV_DEG:
            raise FreespaceInputError(
                f"{name(key)} = {focal:g} pixels gives a {fov:.3g} degree field of view over {side} pixels "
                f"(accepted: {MIN_FOV_DEG:g}..{MAX_FOV_DEG:g}): a focal length in pixels of this image size expected"
            )
    if not 1.0 / MAX_PIXEL_ASPECT <= k.fy / k.fx <= MAX_PIXEL_ASPECT:
        raise FreespaceInputError(
            f"{name('fy')} / {name('fx')} = {k.fy / k.fx:.3g}; pixels that far from square are not a road camera's"
        )
    for key, centre, side in (("cx", k.cx, k.width), ("cy", k.cy, k.height)):
        margin = PRINCIPAL_POINT_MARGIN * side
        calib_number(centre, name(key), -0.5 - margin, side - 0.5 + margin, unit=f"pixels (a {side}-pixel image)")


def check_hood_rows(value: object, image_rows: int, field: str = "hood_rows") -> HoodRows:
    """``value`` as bottom rows of an ``image_rows``-row image the hood covers (0..half the rows), or ``"auto"``.

    Raises:
        FreespaceInputError: ``"<field> must be ..."``: not an integer (integral floats pass) nor ``"auto"``,
            negative, or more than half the image.
    """
    if isinstance(value, str) and value == HOOD_AUTO:
        return HOOD_AUTO
    limit = int(MAX_HOOD_FRACTION * image_rows)
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= limit:
        raise FreespaceInputError(
            f'{field} must be "auto" or an integer number of bottom rows in 0..{limit} (half of the image\'s '
            f"{image_rows}), got {shown_value(value)}"
        )
    return value


def _scaled_hood(hood: HoodRows, factor: float, rows: int) -> HoodRows:
    """Hood rows at ``factor`` times the resolution of an image now ``rows`` high, rounded up (the hood stays
    covered) and at most half of it."""
    if hood == HOOD_AUTO:
        return hood
    return min(math.ceil(hood * factor - 1e-9), int(MAX_HOOD_FRACTION * rows))


class _FromIntrinsics(Generic[_T]):
    """A read-only attribute of :class:`RoadCamera` that is its intrinsics' attribute of the same name (typed
    by its parameter: ``_FromIntrinsics[float]`` reads as a float)."""

    def __init__(self, doc: str) -> None:
        self.__doc__ = doc
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> _FromIntrinsics[_T]: ...
    @overload
    def __get__(self, obj: object, owner: type | None = None) -> _T: ...
    def __get__(self, obj: object | None, owner: type | None = None) -> _T | _FromIntrinsics[_T]:
        return self if obj is None else getattr(obj.intrinsics, self.name)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class RoadCamera:
    """A pinhole camera over a flat road; frames and angle signs in the module docstring.

    Attributes:
        intrinsics: fx, fy, cx, cy in pixels and the image size (width, height > 0), pixels.
        height_m: height of the optical centre above the road, metres (0 < h <= 100).
        pitch_rad: tilt of the optical axis below the horizontal, radians (> 0 looks down; |pitch| < 45 deg).
        roll_rad: rotation about the optical axis, radians (> 0 lowers the camera's right side; |roll| < 45 deg).
        yaw_rad: heading of the optical axis relative to road Y, radians (> 0 looks right; |yaw| < 90 deg).
        hood_rows: bottom image rows the car's hood covers (0..H / 2), or ``"auto"``: found per frame in its
            segmentation (:func:`freespace.predict.measure.detect_hood_rows`).
    """

    intrinsics: PinholeIntrinsics
    height_m: float
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    yaw_rad: float = 0.0
    hood_rows: HoodRows = 0

    def __post_init__(self) -> None:
        k = self.intrinsics
        if not isinstance(k, PinholeIntrinsics):
            raise FreespaceInputError(f"RoadCamera intrinsics must be PinholeIntrinsics, got {type(k).__name__}")
        if k.width <= 0 or k.height <= 0:
            raise FreespaceInputError(
                f"RoadCamera intrinsics need the image size (width, height > 0), got {k.width}x{k.height}"
            )
        check_intrinsics(k, {n: f"RoadCamera intrinsics {n}" for n in ("fx", "fy", "cx", "cy", "width", "height")})
        object.__setattr__(self, "hood_rows", check_hood_rows(self.hood_rows, k.height, "RoadCamera hood_rows"))
        h = _finite_number(self.height_m, "RoadCamera height_m", None)
        if not 0.0 < h <= MAX_HEIGHT_M:
            raise FreespaceInputError(f"RoadCamera height_m must be in (0, {MAX_HEIGHT_M:g}] metres, got {h}")
        object.__setattr__(self, "height_m", h)
        for name, limit in zip(_ANGLE_NAMES, (MAX_PITCH_DEG, MAX_ROLL_DEG, MAX_YAW_DEG), strict=True):
            a = _finite_number(getattr(self, f"{name}_rad"), f"RoadCamera {name}_rad", None)
            if abs(a) >= math.radians(limit):
                raise FreespaceInputError(
                    f"RoadCamera |{name}| must be < {limit:g} degrees, got {math.degrees(a):.4g} degrees "
                    f"({a:.4g} rad): radians expected"
                )
            object.__setattr__(self, f"{name}_rad", a)

    # ----------------------------------------------------------------------------------------------- geometry

    @property
    def shape(self) -> tuple[int, int]:
        """Image (height, width), pixels."""
        return self.intrinsics.height, self.intrinsics.width

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) float64 rotation road from camera: ``p_road = rotation @ p_cam + centre``."""
        return rotation_road_from_camera(self.pitch_rad, self.roll_rad, self.yaw_rad)

    @property
    def centre(self) -> np.ndarray:
        """(3,) optical centre in the road frame, metres: (0, 0, height_m)."""
        return np.array([0.0, 0.0, self.height_m])

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix, pixels."""
        k = self.intrinsics
        return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])

    def with_pitch(self, pitch_rad: float) -> RoadCamera:
        """The same camera with another pitch (radians)."""
        return replace(self, pitch_rad=pitch_rad)

    def scaled(self, factor: float) -> RoadCamera:
        """The same camera at ``factor`` times the image resolution (pose unchanged; hood rows rounded up)."""
        intrinsics = self.intrinsics.scaled(factor)
        return replace(self, intrinsics=intrinsics, hood_rows=_scaled_hood(self.hood_rows, factor, intrinsics.height))

    def with_hood_rows(self, hood_rows: HoodRows) -> RoadCamera:
        """The same camera with another hood (bottom rows, or ``"auto"``)."""
        return replace(self, hood_rows=hood_rows)

    def fitted(self, shape: tuple[int, int], tolerance: float = PRESET_ASPECT_TOLERANCE) -> RoadCamera:
        """This camera for images of ``shape`` (H, W) pixels of about the same aspect ratio (a preset's way):
        focal lengths scaled by the width ratio, the principal point at the same place relative to the image,
        hood rows scaled by the height ratio (rounded up); itself when the size is its own.

        Raises:
            FreespaceInputError: aspect ratios that differ by more than ``tolerance`` (relative).
        """
        h, w = int(shape[0]), int(shape[1])
        if self.shape == (h, w):
            return self
        ch, cw = self.shape
        if h <= 0 or w <= 0 or abs((w / h) / (cw / ch) - 1.0) > tolerance:
            raise FreespaceInputError(
                f"the image is {w} x {h}, the camera is for {cw} x {ch} images (aspect {cw / ch:.3g}, the image's "
                f"{w / max(h, 1):.3g}): give a calibration of this camera"
            )
        sx, sy = w / cw, h / ch
        k = self.intrinsics
        intrinsics = PinholeIntrinsics(k.fx * sx, k.fy * sx, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5, w, h)
        return replace(self, intrinsics=intrinsics, hood_rows=_scaled_hood(self.hood_rows, sy, h))

    def for_image_size(self, shape: tuple[int, int]) -> RoadCamera:
        """This camera for images of ``shape`` (H, W) pixels: itself, or rescaled (same field of view and pose)
        to an image of the same aspect ratio.

        Raises:
            FreespaceInputError: an image of another aspect ratio (or one the scaling cannot reach exactly).
        """
        h, w = int(shape[0]), int(shape[1])
        if self.shape == (h, w):
            return self
        ch, cw = self.shape
        if w * ch != h * cw:
            raise FreespaceInputError(
                f"the image is {w} x {h}, the calibration is for {cw} x {ch} images (another aspect ratio)"
            )
        camera = self.scaled(w / cw)
        if camera.shape != (h, w):
            raise FreespaceInputError(f"the image is {w} x {h}, the calibration is for {cw} x {ch} images")
        return camera

    fx = _FromIntrinsics[float]("Focal length along x, pixels.")
    fy = _FromIntrinsics[float]("Focal length along y, pixels.")
    cx = _FromIntrinsics[float]("Principal point x, pixels.")
    cy = _FromIntrinsics[float]("Principal point y, pixels.")
    width = _FromIntrinsics[int]("Image width, pixels.")
    height = _FromIntrinsics[int]("Image height, pixels.")

    # ------------------------------------------------------------------- the road simulator's world frame

    @property
    def world_rotation(self) -> np.ndarray:
        """(3, 3) float64 world-from-camera rotation in the road simulator's world frame (x right, y down, z
        forward along the car's heading; the road frame is ``R_LEVEL`` of it): its columns are the camera's x, y,
        z axes. The simulator's cameras have no yaw (the scene turns the road instead)."""
        p, r = self.pitch_rad, self.roll_rad
        x = np.array([1.0, 0.0, 0.0])
        y = np.array([0.0, math.cos(p), -math.sin(p)])
        z = np.array([0.0, math.sin(p), math.cos(p)])
        rot = np.stack([math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y, z], axis=1)
        return rot if self.yaw_rad == 0.0 else R_LEVEL.T @ _rot_yaw(self.yaw_rad) @ R_LEVEL @ rot

    @property
    def world_centre(self) -> np.ndarray:
        """(3,) float64 optical centre in the simulator's world frame, metres: (0, -height_m, 0)."""
        return np.array([0.0, -self.height_m, 0.0])

    @property
    def world_from_camera(self) -> np.ndarray:
        """(4, 4) float64 homogeneous transform taking camera-frame points to the simulator's world frame."""
        t = np.eye(4)
        t[:3, :3] = self.world_rotation
        t[:3, 3] = self.world_centre
        return t

    def project_world(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Simulator-world points (N, 3), metres -> pixel u (N,), v (N,) and depth z (N,) along the optical axis,
        metres (u, v are inf or nan for z <= 0)."""
        pc = (np.asarray(points, dtype=np.float64) - self.world_centre) @ self.world_rotation
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * pc[:, 0] / z + self.cx
            v = self.fy * pc[:, 1] / z + self.cy
        return u, v, z

    def to_simulator_dict(self) -> dict[str, Any]:
        """The road simulator's calibration JSON (what its ``calib/`` files hold; :meth:`from_dict` reads it)."""
        out: dict[str, Any] = {
            "width": self.width,
            "height": self.height,
            "intrinsics": self.K.tolist(),
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "camera_height_m": self.height_m,
            "pitch_deg": math.degrees(self.pitch_rad),
            "roll_deg": math.degrees(self.roll_rad),
        }
        if self.yaw_rad:
            out["yaw_deg"] = math.degrees(self.yaw_rad)
        if self.hood_rows:
            out["hood_rows"] = self.hood_rows
        out.update(
            {
                "world_from_camera": self.world_from_camera.tolist(),
                "pixel_convention": "pixel centres at integer (u, v); ray ((u - cx) / fx, (v - cy) / fy, 1)",
                "camera_frame": "x right, y down, z forward (optical axis), metres",
                "world_frame": "origin on the ground below the camera, x right, y down, z forward (car heading); "
                "ground plane y = 0",
                "distortion": "none",
            }
        )
        return out

    # ----------------------------------------------------------------------------------------------- loaders

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        path: str | os.PathLike[str] | None = None,
        *,
        image_size: tuple[int, int] | None = None,
    ) -> RoadCamera:
        """Build from a calibration JSON object: ours or the road simulator's (module docstring).

        An object without a camera height of its own but with a ``"camera"`` object (a frame's metadata) is read
        from that member. ``path`` only names the source in errors.

        Args:
            data: the JSON object.
            path: the file it came from (named in errors), or None.
            image_size: (width, height) pixels, used when the object gives no image size; None: it must give one.

        Raises:
            FreespaceInputError: ``"<path>: <field> ..."``: unknown or missing keys, a number that is not finite,
                out of range or implausible (:func:`check_intrinsics`), contradicting redundant matrices.
        """
        if not isinstance(data, Mapping):
            raise FreespaceInputError(f"road camera calibration must be a JSON object, got {type(data).__name__}", path)
        if "height_m" not in data and "camera_height_m" not in data and isinstance(data.get("camera"), Mapping):
            data = data["camera"]
        try:
            if "camera_height_m" in data:
                return cls._from_simulator_dict(data, image_size)
            return cls._from_our_dict(data, image_size)
        except FreespaceInputError as exc:
            if path is None or exc.path is not None:
                raise
            raise type(exc)(exc.reason, path) from None

    @classmethod
    def _from_our_dict(cls, data: Mapping[str, Any], image_size: tuple[int, int] | None) -> RoadCamera:
        accepted = {"intrinsics", "K", "image_size", "width", "height", "height_m", "hood_rows", *_FLAT_INTRINSICS}
        accepted |= {f"{n}_{u}" for n in _ANGLE_NAMES for u in ("deg", "rad")}
        _reject_unknown(data, accepted | _META_KEYS)
        if "format" in data and data["format"] != JSON_FORMAT:
            raise FreespaceInputError(f"format must be {JSON_FORMAT!r}, got {data['format']!r}")
        if "version" in data and data["version"] != JSON_VERSION:
            raise FreespaceInputError(f"version {data['version']!r} is not supported (expected {JSON_VERSION})")
        intrinsics = _intrinsics_from(data, image_size)
        if "height_m" not in data:
            raise FreespaceInputError("road camera calibration lacks 'height_m' (camera over the road, metres)")
        height_m = calib_number(data["height_m"], "height_m", 0.0, MAX_HEIGHT_M, low_open=True, unit="metres")
        angles = {}
        for name in _ANGLE_NAMES:
            deg, rad = f"{name}_deg", f"{name}_rad"
            if deg in data and rad in data:
                raise FreespaceInputError(f"give {deg!r} or {rad!r}, not both")
            if deg in data or rad in data:
                angles[name] = _angle(data, name)
            elif name == "pitch":
                raise FreespaceInputError("road camera calibration lacks 'pitch_deg' (or 'pitch_rad')")
            else:
                angles[name] = 0.0
        hood = check_hood_rows(data.get("hood_rows", 0), intrinsics.height)
        return cls(intrinsics, height_m, angles["pitch"], angles["roll"], angles["yaw"], hood)

    @classmethod
    def _from_simulator_dict(cls, data: Mapping[str, Any], image_size: tuple[int, int] | None) -> RoadCamera:
        """:meth:`RoadCamera.to_simulator_dict`'s form (world frame x right, y down, z forward)."""
        _reject_unknown(data, _SIM_KEYS | _META_KEYS)
        missing = [k for k in ("fx", "fy", "cx", "cy", "pitch_deg") if k not in data]
        if missing:
            raise FreespaceInputError(f"simulator camera calibration lacks {', '.join(missing)}")
        if data.get("distortion", "none") != "none":
            raise FreespaceInputError(f"lens distortion is not modelled, got distortion {data['distortion']!r}")
        numbers = {k: data[k] for k in _FLAT_INTRINSICS}
        intrinsics = _checked_intrinsics(numbers, _image_size(data, image_size))
        camera = cls(
            intrinsics,
            calib_number(data["camera_height_m"], "camera_height_m", 0.0, MAX_HEIGHT_M, low_open=True, unit="metres"),
            _angle(data, "pitch"),
            _angle(data, "roll") if "roll_deg" in data else 0.0,
            _angle(data, "yaw") if "yaw_deg" in data else 0.0,
            check_hood_rows(data.get("hood_rows", 0), intrinsics.height),
        )
        # The redundant matrices must agree with the numbers (a hand-edited file could contradict itself).
        if "intrinsics" in data:
            k = _matrix(data["intrinsics"], (3, 3), "intrinsics")
            if not np.allclose(k, camera.K, rtol=1e-9, atol=1e-9):
                raise FreespaceInputError(f"intrinsics matrix {k.tolist()} disagrees with fx, fy, cx, cy")
        if "world_from_camera" in data:
            t = _matrix(data["world_from_camera"], (4, 4), "world_from_camera")
            # Simulator world (x right, y down, z forward) -> road (X right, Y forward, Z up) is R_LEVEL.
            if not (
                np.allclose(R_LEVEL @ t[:3, :3], camera.rotation, atol=1e-6)
                and np.allclose(R_LEVEL @ t[:3, 3], camera.centre, atol=1e-6)
            ):
                raise FreespaceInputError("world_from_camera disagrees with camera_height_m, pitch_deg and roll_deg")
        return camera

    @classmethod
    def from_json(cls, path: str | os.PathLike[str], *, image_size: tuple[int, int] | None = None) -> RoadCamera:
        """Read our calibration JSON or the simulator's (module docstring); ``image_size`` (width, height) pixels
        stands in for a size the file does not give.

        Raises:
            FreespaceInputError: naming the file and the field: missing, not JSON, unknown or missing keys, values
                that are not finite, out of range or implausible.
        """
        return cls.from_dict(read_calibration_json(path), path, image_size=image_size)

    def to_dict(self) -> dict[str, Any]:
        """Our calibration JSON object (the flat form of the module docstring; angles in degrees)."""
        k = self.intrinsics
        return {
            "format": JSON_FORMAT,
            "version": JSON_VERSION,
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "height_m": self.height_m,
            "pitch_deg": math.degrees(self.pitch_rad),
            "roll_deg": math.degrees(self.roll_rad),
            "yaw_deg": math.degrees(self.yaw_rad),
            "hood_rows": self.hood_rows,
        }

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_dict` as JSON, atomically; returns the path written."""
        final = Path(path)
        with atomic_write(final) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        return final

    @classmethod
    def from_kitti(
        cls,
        calib_path: str | os.PathLike[str],
        height_m: float | None = None,
        *,
        image_size: tuple[int, int] = KITTI_IMAGE_SIZE,
        velodyne_height_m: float = KITTI_VELODYNE_HEIGHT_M,
    ) -> RoadCamera:
        """The left colour camera (``P2``) of a KITTI calibration file over the road.

        Intrinsics come from ``P2`` (rectified, so zero skew). Orientation and height come from
        ``R0_rect @ Tr_velo_to_cam`` under KITTI's set-up assumption: **the velodyne frame (x forward, y left,
        z up) is level with the road and the road is the plane z = -velodyne_height_m (1.73 m) in it**. That holds
        for the car at rest on flat ground; braking, load and slopes break it by up to a degree or two, which
        at 30 m is metres (see :func:`~freespace.geometry.ground.pitch_error_sensitivity`). The camera's own
        offset in ``P2`` (the stereo baseline part, about 6 cm) is included in its position.

        Args:
            calib_path: a KITTI object / road / tracking calibration text file with ``P2``, ``R0_rect`` (or
                ``R_rect``) and ``Tr_velo_to_cam`` (or ``Tr_velo_cam``).
            height_m: camera height over the road, metres, overriding the derived one (e.g.
                :data:`KITTI_CAMERA_HEIGHT_M`, 1.65 m, the set-up's nominal value). None: derived, camera
                centre's velodyne z + ``velodyne_height_m``; on the real calibrations that is about 1.65 m.
            image_size: (width, height) of the colour images, pixels (the calibration file does not hold it).
            velodyne_height_m: height of the velodyne origin over the road, metres.

        Raises:
            FreespaceInputError: naming the file: unreadable, matrices missing or of the wrong shape, a
                non-orthonormal rotation, or a pose outside :class:`RoadCamera`'s limits.
        """
        calib = read_kitti_calib(calib_path)
        try:
            p2, r_rect_from_velo, t_rect_from_velo = kitti_matrices(calib)
            k3 = p2[:, :3]
            if abs(k3[0, 1]) > 1e-6 * abs(k3[0, 0]) or np.abs(k3[2] - [0.0, 0.0, 1.0]).max() > 1e-9 or k3[1, 0]:
                raise FreespaceInputError(f"P2 must be a rectified K [I | t] (zero skew), got {p2.tolist()}")
            # P2 = K [I | t]: camera 2 sits at -t in the rectified frame.
            centre_rect = -np.linalg.solve(k3, p2[:, 3])
            r_road_from_cam = R_ROAD_FROM_VELO @ r_rect_from_velo.T  # cam2 shares the rectified orientation
            pitch, roll, yaw = angles_from_rotation(r_road_from_cam)
            centre_velo = r_rect_from_velo.T @ (centre_rect - t_rect_from_velo)
            derived_height = float(centre_velo[2]) + _finite_number(velodyne_height_m, "velodyne_height_m", None)
            width, height = image_size
            intrinsics = PinholeIntrinsics(
                fx=float(k3[0, 0]), fy=float(k3[1, 1]), cx=float(k3[0, 2]), cy=float(k3[1, 2]),
                width=width, height=height,
            )  # fmt: skip
            check_intrinsics(intrinsics, _P2_NAMES)
            return cls(
                intrinsics=intrinsics,
                height_m=derived_height if height_m is None else height_m,
                pitch_rad=pitch,
                roll_rad=roll,
                yaw_rad=yaw,
            )
        except FreespaceInputError as exc:
            raise FreespaceInputError(f"KITTI calibration: {exc.reason}", calib_path) from None

    @classmethod
    def bdd_default(cls, width: int = 1280, height: int = 720) -> RoadCamera:
        """An assumed BDD100K dashcam; BDD100K publishes no calibration.

        The maintainers say the videos come from crowd-sourced phones (iPhone 5 class, bdd100k/bdd100k issue
        #162) without per-camera calibration. Assumptions, all to be replaced by a real calibration when one
        exists:

        * focal length fx = fy = 1000 px at 1280x720 (horizontal field of view 65.2 deg, vertical 39.6 deg),
          scaled with ``width``; the iPhone 5 spec (4.12 mm lens, 4.54 mm sensor width) would give about
          1160 px if video used the full sensor width, so the true value is likely 1000-1160 px: a 16 %
          spread in every flat-ground distance;
        * principal point at the image centre ((width - 1) / 2, (height - 1) / 2);
        * height 1.3 m (a phone behind the windscreen of a passenger car); roll and yaw 0;
        * pitch :data:`BDD_PITCH_DEG` (4 deg) down, the horizon 0.40 of the height from the top: in 90 % of 1,923
          real BDD100K drivable maps every drivable pixel lies below that row, while 40 % of them reach above
          the image centre (where a level camera's horizon would be). Where a frame's horizon is lower the
          flat-ground distances come out short, never long (about 30 % short at 15 m for a horizon at 0.45).

        The hood shows in the bottom rows of many frames; the ``bdd100k`` preset finds it per frame.
        """
        if (
            isinstance(width, bool)
            or not isinstance(width, int)
            or isinstance(height, bool)
            or not isinstance(height, int)
        ):
            raise FreespaceInputError(f"image size must be integers, got {width!r}x{height!r}")
        if width <= 0 or height <= 0:
            raise FreespaceInputError(f"image size must be positive, got {width}x{height}")
        f = BDD_FOCAL_PX_AT_1280 * width / 1280.0
        intrinsics = PinholeIntrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)
        return cls(intrinsics=intrinsics, height_m=BDD_HEIGHT_M, pitch_rad=math.radians(BDD_PITCH_DEG))

    @classmethod
    def preset(cls, name: str, shape: tuple[int, int] | None = None) -> RoadCamera:
        """A named camera of :data:`PRESETS` (``bdd100k``, ``kitti``, ``sim``), at its own image size or fitted
        to images of ``shape`` (H, W) pixels (:meth:`fitted`: focal lengths scaled by the width, aspect ratios
        within 5 %).

        Raises:
            FreespaceInputError: an unknown name (the message lists the presets), or an image of another shape.
        """
        if name not in PRESETS:
            raise FreespaceInputError(f"no camera preset {name!r}; presets: {', '.join(PRESETS)}")
        camera = PRESETS[name].camera
        if shape is None:
            return camera
        try:
            return camera.fitted(shape)
        except FreespaceInputError as exc:
            raise FreespaceInputError(f"camera preset {name!r}: {exc.reason}") from None


@dataclass(frozen=True)
class CameraPreset:
    """A named road camera (:meth:`RoadCamera.preset`).

    Attributes:
        name: what ``--calib`` takes.
        camera: the camera at its own image size, with its hood.
        summary: one line: whose camera it is and where the numbers come from.
    """

    name: str
    camera: RoadCamera
    summary: str


def _kitti_preset() -> RoadCamera:
    # P_rect_02 of KITTI's 2011_09_26 calibration (the colour camera of the raw, object and road data sets):
    # fx = fy = 721.5377, cx = 609.5593, cy = 172.854 at 1242 x 375; 1.65 m over the road (Geiger et al. 2013);
    # level, as KITTI's set-up assumes the velodyne; mounted on the roof: no hood.
    k = PinholeIntrinsics(721.5377, 721.5377, 609.5593, 172.854, *KITTI_IMAGE_SIZE)
    return RoadCamera(k, KITTI_CAMERA_HEIGHT_M)


def _sim_preset() -> RoadCamera:
    # The middle of the road simulator's ranges (freespace.synth.road_scene.RoadConfig; tests/geometry checks
    # the two agree): 640 x 360, 65 degrees horizontal field of view, square pixels, the principal point at the
    # image centre, 1.4 m over the road, pitch 1.5 degrees; its hood differs frame to frame: found per frame.
    f = 320.0 / math.tan(math.radians(SIM_HFOV_DEG / 2.0))
    k = PinholeIntrinsics(f, f, 319.5, 179.5, 640, 360)
    return RoadCamera(k, SIM_HEIGHT_M, math.radians(SIM_PITCH_DEG), hood_rows=HOOD_AUTO)


#: The road simulator's camera, the middle of its ranges (``RoadConfig``: 60-70 deg, 1.2-1.6 m, -1..4 deg).
SIM_HFOV_DEG = 65.0
SIM_HEIGHT_M = 1.4
SIM_PITCH_DEG = 1.5

#: Named cameras for ``--calib NAME`` (:meth:`RoadCamera.preset`); every one an assumption where the frames'
#: own calibration is unknown.
PRESETS: Mapping[str, CameraPreset] = MappingProxyType(
    {
        "bdd100k": CameraPreset(
            "bdd100k",
            replace(RoadCamera.bdd_default(), hood_rows=HOOD_AUTO),
            "assumed BDD100K dash camera (none is published): fx = fy = 1000 px at 1280 x 720, 1.3 m, pitched 4 deg "
            "down (the horizon above the drivable area of 90 % of real BDD100K maps); "
            "the hood, different in every car, found per frame",
        ),
        "kitti": CameraPreset(
            "kitti",
            _kitti_preset(),
            "KITTI's colour camera (P_rect_02 of 2011_09_26) at 1242 x 375, 1.65 m, level; no hood",
        ),
        "sim": CameraPreset(
            "sim",
            _sim_preset(),
            "the road simulator's camera, the middle of its ranges: 640 x 360, 65 deg field of view, 1.4 m, "
            "pitch 1.5 deg; the hood found per frame",
        ),
    }
)


class CalibrationSource:
    """The road camera of a calibration given by name or path, for each image size.

    ``spec`` is a preset name (:data:`PRESETS`, unless a file of that name exists), a KITTI calibration text file
    (``.txt``: the image size is each image's own), or a calibration JSON (ours or the simulator's). A JSON file
    made for another image size is scaled to the image when the aspect ratio matches; a preset is fitted to it
    (:meth:`RoadCamera.fitted`); a JSON file without an image size takes the image's.

    Attributes:
        spec: what was given.
        kind: ``"preset"``, ``"kitti"`` or ``"json"``.
        path: the file, or None for a preset.
        camera: the camera at its own image size (a KITTI file's at KITTI's usual size; a size-less JSON file's:
            None until an image is seen).
    """

    def __init__(self, spec: str | os.PathLike[str]) -> None:
        self.spec = str(spec)
        path = Path(spec)
        self._by_size: dict[tuple[int, int], tuple[RoadCamera, str | None]] = {}
        self.camera: RoadCamera | None
        if self.spec in PRESETS and not path.is_file():
            self.kind, self.path = "preset", None
            self.camera = PRESETS[self.spec].camera
        elif not path.exists() and not path.suffix:
            raise FreespaceInputError(f"no such file, nor a camera preset (presets: {', '.join(PRESETS)})", path)
        elif path.suffix.lower() == ".txt":
            self.kind, self.path = "kitti", path
            self.camera = RoadCamera.from_kitti(path)
        else:
            self.kind, self.path = "json", path
            data = read_calibration_json(path)
            self._data = data
            try:
                self.camera = RoadCamera.from_dict(data, path)
            except _NoImageSize:
                self.camera = None  # the size comes from each image
        if self.camera is not None:
            self._by_size[self.camera.shape] = (self.camera, None)

    @property
    def hood_auto(self) -> bool:
        """Whether the calibration's hood is ``"auto"`` (found per frame in a segmentation)."""
        if self.camera is not None:
            return self.camera.hood_rows == HOOD_AUTO
        inner = self._data.get("camera", self._data) if isinstance(self._data, Mapping) else {}
        return isinstance(inner, Mapping) and inner.get("hood_rows") == HOOD_AUTO

    @property
    def label(self) -> str:
        """How messages name it: ``camera preset 'bdd100k'`` or the file's path."""
        return f"camera preset {self.spec!r}" if self.kind == "preset" else str(self.path)

    def fit(self, shape: tuple[int, int]) -> tuple[RoadCamera, str | None]:
        """The camera for images of ``shape`` (H, W) pixels, and a note the first time it had to be rescaled to
        that size (None otherwise).

        Raises:
            FreespaceInputError: naming the file (or preset): an image the calibration cannot be fitted to.
        """
        h, w = int(shape[0]), int(shape[1])
        if (h, w) in self._by_size:
            return self._by_size[(h, w)][0], None
        note = None
        if self.kind == "kitti":
            camera = RoadCamera.from_kitti(self.path, image_size=(w, h))
        elif self.camera is None:
            camera = RoadCamera.from_dict(self._data, self.path, image_size=(w, h))
        elif self.kind == "preset":
            camera = RoadCamera.preset(self.spec, (h, w))
            ch, cw = self.camera.shape
            note = f"{self.label} is for {cw} x {ch} images: fitted to {w} x {h} (focal x {w / cw:.4g})"
        else:
            try:
                camera = self.camera.for_image_size((h, w))
            except FreespaceInputError as exc:
                raise FreespaceInputError(exc.reason, self.path) from None
            ch, cw = self.camera.shape
            note = f"{self.label} is for {cw} x {ch} images: scaled to {w} x {h}"
        self._by_size[(h, w)] = (camera, note)
        return camera, note

    def for_size(self, shape: tuple[int, int]) -> RoadCamera:
        """:meth:`fit` without the note."""
        return self.fit(shape)[0]


def _reject_unknown(data: Mapping[str, Any], accepted: frozenset[str] | set[str]) -> None:
    unknown = sorted(set(data) - set(accepted))
    if unknown:
        raise FreespaceInputError(
            f"unknown key(s) {', '.join(map(repr, unknown))} in road camera calibration; "
            f"accepted: {', '.join(sorted(accepted))}"
        )


def _matrix(value: object, shape: tuple[int, int], name: str) -> np.ndarray:
    try:
        mat = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FreespaceInputError(f"{name!r} must be a {shape[0]}x{shape[1]} array of numbers, got {value!r}") from None
    if mat.shape != shape or not np.isfinite(mat).all():
        raise FreespaceInputError(f"{name!r} must be a finite {shape[0]}x{shape[1]} array, got shape {mat.shape}")
    return mat


def _angle(data: Mapping[str, Any], name: str) -> float:
    """The angle ``name`` (pitch, roll, yaw) of a calibration object, radians, from ``<name>_deg`` or
    ``<name>_rad``, checked against its limit in the file's own unit."""
    limit = {"pitch": MAX_PITCH_DEG, "roll": MAX_ROLL_DEG, "yaw": MAX_YAW_DEG}[name]
    if f"{name}_deg" in data:
        key = f"{name}_deg"
        return math.radians(calib_number(data[key], key, -limit, limit, low_open=True, high_open=True, unit="degrees"))
    key, lim = f"{name}_rad", math.radians(limit)
    try:
        return calib_number(data[key], key, -lim, lim, low_open=True, high_open=True, unit="radians")
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"{exc.reason} (+-{limit:g} degrees; radians expected)") from None


def _size_number(value: object, field: str) -> int:
    """An image side, pixels: an integer (an integral float passes) in 1..MAX_IMAGE_SIDE."""
    x = calib_number(value, field, 1, MAX_IMAGE_SIDE, unit="pixels")
    if x != int(x):
        raise FreespaceInputError(f"{field} must be a whole number of pixels, got {value!r}")
    return int(x)


class _NoImageSize(FreespaceInputError):
    """A calibration without an image size, read without the image's (:class:`CalibrationSource` then takes each
    image's own)."""


def _image_size(data: Mapping[str, Any], fallback: tuple[int, int] | None) -> tuple[int, int]:
    """(width, height) pixels of a calibration object: ``width`` and ``height``, or ``image_size``, else
    ``fallback`` (the image's own), else an error."""
    if "image_size" in data:
        if "width" in data or "height" in data:
            raise FreespaceInputError("give 'image_size' or 'width' and 'height', not both")
        size = data["image_size"]
        if not isinstance(size, list | tuple) or len(size) != 2:
            raise FreespaceInputError(f"'image_size' must be [width, height] in pixels, got {size!r}")
        return _size_number(size[0], "image_size[0] (width)"), _size_number(size[1], "image_size[1] (height)")
    if "width" in data and "height" in data:
        return _size_number(data["width"], "width"), _size_number(data["height"], "height")
    if "width" in data or "height" in data:
        raise FreespaceInputError("give both 'width' and 'height' (image size, pixels)")
    if fallback is None:
        raise _NoImageSize("give the image size: 'width' and 'height' (pixels)")
    return _size_number(fallback[0], "image width"), _size_number(fallback[1], "image height")


def _checked_intrinsics(
    numbers: Mapping[str, object], size: tuple[int, int], names: Mapping[str, str] | None = None
) -> PinholeIntrinsics:
    """fx, fy, cx, cy (pixels) of a file, each a finite number, plausible for an image of ``size`` (width,
    height); ``names`` spells the fields as the file does."""
    names = names or {}
    values = {k: calib_number(numbers[k], names.get(k, k)) for k in _FLAT_INTRINSICS}
    for k in ("fx", "fy"):
        calib_number(values[k], names.get(k, k), 0.0, None, low_open=True, unit="pixels")
    intrinsics = PinholeIntrinsics(values["fx"], values["fy"], values["cx"], values["cy"], size[0], size[1])
    check_intrinsics(intrinsics, names)
    return intrinsics


def _intrinsics_from(data: Mapping[str, Any], image_size: tuple[int, int] | None) -> PinholeIntrinsics:
    """The intrinsics of our calibration object: top-level fx, fy, cx, cy, an ``intrinsics`` object, or ``K``."""
    flat = [k for k in _FLAT_INTRINSICS if k in data]
    forms = [form for form, given in (("fx/fy/cx/cy", flat), ("intrinsics", "intrinsics" in data), ("K", "K" in data))
             if given]  # fmt: skip
    if len(forms) != 1:
        raise FreespaceInputError(
            "road camera calibration needs exactly one of 'fx', 'fy', 'cx', 'cy' (pixels), 'intrinsics' or 'K'"
            + (f"; got {' and '.join(forms)}" if forms else "")
        )
    if flat:
        missing = [k for k in _FLAT_INTRINSICS if k not in data]
        if missing:
            raise FreespaceInputError(f"road camera calibration lacks {', '.join(map(repr, missing))} (pixels)")
        return _checked_intrinsics(data, _image_size(data, image_size))
    if "intrinsics" in data:
        if any(k in data for k in ("image_size", "width", "height")):
            raise FreespaceInputError("give the image size inside 'intrinsics' (width, height), not beside it")
        inner = data["intrinsics"]
        if not isinstance(inner, Mapping):
            raise FreespaceInputError(f"'intrinsics' must be a JSON object, got {type(inner).__name__}")
        missing = [k for k in _FLAT_INTRINSICS if k not in inner]
        if missing:
            raise FreespaceInputError(f"intrinsics lack {', '.join(missing)}")
        unknown = sorted(set(inner) - {*_FLAT_INTRINSICS, "width", "height"})
        if unknown:
            raise FreespaceInputError(f"unknown key(s) {', '.join(map(repr, unknown))} in 'intrinsics'")
        names = {k: f"intrinsics.{k}" for k in (*_FLAT_INTRINSICS, "width", "height")}
        size = _image_size(inner, image_size)
        return _checked_intrinsics(inner, size, names)
    mat = _matrix(data["K"], (3, 3), "K")
    if mat[0, 1] != 0 or mat[1, 0] != 0 or mat[2].tolist() != [0.0, 0.0, 1.0]:
        raise FreespaceInputError(f"'K' must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (zero skew), got {mat.tolist()}")
    if "image_size" not in data and not ("width" in data or "height" in data) and image_size is None:
        raise FreespaceInputError("with 'K' give the image size: 'image_size': [width, height] (pixels)")
    numbers = {"fx": float(mat[0, 0]), "fy": float(mat[1, 1]), "cx": float(mat[0, 2]), "cy": float(mat[1, 2])}
    names = {"fx": "K[0][0] (fx)", "fy": "K[1][1] (fy)", "cx": "K[0][2] (cx)", "cy": "K[1][2] (cy)"}
    return _checked_intrinsics(numbers, _image_size(data, image_size), names)


def _calib_matrix(calib: Mapping[str, np.ndarray], names: tuple[str, ...], shape: tuple[int, int]) -> np.ndarray:
    for name in names:
        if name in calib:
            mat = np.asarray(calib[name], dtype=np.float64)
            if mat.size != shape[0] * shape[1]:
                raise FreespaceInputError(f"{name} must hold {shape[0] * shape[1]} values, got {mat.size}")
            mat = mat.reshape(shape)
            if not np.isfinite(mat).all():
                raise FreespaceInputError(f"{name} holds non-finite values")
            return mat
    raise FreespaceInputError(f"no {' or '.join(names)} among {', '.join(sorted(calib)) or 'no matrices'}")


def kitti_matrices(calib: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``P2`` (3, 4) pixels, and the rigid transform velodyne -> rectified camera: rotation (3, 3), translation (3,) m.

    ``p_rect = R0_rect @ (R_velo @ p_velo + t_velo)``; the rotation is checked orthonormal (to 1e-3, KITTI's
    printed precision) and then made exactly so (nearest rotation, by SVD).

    Args:
        calib: name -> matrix, as :func:`~freespace.io.calib.read_kitti_calib` returns; ``R_rect`` and
            ``Tr_velo_cam`` (KITTI tracking names) are accepted for ``R0_rect`` and ``Tr_velo_to_cam``.

    Raises:
        FreespaceInputError: a matrix missing, of the wrong size, non-finite, or not a rotation.
    """
    p2 = _calib_matrix(calib, ("P2",), (3, 4))
    r0 = _calib_matrix(calib, ("R0_rect", "R_rect"), (3, 3))
    tr = _calib_matrix(calib, ("Tr_velo_to_cam", "Tr_velo_cam"), (3, 4))
    rot = r0 @ tr[:, :3]
    if np.abs(rot @ rot.T - np.eye(3)).max() > 1e-3 or np.linalg.det(rot) < 0:
        raise FreespaceInputError(f"R0_rect @ Tr_velo_to_cam[:, :3] is not a rotation: {rot.round(6).tolist()}")
    u, _, vt = np.linalg.svd(rot)
    return p2, u @ vt, r0 @ tr[:, 3]


__all__ = [
    "BDD_FOCAL_PX_AT_1280",
    "BDD_HEIGHT_M",
    "HOOD_AUTO",
    "JSON_FORMAT",
    "JSON_VERSION",
    "KITTI_CAMERA_HEIGHT_M",
    "KITTI_IMAGE_SIZE",
    "KITTI_VELODYNE_HEIGHT_M",
    "MAX_PITCH_DEG",
    "MAX_ROLL_DEG",
    "MAX_YAW_DEG",
    "PRESETS",
    "CalibrationSource",
    "CameraPreset",
    "RoadCamera",
    "angles_from_rotation",
    "check_hood_rows",
    "check_intrinsics",
    "kitti_matrices",
    "rotation_road_from_camera",
]

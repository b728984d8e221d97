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

Loaders: :meth:`RoadCamera.from_json` (our calibration JSON, below), :meth:`RoadCamera.from_kitti` (a KITTI
calibration text file), :meth:`RoadCamera.bdd_default` (assumed BDD100K dashcam). Every loader validates what it
reads and raises :class:`~freespace.core.errors.FreespaceInputError` naming the file.

Calibration JSON (``format`` ``"freespace.road_camera"``, version 1; what :meth:`RoadCamera.to_json` writes)::

    {
      "format": "freespace.road_camera", "version": 1,           (optional on input)
      "intrinsics": {"fx": 1000.0, "fy": 1000.0, "cx": 639.5, "cy": 359.5, "width": 1280, "height": 720},
      "height_m": 1.5,                                           (camera over the road, metres)
      "pitch_deg": 2.0, "roll_deg": 0.0, "yaw_deg": 0.0          (or pitch_rad, roll_rad, yaw_rad; roll, yaw
    }                                                            optional, default 0)

Instead of ``"intrinsics"`` the file may give ``"K"`` (3x3, zero skew, last row 0 0 1) with ``"image_size"``:
``[width, height]`` (or top-level ``"width"`` and ``"height"``, image pixels). ``"name"``, ``"source"`` and
``"comment"`` are accepted and ignored; any other key is an error (a misspelt ``"roll_dg"`` must not silently
become roll 0).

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
from typing import Any

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.io.calib import read_kitti_calib
from freespace.io.jsonfile import read_json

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

#: Level camera -> road: X = x, Y = z, Z = -y (rows of the matrix).
R_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: KITTI velodyne (x forward, y left, z up) -> road (X right, Y forward, Z up), rotation part.
R_ROAD_FROM_VELO = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

_META_KEYS = frozenset({"format", "version", "name", "source", "comment", "seed"})  # "seed": the simulator writes it
#: Keys of the road simulator's camera calibration (:meth:`RoadCamera.to_simulator_dict`).
_SIM_KEYS = frozenset(
    {"width", "height", "intrinsics", "fx", "fy", "cx", "cy", "camera_height_m", "pitch_deg", "roll_deg", "yaw_deg",
     "world_from_camera", "pixel_convention", "camera_frame", "world_frame", "distortion"}
)  # fmt: skip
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
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FreespaceInputError(f"{what} must be a finite number, got {value!r}", path)
    return float(value)


@dataclass(frozen=True)
class RoadCamera:
    """A pinhole camera over a flat road; frames and angle signs in the module docstring.

    Attributes:
        intrinsics: fx, fy, cx, cy in pixels and the image size (width, height > 0), pixels.
        height_m: height of the optical centre above the road, metres (0 < h <= 100).
        pitch_rad: tilt of the optical axis below the horizontal, radians (> 0 looks down; |pitch| < 45 deg).
        roll_rad: rotation about the optical axis, radians (> 0 lowers the camera's right side; |roll| < 45 deg).
        yaw_rad: heading of the optical axis relative to road Y, radians (> 0 looks right; |yaw| < 90 deg).
    """

    intrinsics: PinholeIntrinsics
    height_m: float
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        k = self.intrinsics
        if not isinstance(k, PinholeIntrinsics):
            raise FreespaceInputError(f"RoadCamera intrinsics must be PinholeIntrinsics, got {type(k).__name__}")
        if k.width <= 0 or k.height <= 0:
            raise FreespaceInputError(
                f"RoadCamera intrinsics need the image size (width, height > 0), got {k.width}x{k.height}"
            )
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
        """The same camera at ``factor`` times the image resolution (pose unchanged)."""
        return replace(self, intrinsics=self.intrinsics.scaled(factor))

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

    @property
    def fx(self) -> float:
        """Focal length along x, pixels."""
        return self.intrinsics.fx

    @property
    def fy(self) -> float:
        """Focal length along y, pixels."""
        return self.intrinsics.fy

    @property
    def cx(self) -> float:
        """Principal point x, pixels."""
        return self.intrinsics.cx

    @property
    def cy(self) -> float:
        """Principal point y, pixels."""
        return self.intrinsics.cy

    @property
    def width(self) -> int:
        """Image width, pixels."""
        return self.intrinsics.width

    @property
    def height(self) -> int:
        """Image height, pixels."""
        return self.intrinsics.height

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
    def from_dict(cls, data: Mapping[str, Any], path: str | os.PathLike[str] | None = None) -> RoadCamera:
        """Build from a calibration JSON object: ours or the road simulator's (module docstring).

        An object without a camera height of its own but with a ``"camera"`` object (a frame's metadata) is read
        from that member. ``path`` only names the source in errors.
        """
        if not isinstance(data, Mapping):
            raise FreespaceInputError(f"road camera calibration must be a JSON object, got {type(data).__name__}", path)
        if "height_m" not in data and "camera_height_m" not in data and isinstance(data.get("camera"), Mapping):
            data = data["camera"]
        try:
            if "camera_height_m" in data:
                return cls._from_simulator_dict(data)
            return cls._from_our_dict(data)
        except FreespaceInputError as exc:
            if path is None or exc.path is not None:
                raise
            raise FreespaceInputError(exc.reason, path) from None

    @classmethod
    def _from_our_dict(cls, data: Mapping[str, Any]) -> RoadCamera:
        accepted = {"intrinsics", "K", "image_size", "width", "height", "height_m"}
        accepted |= {f"{n}_{u}" for n in _ANGLE_NAMES for u in ("deg", "rad")}
        _reject_unknown(data, accepted | _META_KEYS)
        if "format" in data and data["format"] != JSON_FORMAT:
            raise FreespaceInputError(f"format must be {JSON_FORMAT!r}, got {data['format']!r}")
        if "version" in data and data["version"] != JSON_VERSION:
            raise FreespaceInputError(f"version {data['version']!r} is not supported (expected {JSON_VERSION})")
        intrinsics = _intrinsics_from(data)
        if "height_m" not in data:
            raise FreespaceInputError("road camera calibration lacks 'height_m' (camera over the road, metres)")
        angles = {}
        for name in _ANGLE_NAMES:
            deg, rad = f"{name}_deg", f"{name}_rad"
            if deg in data and rad in data:
                raise FreespaceInputError(f"give {deg!r} or {rad!r}, not both")
            if deg in data:
                angles[name] = math.radians(_finite_number(data[deg], deg, None))
            elif rad in data:
                angles[name] = _finite_number(data[rad], rad, None)
            elif name == "pitch":
                raise FreespaceInputError("road camera calibration lacks 'pitch_deg' (or 'pitch_rad')")
            else:
                angles[name] = 0.0
        return cls(intrinsics, data["height_m"], angles["pitch"], angles["roll"], angles["yaw"])

    @classmethod
    def _from_simulator_dict(cls, data: Mapping[str, Any]) -> RoadCamera:
        """:meth:`RoadCamera.to_simulator_dict`'s form (world frame x right, y down, z forward)."""
        _reject_unknown(data, _SIM_KEYS | _META_KEYS)
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy", "pitch_deg") if k not in data]
        if missing:
            raise FreespaceInputError(f"simulator camera calibration lacks {', '.join(missing)}")
        if data.get("distortion", "none") != "none":
            raise FreespaceInputError(f"lens distortion is not modelled, got distortion {data['distortion']!r}")
        intrinsics = PinholeIntrinsics.from_dict({k: data[k] for k in ("fx", "fy", "cx", "cy", "width", "height")})
        camera = cls(
            intrinsics,
            data["camera_height_m"],
            math.radians(_finite_number(data["pitch_deg"], "pitch_deg", None)),
            math.radians(_finite_number(data.get("roll_deg", 0.0), "roll_deg", None)),
            math.radians(_finite_number(data.get("yaw_deg", 0.0), "yaw_deg", None)),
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
    def from_json(cls, path: str | os.PathLike[str]) -> RoadCamera:
        """Read our calibration JSON (module docstring).

        Raises:
            FreespaceInputError: naming the file: missing, not JSON, unknown or missing keys, values out of range.
        """
        return cls.from_dict(read_json(path), path)

    def to_dict(self) -> dict[str, Any]:
        """Our calibration JSON object (angles in degrees)."""
        return {
            "format": JSON_FORMAT,
            "version": JSON_VERSION,
            "intrinsics": self.intrinsics.to_dict(),
            "height_m": self.height_m,
            "pitch_deg": math.degrees(self.pitch_rad),
            "roll_deg": math.degrees(self.roll_rad),
            "yaw_deg": math.degrees(self.yaw_rad),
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
        * height 1.3 m (a phone behind the windscreen of a passenger car), pitch, roll and yaw 0 (the horizon
          near the image centre, as in most frames; the hood shows in the bottom rows of many frames).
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
        return cls(intrinsics=intrinsics, height_m=BDD_HEIGHT_M)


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


def _intrinsics_from(data: Mapping[str, Any]) -> PinholeIntrinsics:
    if ("intrinsics" in data) == ("K" in data):
        raise FreespaceInputError("road camera calibration needs exactly one of 'intrinsics' or 'K'")
    if "intrinsics" in data:
        if any(k in data for k in ("image_size", "width", "height")):
            raise FreespaceInputError("give the image size inside 'intrinsics' (width, height), not beside it")
        k = PinholeIntrinsics.from_dict(data["intrinsics"])
        return k
    mat = _matrix(data["K"], (3, 3), "K")
    if mat[0, 1] != 0 or mat[1, 0] != 0 or mat[2].tolist() != [0.0, 0.0, 1.0]:
        raise FreespaceInputError(f"'K' must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (zero skew), got {mat.tolist()}")
    if "image_size" in data:
        if "width" in data or "height" in data:
            raise FreespaceInputError("give 'image_size' or 'width' and 'height', not both")
        size = data["image_size"]
        if not isinstance(size, list | tuple) or len(size) != 2:
            raise FreespaceInputError(f"'image_size' must be [width, height] in pixels, got {size!r}")
        width, height = size
    elif "width" in data and "height" in data:
        width, height = data["width"], data["height"]
    else:
        raise FreespaceInputError("with 'K' give the image size: 'image_size': [width, height] (pixels)")
    return PinholeIntrinsics(float(mat[0, 0]), float(mat[1, 1]), float(mat[0, 2]), float(mat[1, 2]), width, height)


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
    "JSON_FORMAT",
    "JSON_VERSION",
    "KITTI_CAMERA_HEIGHT_M",
    "KITTI_IMAGE_SIZE",
    "KITTI_VELODYNE_HEIGHT_M",
    "MAX_PITCH_DEG",
    "MAX_ROLL_DEG",
    "MAX_YAW_DEG",
    "RoadCamera",
    "angles_from_rotation",
    "kitti_matrices",
    "rotation_road_from_camera",
]

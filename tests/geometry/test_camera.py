"""RoadCamera: validation, the rotation's conventions, JSON round trips and errors, KITTI and BDD100K loaders."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import (
    KITTI_IMAGE_SIZE,
    RoadCamera,
    angles_from_rotation,
    rotation_road_from_camera,
)
from freespace.geometry.ground import ground_to_pixel

K720 = PinholeIntrinsics(1000.0, 1000.0, 640.0, 360.0, 1280, 720)


def cam(**kw: float) -> RoadCamera:
    return RoadCamera(intrinsics=K720, height_m=kw.pop("height_m", 1.5), **kw)


# ------------------------------------------------------------------------------------------------ construction


def test_defaults_and_properties() -> None:
    c = cam()
    assert (c.pitch_rad, c.roll_rad, c.yaw_rad) == (0.0, 0.0, 0.0)
    assert c.shape == (720, 1280)
    np.testing.assert_array_equal(c.centre, [0.0, 0.0, 1.5])
    np.testing.assert_array_equal(c.K, [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]])
    # Level camera: image x is road X, the optical axis road Y, image down is road -Z.
    np.testing.assert_array_equal(c.rotation, [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    assert c.with_pitch(0.01).pitch_rad == 0.01
    assert c.scaled(0.5).intrinsics.width == 640


def test_rotation_signs() -> None:
    # Pitch > 0: the optical axis (camera z) points down (road Z < 0) and forward.
    axis = rotation_road_from_camera(math.radians(10)) @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(axis, [0.0, math.cos(math.radians(10)), -math.sin(math.radians(10))], atol=1e-15)
    # Roll > 0: the image x axis (right) tilts down.
    right = rotation_road_from_camera(0.0, math.radians(10)) @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(right, [math.cos(math.radians(10)), 0.0, -math.sin(math.radians(10))], atol=1e-15)
    # Yaw > 0: the optical axis turns right (+X).
    axis = rotation_road_from_camera(0.0, 0.0, math.radians(10)) @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(axis, [math.sin(math.radians(10)), math.cos(math.radians(10)), 0.0], atol=1e-15)


@pytest.mark.parametrize("angles", [(0.05, -0.02, 0.3), (-0.3, 0.4, -1.2), (0.0, 0.0, 0.0)])
def test_angles_round_trip(angles: tuple[float, float, float]) -> None:
    r = rotation_road_from_camera(*angles)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(angles_from_rotation(r), angles, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"height_m": 0.0}, "height_m"),
        ({"height_m": -1.0}, "height_m"),
        ({"height_m": float("nan")}, "finite"),
        ({"pitch_rad": math.radians(45)}, "pitch"),
        ({"pitch_rad": 30.0}, "radians expected"),
        ({"roll_rad": -math.radians(50)}, "roll"),
        ({"yaw_rad": math.radians(95)}, "yaw"),
        ({"pitch_rad": "0.1"}, "finite number"),
    ],
)
def test_validation(kwargs: dict, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match=fragment):
        cam(**kwargs)


def test_validation_intrinsics() -> None:
    with pytest.raises(FreespaceInputError, match="image size"):
        RoadCamera(PinholeIntrinsics(1000.0, 1000.0, 640.0, 360.0), 1.5)
    with pytest.raises(FreespaceInputError, match="PinholeIntrinsics"):
        RoadCamera({"fx": 1000.0}, 1.5)  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="fx and fy must be > 0"):
        RoadCamera(PinholeIntrinsics(-1.0, 1000.0, 640.0, 360.0, 1280, 720), 1.5)
    assert cam(pitch_rad=math.radians(44.9)).pitch_rad == pytest.approx(math.radians(44.9))


# ------------------------------------------------------------------------------------------------------ JSON


def test_json_round_trip(tmp_path: Path) -> None:
    c = cam(height_m=1.42, pitch_rad=0.031, roll_rad=-0.012, yaw_rad=0.004)
    path = c.to_json(tmp_path / "sub" / "calib.json")
    data = json.loads(path.read_text())
    assert data["format"] == "freespace.road_camera" and data["pitch_deg"] == pytest.approx(math.degrees(0.031))
    back = RoadCamera.from_json(path)
    assert back.intrinsics == c.intrinsics and back.height_m == c.height_m
    for name in ("pitch_rad", "roll_rad", "yaw_rad"):
        assert getattr(back, name) == pytest.approx(getattr(c, name), rel=1e-14, abs=1e-16)
    assert not list(path.parent.glob(".calib.json.*"))  # atomic write leaves no temporary


def test_json_k_form(tmp_path: Path) -> None:
    path = tmp_path / "k.json"
    path.write_text(
        json.dumps(
            {"K": [[900, 0, 620.5], [0, 910, 350], [0, 0, 1]], "image_size": [1241, 700], "height_m": 1.2,
             "pitch_rad": 0.02, "name": "test rig"}
        )
    )  # fmt: skip
    c = RoadCamera.from_json(path)
    assert c.intrinsics == PinholeIntrinsics(900.0, 910.0, 620.5, 350.0, 1241, 700)
    assert (c.pitch_rad, c.roll_rad, c.yaw_rad, c.height_m) == (0.02, 0.0, 0.0, 1.2)
    path.write_text(json.dumps({"K": np.eye(3).tolist(), "width": 10, "height": 8, "height_m": 1, "pitch_deg": 1}))
    assert RoadCamera.from_json(path).shape == (8, 10)


GOOD = {"intrinsics": {"fx": 1000, "fy": 1000, "cx": 640, "cy": 360, "width": 1280, "height": 720}, "height_m": 1.5,
        "pitch_deg": 1.0}  # fmt: skip


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"height_m": None}, "lacks 'height_m'"),
        ({"pitch_deg": None}, "lacks 'pitch_deg'"),
        ({"roll_dg": 1.0}, "unknown key.*'roll_dg'"),
        ({"pitch_rad": 0.01}, "not both"),
        ({"pitch_deg": 60.0}, "pitch"),
        ({"pitch_deg": "1"}, "pitch_deg must be a finite number"),
        ({"height_m": -1.5}, "height_m"),
        ({"format": "other"}, "format"),
        ({"version": 2}, "version"),
        ({"intrinsics": None, "K": [[1000, 1, 640], [0, 1000, 360], [0, 0, 1]], "image_size": [1280, 720]}, "skew"),
        ({"intrinsics": None, "K": [[1000, 0, 640], [0, 1000, 360]], "image_size": [1280, 720]}, "3x3"),
        ({"intrinsics": None, "K": np.eye(3).tolist()}, "image size"),
        ({"K": np.eye(3).tolist()}, "exactly one"),
        ({"intrinsics": {"fx": 1000, "fy": 1000, "cx": 640, "cy": 360}}, "image size"),
        ({"intrinsics": {"fx": 1000, "cx": 640, "cy": 360, "width": 1280, "height": 720}}, "lack fy"),
    ],
)
def test_json_errors_name_the_file(tmp_path: Path, change: dict, fragment: str) -> None:
    data = {**GOOD, **change}
    data = {k: v for k, v in data.items() if v is not None}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FreespaceInputError, match=fragment) as info:
        RoadCamera.from_json(path)
    assert info.value.path == str(path)


def test_json_file_errors(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match="no such file"):
        RoadCamera.from_json(tmp_path / "missing.json")
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(FreespaceInputError, match="not valid JSON"):
        RoadCamera.from_json(tmp_path / "x.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(FreespaceInputError, match="JSON object"):
        RoadCamera.from_json(tmp_path / "list.json")


# ----------------------------------------------------------------------------------------------------- KITTI


def _fmt(name: str, m: np.ndarray) -> str:
    return f"{name}: " + " ".join(f"{v:.12e}" for v in np.asarray(m).ravel())


def _kitti_file(path: Path, pitch: float, roll: float, r0: np.ndarray, centre_velo: np.ndarray) -> Path:
    """A calibration whose camera 2 has the given pitch and roll over a level velodyne, built with plain trig."""
    # Level camera from velodyne: x_l = -y_v, y_l = -z_v, z_l = x_v.
    level = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    # Pitch down by p: y_c = y_l cos p - z_l sin p, z_c = y_l sin p + z_l cos p.
    pitched = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    # Roll (right side down) by r: x_c = x cos r + y sin r, y_c = -x sin r + y cos r.
    rolled = np.array([[cr, sr, 0.0], [-sr, cr, 0.0], [0.0, 0.0, 1.0]])
    rect_from_velo = rolled @ pitched @ level
    tr = np.zeros((3, 4))
    tr[:, :3] = r0.T @ rect_from_velo  # R0_rect @ Tr gives rect_from_velo back
    tr[:, 3] = r0.T @ (-rect_from_velo @ centre_velo)
    # Camera 2 sits 0.06 m left of the rectified origin: P2 = K [I | (0.06, 0, 0)].
    p2 = np.array([[721.5, 0.0, 609.5, 721.5 * 0.06], [0.0, 721.5, 172.5, 0.0], [0.0, 0.0, 1.0, 0.0]])
    lines = [_fmt("P0", p2), _fmt("P1", p2), _fmt("P2", p2), _fmt("P3", p2), _fmt("R0_rect", r0),
             _fmt("Tr_velo_to_cam", tr), _fmt("Tr_imu_to_velo", tr)]  # fmt: skip
    path.write_text("\n".join(lines) + "\n")
    return path


def _rot_x(a: float) -> np.ndarray:
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def test_from_kitti_level(tmp_path: Path) -> None:
    # The rectified origin 0.27 m ahead of the velodyne and 0.08 m below it; camera 2 0.06 m to its left.
    centre = np.array([0.27, 0.0, -0.08])
    path = _kitti_file(tmp_path / "000000.txt", 0.0, 0.0, np.eye(3), centre)
    c = RoadCamera.from_kitti(path)
    assert c.intrinsics == PinholeIntrinsics(721.5, 721.5, 609.5, 172.5, *KITTI_IMAGE_SIZE)
    assert c.height_m == pytest.approx(1.73 - 0.08, abs=1e-9)  # 1.65 m: KITTI's nominal camera height
    assert (c.pitch_rad, c.roll_rad, c.yaw_rad) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_from_kitti_pitch_roll_r0(tmp_path: Path) -> None:
    pitch, roll = math.radians(2.0), math.radians(-0.7)
    r0 = _rot_x(math.radians(0.4))  # a non-trivial rectification must be applied, not skipped
    path = _kitti_file(tmp_path / "c.txt", pitch, roll, r0, np.array([0.27, 0.0, -0.10]))
    c = RoadCamera.from_kitti(path, image_size=(1224, 370))
    assert c.pitch_rad == pytest.approx(pitch, abs=1e-9)
    assert c.roll_rad == pytest.approx(roll, abs=1e-9)
    assert c.yaw_rad == pytest.approx(0.0, abs=1e-9)
    # The rectified x axis has road Z component -cos(pitch) sin(roll) (roll > 0 lowers the right side); camera 2
    # is at x_rect = -0.06 m.
    assert c.height_m == pytest.approx(1.73 - 0.10 + 0.06 * math.cos(pitch) * math.sin(roll), abs=1e-9)
    assert c.shape == (370, 1224)
    assert RoadCamera.from_kitti(path, height_m=1.65).height_m == 1.65


def test_from_kitti_realistic_values(tmp_path: Path) -> None:
    # A KITTI object-benchmark style calibration with real-world magnitudes.
    path = tmp_path / "real.txt"
    path.write_text(
        "P2: 7.070493e+02 0.0 6.040814e+02 4.575831e+01 0.0 7.070493e+02 1.805066e+02 -3.454157e-01 0.0 0.0 1.0 "
        "4.981016e-03\n"
        "R0_rect: 9.999128e-01 1.009263e-02 -8.511932e-03 -1.012729e-02 9.999406e-01 -4.037671e-03 8.470675e-03 "
        "4.123522e-03 9.999556e-01\n"
        "Tr_velo_to_cam: 6.927964e-03 -9.999722e-01 -2.757829e-03 -2.457729e-02 -1.162982e-03 2.749836e-03 "
        "-9.999955e-01 -6.127237e-02 9.999753e-01 6.931141e-03 -1.143899e-03 -3.321029e-01\n"
    )
    c = RoadCamera.from_kitti(path)
    assert 1.6 < c.height_m < 1.7
    assert abs(math.degrees(c.pitch_rad)) < 1.0 and abs(math.degrees(c.roll_rad)) < 1.0
    assert c.intrinsics.fx == pytest.approx(707.0493)


def test_from_kitti_errors(tmp_path: Path) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("P2: 1 0 0 0 0 1 0 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(FreespaceInputError, match="Tr_velo_to_cam") as info:
        RoadCamera.from_kitti(path)
    assert info.value.path == str(path)
    path.write_text(
        "P2: 1 0 0 0 0 1 0 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: 2 0 0 0 0 1 0 0 0 0 1 0\n"
    )
    with pytest.raises(FreespaceInputError, match="not a rotation"):
        RoadCamera.from_kitti(path)
    path.write_text(
        "P2: 721 0 609 0 0 721 172 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: 1 0 0 0 0 1 0 0 0 0 1 0\n"
    )
    with pytest.raises(FreespaceInputError, match="pitch"):  # velodyne axes taken as the camera's: 90 deg off
        RoadCamera.from_kitti(path)
    with pytest.raises(FreespaceInputError, match="no such file"):
        RoadCamera.from_kitti(tmp_path / "missing.txt")


# ------------------------------------------------------------------------------------------------------- BDD


def test_bdd_default() -> None:
    c = RoadCamera.bdd_default()
    assert c.intrinsics == PinholeIntrinsics(1000.0, 1000.0, 639.5, 359.5, 1280, 720)
    assert c.height_m == 1.3 and c.pitch_rad == pytest.approx(math.radians(4.0))
    small = RoadCamera.bdd_default(640, 360)
    assert small.intrinsics.fx == 500.0 and small.intrinsics.cx == 319.5
    with pytest.raises(FreespaceInputError, match="positive"):
        RoadCamera.bdd_default(0, 720)


# --------------------------------------------------------------------------------------- road simulator form

SIM = {
    "width": 640, "height": 360, "intrinsics": [[500.0, 0.0, 319.5], [0.0, 500.0, 179.5], [0.0, 0.0, 1.0]],
    "fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 179.5, "camera_height_m": 1.4, "pitch_deg": 2.0, "roll_deg": -1.0,
    "pixel_convention": "pixel centres at integer (u, v)", "camera_frame": "x right, y down, z forward",
    "world_frame": "x right, y down, z forward", "distortion": "none",
}  # fmt: skip


def test_simulator_form(tmp_path: Path) -> None:
    path = tmp_path / "sim.json"
    path.write_text(json.dumps(SIM))
    c = RoadCamera.from_json(path)
    assert c.intrinsics == PinholeIntrinsics(500.0, 500.0, 319.5, 179.5, 640, 360)
    assert (c.height_m, c.pitch_rad, c.roll_rad) == pytest.approx((1.4, math.radians(2.0), math.radians(-1.0)))
    # Nested in a frame's metadata.
    path.write_text(json.dumps({"name": "frame_0001", "camera": SIM, "attributes": {}}))
    assert RoadCamera.from_json(path) == c
    for change, fragment in [
        ({"fx": 510.0}, "disagrees with fx"),
        ({"distortion": "radtan"}, "distortion"),
        ({"pitch": 1.0}, "unknown key"),
        ({"world_from_camera": np.eye(4).tolist()}, "world_from_camera disagrees"),
    ]:
        path.write_text(json.dumps({**SIM, **change}))
        with pytest.raises(FreespaceInputError, match=fragment) as info:
            RoadCamera.from_json(path)
        assert info.value.path == str(path)


def test_simulator_camera_agrees() -> None:
    intrinsics = PinholeIntrinsics(500.0, 505.0, 319.5, 181.0, 640, 360)
    sim = RoadCamera(intrinsics, 1.35, math.radians(3.0), math.radians(1.5))
    c = RoadCamera.from_dict(json.loads(json.dumps(sim.to_simulator_dict())))  # world_from_camera checked on the way
    assert c == sim or np.allclose(c.rotation, sim.rotation, atol=1e-12)
    # Ground points: the simulator's world (x right, y down, z forward; ground y = 0) is our (X, -Z, Y).
    pts = np.array([[0.0, 0.0, 10.0], [2.5, 0.0, 7.0], [-4.0, 0.0, 33.0]])
    u_sim, v_sim, _ = sim.project_world(pts)
    u, v = ground_to_pixel(c, pts[:, 0], pts[:, 2])
    np.testing.assert_allclose(u, u_sim, atol=1e-9)
    np.testing.assert_allclose(v, v_sim, atol=1e-9)


def test_reads_the_calibration_files_the_road_data_set_writes(tmp_path):
    import dataclasses

    from freespace.synth.road_dataset import DATASET_CONFIG, generate_road_dataset

    generate_road_dataset(
        tmp_path, 2, 1, config=dataclasses.replace(DATASET_CONFIG, width=64, height=48), progress=False
    )
    for path in sorted(tmp_path.glob("calib/*/*.json")):
        camera = RoadCamera.from_json(path)
        assert camera.shape == (48, 64) and 0.5 < camera.height_m < 3.0

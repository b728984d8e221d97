"""Calibration made easy: the flat fx/fy/cx/cy form, numbers refused with the file and the field, hood rows,
presets fitted to an image, and CalibrationSource (what ``--calib`` takes)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.geometry.camera import (
    HOOD_AUTO,
    PRESETS,
    SIM_HEIGHT_M,
    SIM_HFOV_DEG,
    SIM_PITCH_DEG,
    CalibrationSource,
    RoadCamera,
    check_hood_rows,
    check_intrinsics,
)

ROOT = Path(__file__).resolve().parents[2]
FLAT = {"fx": 1000.0, "fy": 1000.0, "cx": 639.5, "cy": 359.5, "width": 1280, "height": 720, "height_m": 1.3,
        "pitch_deg": 1.0}  # fmt: skip


def write(tmp_path: Path, data: object, name: str = "calib.json", raw: str | None = None) -> Path:
    path = tmp_path / name
    path.write_text(raw if raw is not None else json.dumps(data))
    return path


# ------------------------------------------------------------------------------------------------ the flat form


def test_the_flat_form_is_read(tmp_path):
    c = RoadCamera.from_json(write(tmp_path, {**FLAT, "hood_rows": 120, "roll_deg": -0.5, "comment": "dash cam"}))
    assert c.intrinsics == PinholeIntrinsics(1000.0, 1000.0, 639.5, 359.5, 1280, 720)
    assert (c.height_m, c.pitch_rad, c.roll_rad, c.yaw_rad) == pytest.approx(
        (1.3, math.radians(1), -math.radians(0.5), 0)
    )
    assert c.hood_rows == 120
    # image_size instead of width and height; an integral float is a whole number of pixels
    alt = {k: v for k, v in FLAT.items() if k not in ("width", "height")}
    assert RoadCamera.from_json(write(tmp_path, {**alt, "image_size": [1280.0, 720]})).shape == (720, 1280)


def test_without_an_image_size_the_callers_is_taken(tmp_path):
    alt = {k: v for k, v in FLAT.items() if k not in ("width", "height")}
    path = write(tmp_path, alt)
    with pytest.raises(FreespaceInputError, match="give the image size") as info:
        RoadCamera.from_json(path)
    assert info.value.path == str(path)
    assert RoadCamera.from_json(path, image_size=(1280, 720)).shape == (720, 1280)


def test_to_json_writes_the_flat_form_and_reads_back(tmp_path):
    c = RoadCamera(PinholeIntrinsics(900.0, 905.0, 630.0, 350.0, 1280, 720), 1.45, 0.02, -0.01, 0.005, hood_rows=96)
    path = c.to_json(tmp_path / "c.json")
    data = json.loads(path.read_text())
    assert {"fx", "fy", "cx", "cy", "width", "height", "height_m", "pitch_deg", "hood_rows"} <= set(data)
    assert "intrinsics" not in data and data["hood_rows"] == 96
    back = RoadCamera.from_json(path)
    assert back.intrinsics == c.intrinsics and back.hood_rows == 96
    assert (back.pitch_rad, back.roll_rad, back.yaw_rad) == pytest.approx((0.02, -0.01, 0.005), abs=1e-15)
    auto = c.with_hood_rows(HOOD_AUTO).to_json(tmp_path / "auto.json")
    assert RoadCamera.from_json(auto).hood_rows == "auto"


def test_forms_may_not_be_mixed(tmp_path):
    with pytest.raises(FreespaceInputError, match=r"exactly one of.*got fx/fy/cx/cy and K"):
        RoadCamera.from_json(write(tmp_path, {**FLAT, "K": [[1000, 0, 639.5], [0, 1000, 359.5], [0, 0, 1]]}))
    with pytest.raises(FreespaceInputError, match="lacks 'cy'"):
        RoadCamera.from_json(write(tmp_path, {k: v for k, v in FLAT.items() if k != "cy"}))


# ------------------------------------------------------------------------------------- numbers that are refused


@pytest.mark.parametrize(
    ("change", "field", "fragment"),
    [
        ({"fx": "NaN"}, "fx", "finite number, got nan"),  # JSON's NaN literal
        ({"fy": "Infinity"}, "fy", "finite number, got inf"),
        ({"cx": 1e6}, "cx", r"must be in \[-640.5, 1919.5\] pixels"),
        ({"cy": -1e6}, "cy", "must be in"),
        ({"fx": -1000.0}, "fx", "must be > 0"),
        ({"fx": 0.8, "fy": 0.8}, "fx", "field of view"),  # a normalised K
        ({"fy": 3000.0}, "fy / fx", "square"),
        ({"height_m": "10**400"}, "height_m", "an integer of about 401 digits"),  # int too big for a float
        ({"height_m": 0}, "height_m", r"in \(0, 100\] metres"),
        ({"height_m": 1500}, "height_m", "metres, got 1500"),
        ({"pitch_deg": 95}, "pitch_deg", r"in \(-45, 45\) degrees, got 95"),
        ({"pitch_deg": None, "pitch_rad": 1.6}, "pitch_rad", "radians expected"),
        ({"roll_deg": "1e999"}, "roll_deg", "finite number, got inf"),
        ({"yaw_deg": True}, "yaw_deg", "finite number, got True"),
        ({"width": 0}, "width", r"in \[1, 100000\] pixels, got 0"),
        ({"width": 1280.5}, "width", "whole number"),
        ({"hood_rows": -1}, "hood_rows", "0..360"),
        ({"hood_rows": 500}, "hood_rows", "half of the image's 720"),
        ({"hood_rows": "yes"}, "hood_rows", '"auto" or an integer'),
    ],
)
def test_absurd_numbers_are_refused_naming_the_file_and_the_field(tmp_path, change, field, fragment):
    data = {k: v for k, v in {**FLAT, **change}.items() if v is not None}
    text = json.dumps(data)
    for literal in ("NaN", "Infinity", "10**400", "1e999"):  # JSON text json.dumps cannot write
        text = text.replace(f'"{literal}"', str(10**400) if literal == "10**400" else literal)
    path = write(tmp_path, None, raw=text)
    with pytest.raises(FreespaceInputError, match=fragment) as info:
        RoadCamera.from_json(path)
    message = str(info.value)
    assert info.value.path == str(path) and message.startswith(f"{path}: {field}")
    assert "\n" not in message and len(message) < 300


def test_the_simulator_form_is_checked_the_same_way(tmp_path):
    sim = RoadCamera.preset("sim").with_hood_rows(40).to_simulator_dict()
    assert RoadCamera.from_dict(sim).hood_rows == 40
    text = json.dumps({**sim, "camera_height_m": 1}).replace('"camera_height_m": 1', f'"camera_height_m": {10**400}')
    with pytest.raises(FreespaceInputError, match="camera_height_m must be a finite number") as info:
        RoadCamera.from_json(write(tmp_path, None, raw=text))
    assert info.value.path is not None
    with pytest.raises(FreespaceInputError, match=r"^cx must be in"):
        RoadCamera.from_dict({**sim, "cx": 1e6})  # refused before the redundant matrix is compared


def test_kitti_p2_is_checked_naming_p2(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text("P2: 721 0 1e6 0 0 721 172 0 0 0 1 0\nR0_rect: 1 0 0 0 1 0 0 0 1\n"
                    "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\n")  # fmt: skip
    with pytest.raises(FreespaceInputError, match=r"P2\[0\]\[2\] \(cx\) must be in") as info:
        RoadCamera.from_kitti(path)
    assert info.value.path == str(path)


def test_check_intrinsics_and_hood_rows_directly():
    check_intrinsics(PinholeIntrinsics(1000.0, 1000.0, 639.5, 359.5, 1280, 720))
    with pytest.raises(FreespaceInputError, match=r"^K fx = 40000 pixels gives a 1.83 degree field of view over 1280"):
        check_intrinsics(PinholeIntrinsics(40000.0, 40000.0, 639.5, 359.5, 1280, 720), {"fx": "K fx"})
    with pytest.raises(FreespaceInputError, match="RoadCamera intrinsics cx"):
        RoadCamera(PinholeIntrinsics(1000.0, 1000.0, 1e6, 359.5, 1280, 720), 1.5)
    assert check_hood_rows(0, 720) == 0 and check_hood_rows(360, 720) == 360 and check_hood_rows(12.0, 720) == 12
    assert check_hood_rows("auto", 720) == "auto"
    for bad in (361, -1, 1.5, "AUTO", None, False):
        with pytest.raises(FreespaceInputError, match="hood_rows"):
            check_hood_rows(bad, 720)


# ------------------------------------------------------------------------------------------------------ hood


def test_hood_rows_scale_with_the_image_rounding_up():
    c = RoadCamera.bdd_default().with_hood_rows(121)
    assert c.scaled(0.5).hood_rows == 61 and c.for_image_size((360, 640)).hood_rows == 61
    assert c.for_image_size((1440, 2560)).hood_rows == 242
    assert c.with_hood_rows("auto").scaled(0.5).hood_rows == "auto"


# --------------------------------------------------------------------------------------------------- presets


def test_presets():
    assert set(PRESETS) == {"bdd100k", "kitti", "sim"}
    bdd = RoadCamera.preset("bdd100k")
    assert bdd.shape == (720, 1280) and bdd.fx == 1000.0 and bdd.height_m == 1.3 and bdd.hood_rows == "auto"
    kitti = RoadCamera.preset("kitti")
    assert kitti.shape == (375, 1242) and kitti.fx == pytest.approx(721.5377) and kitti.hood_rows == 0
    for name, preset in PRESETS.items():
        assert preset.name == name and preset.summary and preset.camera == RoadCamera.preset(name)
    with pytest.raises(FreespaceInputError, match="no camera preset 'bdd'; presets: bdd100k, kitti, sim"):
        RoadCamera.preset("bdd")


def test_the_sim_preset_is_the_middle_of_the_simulators_ranges():
    from freespace.synth.road_scene import RoadConfig

    config = RoadConfig()
    sim = RoadCamera.preset("sim")
    assert sim.shape == (config.height, config.width)
    assert SIM_HFOV_DEG == sum(config.hfov_deg) / 2 and SIM_HEIGHT_M == pytest.approx(sum(config.camera_height_m) / 2)
    assert SIM_PITCH_DEG == pytest.approx(sum(config.pitch_deg) / 2)
    assert math.degrees(2 * math.atan(sim.width / 2 / sim.fx)) == pytest.approx(SIM_HFOV_DEG)
    assert sim.pitch_rad == pytest.approx(math.radians(SIM_PITCH_DEG)) and sim.hood_rows == "auto"


def test_presets_are_fitted_to_the_image():
    half = RoadCamera.preset("bdd100k", (360, 640))
    assert half.fx == 500.0 and (half.cx, half.cy) == (319.5, 179.5) and half.hood_rows == "auto"
    assert half == RoadCamera.bdd_default(640, 360).with_hood_rows("auto")
    # KITTI's drives crop their images a few pixels differently: same camera, fitted
    crop = RoadCamera.preset("kitti", (370, 1224))
    assert crop.shape == (370, 1224) and crop.fx == pytest.approx(721.5377 * 1224 / 1242)
    assert (crop.cx + 0.5) / 1224 == pytest.approx((609.5593 + 0.5) / 1242)
    assert (crop.cy + 0.5) / 370 == pytest.approx((172.854 + 0.5) / 375)
    with pytest.raises(FreespaceInputError, match="camera preset 'kitti': the image is 1280 x 720"):
        RoadCamera.preset("kitti", (720, 1280))


# ----------------------------------------------------------------------------------------- CalibrationSource


def test_source_of_a_preset_notes_the_fit_once():
    source = CalibrationSource("bdd100k")
    assert source.kind == "preset" and source.path is None and source.hood_auto
    camera, note = source.fit((720, 1280))
    assert camera == RoadCamera.preset("bdd100k") and note is None
    camera, note = source.fit((360, 640))
    assert camera.fx == 500.0
    assert note == "camera preset 'bdd100k' is for 1280 x 720 images: fitted to 640 x 360 (focal x 0.5)"
    assert source.fit((360, 640)) == (camera, None)  # said once


def test_source_of_files(tmp_path, monkeypatch):
    path = write(tmp_path, FLAT)
    source = CalibrationSource(path)
    assert source.kind == "json" and source.label == str(path) and not source.hood_auto
    camera, note = source.fit((360, 640))
    assert camera.fx == 500.0 and note == f"{path} is for 1280 x 720 images: scaled to 640 x 360"
    with pytest.raises(FreespaceInputError, match="another aspect ratio") as info:
        source.fit((480, 640))
    assert info.value.path == str(path)
    # no image size in the file: each image's own, no note
    sizeless = CalibrationSource(write(tmp_path, {k: v for k, v in FLAT.items() if k not in ("width", "height")}))
    assert sizeless.camera is None
    assert sizeless.fit((480, 640))[0].shape == (480, 640) and sizeless.fit((480, 640))[1] is None
    # a file named like a preset is the file
    monkeypatch.chdir(tmp_path)
    write(tmp_path, {**FLAT, "height_m": 2.0}, name="kitti")
    assert CalibrationSource("kitti").kind == "json" and CalibrationSource("kitti").camera.height_m == 2.0
    with pytest.raises(FreespaceInputError, match=r"no such file, nor a camera preset .presets: bdd100k, kitti, sim"):
        CalibrationSource("bdd")
    with pytest.raises(FreespaceInputError, match="no such file"):
        CalibrationSource("missing.json")


def test_example_calibrations_read():
    examples = sorted((ROOT / "examples" / "calib").glob("*.json"))
    assert len(examples) >= 2
    for path in examples:
        source = CalibrationSource(path)
        camera = source.for_size((720, 1280))
        assert camera.shape == (720, 1280) and 0.5 < camera.height_m < 3.0

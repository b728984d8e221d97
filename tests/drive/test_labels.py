"""The class merge table: built-in schemes, merges worked by hand, JSON round trip and validation errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.drive import labels as drive_labels
from freespace.drive.labels import (
    BDD_2018_COLORS,
    BDD_LATER_COLORS,
    CAMVID_OBSTACLE_IDS,
    DEFAULT_SCHEME,
    IDD_LITE_OBSTACLE_IDS,
    SCHEMES,
    LabelScheme,
    Obstacle,
)

MAGENTA, RED, BLACK = (255, 0, 255), (255, 0, 0), (0, 0, 0)


def test_builtin_schemes() -> None:
    assert set(SCHEMES) == {"default", "binary", "drivable_obstacles"}
    d = SCHEMES["default"]
    assert d.classes == ("background", "ego_lane", "other_lanes", "obstacle")
    assert d.ignore_index == 255 and d.num_classes == 4 and d.obstacle == 3
    assert dict(d.bdd_drivable) == {"background": 0, "direct": 1, "alternative": 2}
    assert SCHEMES["binary"].classes == ("background", "drivable")
    assert dict(SCHEMES["binary"].bdd_drivable) == {"background": 0, "direct": 1, "alternative": 1}
    assert SCHEMES["drivable_obstacles"].classes == ("background", "drivable", "obstacle")
    for s in SCHEMES.values():
        assert s.palette_array.shape == (s.num_classes, 3) and s.palette_array.dtype == np.uint8
        assert all(s.cityscapes[i] == s.ignore_index for i in (0, 1, 2, 3))  # ego vehicle, borders, out of roi
    # Road without a lane split: ignore in the 4-class scheme, drivable where there is one drivable class.
    assert d.cityscapes[7] == 255 and d.kitti["road"] == 255
    assert SCHEMES["binary"].cityscapes[7] == 1 and SCHEMES["drivable_obstacles"].cityscapes[7] == 1
    assert d.is_bdd_obstacle("Car") and d.is_bdd_obstacle("pedestrian") and not d.is_bdd_obstacle("traffic sign")
    assert drive_labels.get_scheme("binary") is SCHEMES["binary"] and drive_labels.get_scheme(d) is d


def test_merge_bdd_by_hand() -> None:
    drivable = np.array([[0, 1, 2], [1, 1, 2]], dtype=np.uint8)
    np.testing.assert_array_equal(drive_labels.merge_bdd(drivable), drivable)  # default: ids coincide
    np.testing.assert_array_equal(drive_labels.merge_bdd(drivable, None, SCHEMES["binary"]), [[0, 1, 1], [1, 1, 1]])
    obstacle = np.array([[True, True, False], [False, False, True]])
    # "drivable": only where the obstacle covers direct or alternative; the background pixel stays background.
    np.testing.assert_array_equal(drive_labels.merge_bdd(drivable, obstacle, policy="drivable"), [[0, 3, 2], [1, 1, 3]])
    # "standing" (default), a 2-D mask being one object: under its lowest pixels (row 1 under (0, 0) and (0, 1);
    # nothing under (1, 2)) 2 of 2 probe pixels are drivable, so the whole mask is an obstacle.
    np.testing.assert_array_equal(drive_labels.merge_bdd(drivable, obstacle), [[3, 3, 2], [1, 1, 3]])
    np.testing.assert_array_equal(drive_labels.merge_bdd(drivable, obstacle, policy="box"), [[3, 3, 2], [1, 1, 3]])
    np.testing.assert_array_equal(drive_labels.merge_bdd(drivable, obstacle, policy="none"), drivable)
    # binary cuts obstacles out to background, drivable_obstacles to its class 2.
    cut = {"policy": "drivable"}
    np.testing.assert_array_equal(
        drive_labels.merge_bdd(drivable, obstacle, SCHEMES["binary"], **cut), [[0, 0, 1], [1, 1, 0]]
    )
    np.testing.assert_array_equal(
        drive_labels.merge_bdd(drivable, obstacle, SCHEMES["drivable_obstacles"], **cut), [[0, 2, 1], [1, 1, 2]]
    )
    assert drive_labels.merge_bdd(drivable).dtype == np.uint8


def test_standing_obstacles_by_hand() -> None:
    """Object by object: what lies under an object decides, nearest first, whole objects or nothing."""
    drivable = np.zeros((10, 12), np.uint8)
    drivable[6:, :8] = 1  # the road: rows 6..9, columns 0..7; columns 8..11 are pavement (background)
    drivable[6:, 6:8] = 2
    masks = np.zeros((5, 10, 12), bool)
    masks[0, 2:6, 1:3] = True  # a car whose wheels touch the road at row 5: rows 6, 7 under it are drivable
    masks[1, 0:2, 1:3] = True  # a car behind it: under it is car 0 (listed first, found nearer, standing)
    masks[2, 3:6, 9:11] = True  # a pedestrian on the pavement: under him is background
    masks[3, 7:10, 4:6] = True  # cut by the bottom edge: the probe looks beside its lowest rows (columns 2, 3, 6, 7)
    masks[4, 1:4, 5:7] = True  # floating over background (a sign): rows 4, 5 under it are background
    # Reach: 1 % of 10 rows, at least 2 rows.
    got = drive_labels.standing_obstacles(drivable, masks)
    np.testing.assert_array_equal(got, masks[0] | masks[1] | masks[3])
    # The order of the list does not matter: the queue stands whichever comes first.
    np.testing.assert_array_equal(drive_labels.standing_obstacles(drivable, masks[::-1]), got)
    # Half of the probe on the road is enough, less is not.
    half = np.zeros((1, 10, 12), bool)
    half[0, 3:6, 6:10] = True  # columns 6, 7 over road, 8, 9 over pavement: 4 of 8 probe pixels drivable
    assert drive_labels.standing_obstacles(drivable, half).sum() == 12
    half[0, 3:6, 10] = True  # now 4 of 10
    assert not drive_labels.standing_obstacles(drivable, half).any()
    # Through merge_bdd: whole objects become class 3, the rest keeps the map's class.
    out = drive_labels.merge_bdd(drivable, masks)
    assert (out[masks[0] | masks[1] | masks[3]] == 3).all() and (out[masks[2]] == 0).all()
    assert not drive_labels.standing_obstacles(drivable, np.zeros((0, 10, 12), bool)).any()
    # rasterize_obstacles(separate=True) gives one mask per object.
    obs = [Obstacle("car", box=(1.0, 2.0, 3.0, 6.0)), Obstacle("car", box=(1.0, 0.0, 3.0, 2.0))]
    sep = drive_labels.rasterize_obstacles((10, 12), obs, separate=True)
    np.testing.assert_array_equal(sep, masks[:2])
    assert drive_labels.rasterize_obstacles((10, 12), [], separate=True).shape == (0, 10, 12)


def test_merge_bdd_rejects() -> None:
    with pytest.raises(FreespaceInputError, match=r"values \[3, 7\] outside"):
        drive_labels.merge_bdd(np.array([[0, 3, 7]], dtype=np.uint8))
    with pytest.raises(FreespaceInputError, match="uint8"):
        drive_labels.merge_bdd(np.zeros((2, 2), dtype=np.int32))
    with pytest.raises(FreespaceInputError, match="must match"):
        drive_labels.merge_bdd(np.zeros((2, 2), np.uint8), np.zeros((2, 3), bool))
    with pytest.raises(FreespaceInputError, match="policy"):
        drive_labels.merge_bdd(np.zeros((2, 2), np.uint8), policy="everywhere")  # type: ignore[arg-type]


def test_bdd_mask_and_colors() -> None:
    # Later masks: 0 direct, 1 alternative, 2 background -> 2018 ids 1, 2, 0.
    np.testing.assert_array_equal(drive_labels.bdd_mask_to_drivable_id(np.array([[0, 1, 2]], np.uint8)), [[1, 2, 0]])
    with pytest.raises(FreespaceInputError, match="outside"):
        drive_labels.bdd_mask_to_drivable_id(np.array([[255]], np.uint8))
    rgb = np.array([[BDD_2018_COLORS[0], BDD_2018_COLORS[1], BDD_2018_COLORS[2]]], np.uint8)
    np.testing.assert_array_equal(drive_labels.bdd_color_to_drivable_id(rgb), [[0, 1, 2]])
    later = np.array([[BDD_LATER_COLORS[2], BDD_LATER_COLORS[1], BDD_LATER_COLORS[0]]], np.uint8)
    np.testing.assert_array_equal(drive_labels.bdd_color_to_drivable_id(later, later=True), [[2, 1, 0]])
    with pytest.raises(FreespaceInputError, match=r"1 pixels have colours outside.*\(0, 255, 0\)"):
        drive_labels.bdd_color_to_drivable_id(np.array([[[0, 255, 0], [0, 0, 0]]], np.uint8))


def test_kitti_by_hand() -> None:
    road = np.array([[MAGENTA, MAGENTA, RED, BLACK]], np.uint8)
    lane = np.array([[MAGENTA, RED, RED, BLACK]], np.uint8)
    d = DEFAULT_SCHEME
    # No lane file: road's lane is unknown -> ignore in the 4-class scheme, drivable in binary.
    np.testing.assert_array_equal(drive_labels.kitti_to_classes(road, None, d), [[255, 255, 0, 255]])
    np.testing.assert_array_equal(drive_labels.kitti_to_classes(road, lane, d), [[1, 2, 0, 255]])
    np.testing.assert_array_equal(drive_labels.kitti_to_classes(road, None, SCHEMES["binary"]), [[1, 1, 0, 255]])
    with pytest.raises(FreespaceInputError, match="KITTI road ground truth"):
        drive_labels.kitti_to_classes(np.array([[[0, 128, 0]]], np.uint8), None, d)


def test_cityscapes_by_hand() -> None:
    ids = np.array([[7, 26, 24, 0, 1, 3, 8, 23, 33]], np.uint8)
    np.testing.assert_array_equal(drive_labels.cityscapes_to_classes(ids), [[255, 3, 3, 255, 255, 255, 0, 0, 3]])
    np.testing.assert_array_equal(
        drive_labels.cityscapes_to_classes(ids, SCHEMES["binary"]), [[1, 0, 0, 255, 255, 255, 0, 0, 0]]
    )
    np.testing.assert_array_equal(
        drive_labels.cityscapes_to_classes(ids, SCHEMES["drivable_obstacles"]), [[1, 2, 2, 255, 255, 255, 0, 0, 2]]
    )
    with pytest.raises(FreespaceInputError, match=r"\[34\] outside 0..33"):
        drive_labels.cityscapes_to_classes(np.array([[34]], np.uint8))


def test_rasterize_obstacles() -> None:
    # Box (1, 0)-(3, 2): pixel centres x in {1.5, 2.5}, y in {0.5, 1.5}.
    mask = drive_labels.rasterize_obstacles((3, 5), [Obstacle("car", box=(1.0, 0.0, 3.0, 2.0))])
    expected = np.zeros((3, 5), bool)
    expected[0:2, 1:3] = True
    np.testing.assert_array_equal(mask, expected)
    # Off-image boxes are clipped; a triangle covers the pixels whose centres it holds.
    assert not drive_labels.rasterize_obstacles((3, 5), [Obstacle("car", box=(10, 10, 20, 20))]).any()
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    poly = drive_labels.rasterize_obstacles((3, 3), [Obstacle("person", polygons=(square,))])
    assert poly[:2, :2].all() and poly.dtype == bool


def test_colorize_and_overlay() -> None:
    classes = np.array([[0, 1], [3, 255]], np.uint8)
    rgb = drive_labels.colorize(classes)
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 1]) == DEFAULT_SCHEME.palette[1] and tuple(rgb[1, 1]) == (128, 128, 128)
    with pytest.raises(FreespaceInputError, match="neither class ids"):
        drive_labels.colorize(np.array([[9]], np.uint8))
    image = np.full((2, 2, 3), 100, np.uint8)
    out = drive_labels.overlay(image, classes, alpha=1.0)
    assert tuple(out[0, 0]) == (100, 100, 100) and tuple(out[1, 1]) == (100, 100, 100)  # background, ignore
    assert tuple(out[0, 1]) == DEFAULT_SCHEME.palette[1]


def test_json_round_trip(tmp_path: Path) -> None:
    for scheme in SCHEMES.values():
        path = tmp_path / f"{scheme.name}.json"
        scheme.save_json(path)
        back = LabelScheme.from_json(path)
        assert back == scheme and hash(back) == hash(scheme)
        assert drive_labels.get_scheme(path) == scheme


def test_from_dict_accepts_names() -> None:
    data = {
        "name": "mine",
        "classes": ["bg", "road", "thing"],
        "obstacle": "thing",
        "bdd_drivable": {"background": "bg", "direct": "road", "alternative": "ignore"},
        "kitti": {"not_road": 0, "road": 1, "ego_lane": 1, "other_road": 1, "invalid": "ignore"},
        "cityscapes": {"7": "road", "26": "thing"},
    }
    s = LabelScheme.from_dict(data)
    assert s.obstacle == 2 and s.bdd_drivable["alternative"] == 255 and s.cityscapes == {7: 1, 26: 2}
    np.testing.assert_array_equal(drive_labels.cityscapes_to_classes(np.array([[7, 26, 11]], np.uint8), s), [[1, 2, 0]])
    assert s.palette_array.shape == (3, 3)


def _base() -> dict:
    return DEFAULT_SCHEME.to_dict()


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        (lambda d: d.update(classes=["a", "b", "a", "c"]), "duplicate class names ['a']"),
        (lambda d: d.update(classes=[]), "at least one class"),
        (lambda d: d["bdd_drivable"].update(direct=7), "bdd_drivable['direct'] is 7, not a class id"),
        (lambda d: d["bdd_drivable"].update(direct="lane"), "unknown class 'lane'"),
        (lambda d: d["bdd_drivable"].pop("alternative"), "missing ['alternative']"),
        (lambda d: d["kitti"].update(sky=0), "unknown ['sky']"),
        (lambda d: d["cityscapes"].update({"40": 0}), "labelId 40 is outside 0..33"),
        (lambda d: d["cityscapes"].update({"road": 0}), "keys must be labelIds"),
        (lambda d: d.update(obstacle=4), "obstacle is 4, not a class id"),
        (lambda d: d.update(background=255), "background is 255"),
        (lambda d: d.update(ignore_index=2), "must stay below ignore_index 2"),
        (lambda d: d.update(ignore_index=300), "ignore_index must be an integer in 1..255"),
        (lambda d: d.update(palette=[[0, 0, 0]]), "palette has 1 colours for 4 classes"),
        (lambda d: d.update(palette=[[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 256]]), "palette[3]"),
        (lambda d: d.update(colour="red"), "unknown keys ['colour']"),
        (lambda d: d.pop("kitti"), "lacks 'kitti'"),
        (lambda d: d.update(classes=["background", "ignore", "x", "y"]), "reserved"),
    ],
)
def test_validation_errors(tmp_path: Path, change, fragment: str) -> None:
    data = _base()
    change(data)
    path = tmp_path / "scheme.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FreespaceInputError) as info:
        LabelScheme.from_json(path)
    assert fragment in str(info.value) and "scheme.json" in str(info.value)


def test_bad_json_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(FreespaceInputError, match=r"bad\.json: not valid JSON"):
        LabelScheme.from_json(bad)
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    with pytest.raises(FreespaceInputError, match="must be a JSON object"):
        LabelScheme.from_json(listed)
    with pytest.raises(FreespaceInputError, match="no such label scheme file"):
        LabelScheme.from_json(tmp_path / "missing.json")
    with pytest.raises(FreespaceInputError, match="unknown label scheme 'fancy'"):
        drive_labels.get_scheme("fancy")


def test_scheme_is_immutable() -> None:
    with pytest.raises(AttributeError):
        DEFAULT_SCHEME.ignore_index = 0  # type: ignore[misc]
    with pytest.raises(TypeError):
        DEFAULT_SCHEME.bdd_drivable["direct"] = 0  # type: ignore[index]


@pytest.mark.shared
def test_real_bdd_maps(shared_data: Path) -> None:
    """The 7 real BDD100K frames: id maps hold 0..2, the colour labels agree, the merge keeps the layout."""
    from PIL import Image

    root = shared_data / "bdd100k" / "drivable_maps"
    id_files = sorted((root / "labels" / "train").glob("*_drivable_id.png"))
    assert len(id_files) == 7
    saw_alternative = False
    for id_file in id_files:
        with Image.open(id_file) as im:
            ids = np.asarray(im)
        assert ids.dtype == np.uint8 and ids.shape == (720, 1280)
        assert set(np.unique(ids).tolist()) <= {0, 1, 2}
        assert (ids == 1).any(), "every sample has an ego lane"
        saw_alternative |= bool((ids == 2).any())
        color_file = root / "color_labels" / "train" / id_file.name.replace("_drivable_id", "_drivable_color")
        with Image.open(color_file) as im:
            colour = np.asarray(im.convert("RGB"))
        np.testing.assert_array_equal(drive_labels.bdd_color_to_drivable_id(colour), ids)
        merged = drive_labels.merge_bdd(ids, None, DEFAULT_SCHEME)
        np.testing.assert_array_equal(merged, ids)
        binary = drive_labels.merge_bdd(ids, None, SCHEMES["binary"])
        np.testing.assert_array_equal(binary, (ids > 0).astype(np.uint8))
        # A box over the bottom rows (the hood and the road ahead): "drivable" cuts only drivable pixels out.
        box = drive_labels.rasterize_obstacles(ids.shape, [Obstacle("car", box=(400, 500, 900, 720))])
        cut = drive_labels.merge_bdd(ids, box, DEFAULT_SCHEME, policy="drivable")
        assert set(np.unique(cut).tolist()) <= {0, 1, 2, 3}
        np.testing.assert_array_equal(cut == 3, box & (ids > 0))
        np.testing.assert_array_equal(cut[~box], ids[~box])
        # "standing": a car whose bottom edge sits on the ego lane's far end is all obstacle; one in the sky is not.
        rows, cols = np.nonzero(ids == 1)
        top = int(rows.min())
        c = int(np.median(cols[rows < top + 10]))
        car = Obstacle("car", box=(c - 30, top - 40, c + 30, top + 2))
        sky = Obstacle("car", box=(c - 30, 0, c + 30, 40))
        masks = drive_labels.rasterize_obstacles(ids.shape, [car, sky], separate=True)
        stood = drive_labels.merge_bdd(ids, masks, DEFAULT_SCHEME)
        np.testing.assert_array_equal(stood == 3, masks[0])
        np.testing.assert_array_equal(stood[~masks[0]], ids[~masks[0]])
    assert saw_alternative


# --- partial ("set-valued") labels, CamVid and IDD ---


def test_partial_ids_of_the_builtin_schemes() -> None:
    d, b, o = SCHEMES["default"], SCHEMES["binary"], SCHEMES["drivable_obstacles"]
    assert dict(d.partial) == {"road_surface": (0, 1, 2), "not_drivable": (0, 3)}
    assert (d.partial_id("road_surface"), d.partial_id("not_drivable"), d.num_labels) == (4, 5, 6)
    assert dict(b.partial) == {"road_surface": (0, 1)} and b.partial_id("road_surface") == 2
    assert dict(o.partial) == {"road_surface": (0, 1), "not_drivable": (0, 2)}
    assert (o.partial_id("road_surface"), o.partial_id("not_drivable")) == (3, 4)
    with pytest.raises(FreespaceInputError, match="no class 'road_surface'"):
        d.class_id("road_surface")  # a partial set is not a class
    with pytest.raises(FreespaceInputError, match="no partial label set 'not_drivable'; partial sets: road_surface"):
        b.partial_id("not_drivable")
    with pytest.raises(FreespaceInputError, match="no partial label set 'ego_lane'"):
        d.partial_id("ego_lane")


def test_allowed_matrix_rows() -> None:
    a = DEFAULT_SCHEME.allowed_matrix()
    assert a.shape == (256, 4) and a.dtype == np.bool_ and not a.flags.writeable
    np.testing.assert_array_equal(a[:4], np.eye(4, dtype=bool))  # classes: one-hot
    np.testing.assert_array_equal(a[4], [True, True, True, False])  # road_surface
    np.testing.assert_array_equal(a[5], [True, False, False, True])  # not_drivable
    assert not a[6:].any()  # unused values and the ignore index 255: no supervision
    b = SCHEMES["binary"].allowed_matrix()
    np.testing.assert_array_equal(b[:3], [[True, False], [False, True], [True, True]])
    assert not b[3:].any()


def test_drivable_target_lut() -> None:
    lut = DEFAULT_SCHEME.drivable_target_lut()
    assert lut.shape == (256,) and lut.dtype == np.uint8 and not lut.flags.writeable
    # background 0, ego 1, other lanes 1, obstacle 0, road_surface 1, not_drivable 0, the rest not counted
    assert lut[:6].tolist() == [0, 1, 1, 0, 1, 0] and set(lut[6:].tolist()) == {255}
    assert SCHEMES["binary"].drivable_target_lut()[:4].tolist() == [0, 1, 1, 255]
    assert SCHEMES["drivable_obstacles"].drivable_target_lut()[:6].tolist() == [0, 1, 0, 1, 0, 255]
    # Other sets: all drivable -> 1, none drivable -> 0, mixed under another name -> not counted.
    data = _base()
    data["partial"] = {"any_lane": ["ego_lane", "other_lanes"], "maybe": ["background", "ego_lane"]}
    s = LabelScheme.from_dict(data)
    assert s.drivable_target_lut()[4:7].tolist() == [1, 255, 255]


def test_camvid_and_idd_merges_by_hand() -> None:
    camvid = np.array([[3, 8, 11], [0, 4, 9]], np.uint8)  # road, car, unlabelled / sky, pavement, pedestrian
    np.testing.assert_array_equal(drive_labels.camvid_to_classes(camvid), [[4, 5, 255], [5, 5, 5]])
    np.testing.assert_array_equal(drive_labels.camvid_to_classes(camvid, SCHEMES["binary"]), [[2, 0, 255], [0, 0, 0]])
    np.testing.assert_array_equal(
        drive_labels.camvid_to_classes(camvid, SCHEMES["drivable_obstacles"]), [[3, 4, 255], [4, 4, 4]]
    )
    idd = np.array([[0, 1, 255], [2, 3, 6]], np.uint8)  # drivable, non-drivable, ignore / living, vehicle, sky
    np.testing.assert_array_equal(drive_labels.idd_to_classes(idd), [[4, 5, 255], [5, 5, 5]])
    np.testing.assert_array_equal(drive_labels.idd_to_classes(idd, SCHEMES["binary"]), [[2, 0, 255], [0, 0, 0]])
    assert (
        drive_labels.camvid_to_classes(camvid).dtype == np.uint8 and drive_labels.idd_to_classes(idd).dtype == np.uint8
    )
    with pytest.raises(FreespaceInputError, match=r"CamVid label map holds values \[12, 255\] outside 0..11"):
        drive_labels.camvid_to_classes(np.array([[12, 255, 3]], np.uint8))
    with pytest.raises(FreespaceInputError, match=r"IDD level-1 label map holds values \[7\] outside 0..6 and 255"):
        drive_labels.idd_to_classes(np.array([[0, 7]], np.uint8))
    with pytest.raises(FreespaceInputError, match="must be an"):
        drive_labels.camvid_to_classes(np.zeros((2, 3), np.int32))
    assert CAMVID_OBSTACLE_IDS == (8, 9, 10) and IDD_LITE_OBSTACLE_IDS == (2, 3)


def test_source_tables_derived_for_json_schemes() -> None:
    """A scheme without camvid / idd tables gets them from its names; the built-ins' are those defaults."""
    for s in SCHEMES.values():
        assert dict(s.camvid) == drive_labels.default_camvid_table(s) and dict(s.idd) == drive_labels.default_idd_table(
            s
        )
        assert "camvid" not in s.to_dict() and "idd" not in s.to_dict()
    data = _base()
    del data["partial"]  # an old four-class scheme: road has no lane, cars are obstacles, the rest background
    old = LabelScheme.from_dict(data)
    assert old.partial == {} and "partial" not in old.to_dict()
    camvid = np.array([[3, 8, 11], [0, 4, 9]], np.uint8)
    np.testing.assert_array_equal(drive_labels.camvid_to_classes(camvid, old), [[255, 3, 255], [0, 0, 3]])
    one_road = {
        "classes": ["bg", "road", "thing"],
        "obstacle": "thing",
        "bdd_drivable": {"background": 0, "direct": 1, "alternative": 1},
        "kitti": {"not_road": 0, "road": 1, "ego_lane": 1, "other_road": 1, "invalid": "ignore"},
    }
    s = LabelScheme.from_dict(one_road)  # one drivable class: CamVid road becomes it
    np.testing.assert_array_equal(drive_labels.camvid_to_classes(camvid, s), [[1, 2, 255], [0, 0, 2]])
    np.testing.assert_array_equal(
        drive_labels.idd_to_classes(np.array([[0, 3, 4, 255]], np.uint8), s), [[1, 2, 0, 255]]
    )
    # An explicit table wins where it speaks, by names (partial sets too) or ids.
    s = LabelScheme.from_dict(
        {**one_road, "partial": {"maybe_road": ["bg", "road"]}, "camvid": {"3": "maybe_road", "4": "ignore"}}
    )
    assert s.camvid[3] == 3 and s.camvid[4] == 255 and s.camvid[8] == 2
    assert s.to_dict()["camvid"] == {str(k): v for k, v in s.camvid.items()}


def test_partial_json_round_trip_and_hash(tmp_path: Path) -> None:
    d = DEFAULT_SCHEME.to_dict()
    assert d["partial"] == {"road_surface": [0, 1, 2], "not_drivable": [0, 3]}
    named = {**d, "partial": {"not_drivable": ["obstacle", "background"], "road_surface": [2, "ego_lane", 0]}}
    swapped = LabelScheme.from_dict(named)  # same sets, the other order: other ids
    assert swapped.partial_id("not_drivable") == 4 and swapped.partial["not_drivable"] == (0, 3)
    assert swapped != DEFAULT_SCHEME
    assert hash(swapped) != hash(DEFAULT_SCHEME)  # the same dict under sort_keys: the order is hashed too
    swapped.save_json(tmp_path / "s.json")
    back = LabelScheme.from_json(tmp_path / "s.json")
    assert back == swapped and back.partial_id("road_surface") == 5
    # Without partial sets the dict is the one of before: no key added.
    plain = {k: v for k, v in d.items() if k != "partial"}
    assert LabelScheme.from_dict(plain).to_dict() == plain


def test_colorize_partial_ids() -> None:
    labels = np.array([[4, 5], [1, 255]], np.uint8)
    rgb = drive_labels.colorize(labels)
    assert tuple(rgb[0, 0]) == DEFAULT_SCHEME.palette[1]  # road_surface: ego lane's colour
    assert tuple(rgb[0, 1]) == DEFAULT_SCHEME.palette[3]  # not_drivable: obstacle's colour
    assert tuple(rgb[1, 1]) == (128, 128, 128)
    data = _base()
    data["partial"] = {"bg_or_bg": [0, 0]}
    with pytest.raises(FreespaceInputError, match="names a class twice"):
        LabelScheme.from_dict(data)
    with pytest.raises(FreespaceInputError, match=r"neither class ids 0..3, partial ids 4..5, nor the ignore"):
        drive_labels.colorize(np.array([[6]], np.uint8))
    out = drive_labels.overlay(np.full((2, 2, 3), 100, np.uint8), labels, alpha=1.0)
    assert tuple(out[0, 0]) == DEFAULT_SCHEME.palette[1] and tuple(out[1, 1]) == (100, 100, 100)
    grey = LabelScheme.from_dict({**_base(), "partial": {"a": [0, 1], "b": [0, 3]}, "background": 1})
    assert grey.partial_palette_array.tolist() == [list(DEFAULT_SCHEME.palette[0]), list(DEFAULT_SCHEME.palette[0])]


@pytest.mark.parametrize(
    ("partial", "fragment"),
    [
        ({"road_surface": [1]}, "at least 2 class ids"),
        ({"road_surface": []}, "at least 2 class ids"),
        ({"road_surface": [0, 7]}, "holds 7, not a class id"),
        ({"road_surface": [0, "ignore"]}, "unknown class 'ignore'"),
        ({"road_surface": [0, "lane"]}, "unknown class 'lane'"),
        ({"road_surface": "0, 1"}, "must be a list"),
        ({"ego_lane": [0, 1]}, "partial set 'ego_lane' has the name of a class"),
        ({"ignore": [0, 1]}, "has the name of the ignore index"),
        ({"": [0, 1]}, "non-empty strings"),
        ([0, 1], "'partial' must be an object"),
    ],
)
def test_bad_partial_sets_refused(tmp_path: Path, partial, fragment: str) -> None:
    data = _base()
    data["partial"] = partial
    path = tmp_path / "scheme.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FreespaceInputError) as info:
        LabelScheme.from_json(path)
    assert fragment in str(info.value) and "scheme.json" in str(info.value)


def test_bad_source_tables_refused() -> None:
    with pytest.raises(FreespaceInputError, match=r"need ids 0\.\.5, which must stay below ignore_index 5"):
        LabelScheme.from_dict({**_base(), "ignore_index": 5})  # 4 classes + 2 sets need ids 0..5
    with pytest.raises(FreespaceInputError, match=r"camvid id 12 is outside 0\.\.11"):
        LabelScheme.from_dict({**_base(), "camvid": {"12": 0}})
    with pytest.raises(FreespaceInputError, match=r"idd id 7 is outside 0\.\.6 or 255"):
        LabelScheme.from_dict({**_base(), "idd": {"7": 0}})
    with pytest.raises(FreespaceInputError, match=r"camvid\[3\] is 6, not a class id \(0..3, a partial id \(4..5\)"):
        LabelScheme.from_dict({**_base(), "camvid": {"3": 6}})
    with pytest.raises(FreespaceInputError, match="keys must be CamVid ids"):
        LabelScheme.from_dict({**_base(), "camvid": {"road": 0}})
    with pytest.raises(FreespaceInputError, match="obstacle: unknown class 'road_surface'"):
        LabelScheme.from_dict({**_base(), "obstacle": "road_surface"})  # background / obstacle: classes only
    with pytest.raises(FreespaceInputError, match="obstacle is 4, not a class id"):
        LabelScheme.from_dict({**_base(), "obstacle": 4})

"""Road data set loaders on tiny files written here: both BDD100K layouts, KITTI road, Cityscapes, CamVid, IDD,
bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.drive import datasets
from freespace.drive.datasets import RoadDataset
from freespace.drive.labels import BDD_LATER_COLORS, SCHEMES
from freespace.io.calib import read_kitti_calib
from freespace.io.images import read_rgb

H, W = 4, 6
MAGENTA, RED, BLACK = (255, 0, 255), (255, 0, 0), (0, 0, 0)

# 2018 drivable ids (0 background, 1 direct, 2 alternative), by hand.
IDS = np.array(
    [
        [0, 0, 0, 0, 0, 0],
        [2, 2, 0, 0, 0, 0],
        [2, 2, 1, 1, 1, 0],
        [2, 2, 1, 1, 1, 1],
    ],
    dtype=np.uint8,
)


def _save(path: Path, array: np.ndarray, **kwargs) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path, **kwargs)
    return path


def _photo(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _rejects(call, path: Path, *fragments: str) -> str:
    """Assert ``call()`` raises FreespaceInputError naming ``path`` and holding each fragment."""
    with pytest.raises(FreespaceInputError) as info:
        call()
    message = str(info.value)
    assert path.name in message, message
    for fragment in fragments:
        assert fragment.lower() in message.lower(), message
    return message


# --- BDD100K, 2018 layout ---


@pytest.fixture
def bdd2018(tmp_path: Path) -> Path:
    root = tmp_path / "bdd100k"
    images = root / "images" / "100k" / "train"
    for i, name in enumerate(("a", "b", "c")):
        _save(images / f"{name}.jpg", _photo(i), quality=95)
    _save(root / "drivable_maps" / "labels" / "train" / "a_drivable_id.png", IDS)
    colours = np.array([BLACK, RED, (0, 0, 255)], np.uint8)[IDS]  # b has only a colour label
    _save(root / "drivable_maps" / "color_labels" / "train" / "b_drivable_color.png", colours)
    frames = [
        {
            "name": "a.jpg",
            "attributes": {"weather": "rainy", "scene": "city street", "timeofday": "night"},
            "labels": [
                # Covers pixel centres x 1.5..3.5, y 1.5..2.5: rows 1-2, columns 1-3.
                {"category": "car", "box2d": {"x1": 1.0, "y1": 1.0, "x2": 4.0, "y2": 3.0}},
                {"category": "traffic sign", "box2d": {"x1": 0, "y1": 0, "x2": 6, "y2": 4}},  # not an obstacle
                {"category": "drivable area", "poly2d": [{"vertices": [[0, 0], [1, 0], [1, 1]], "types": "LLL"}]},
            ],
        },
        {"name": "b.jpg", "attributes": {"weather": "clear", "timeofday": "dawn/dusk", "tags": ["construction"]}},
    ]
    (root / "labels").mkdir()
    (root / "labels" / "bdd100k_labels_images_train.json").write_text(json.dumps(frames))
    return root


def test_bdd2018(bdd2018: Path) -> None:
    data = datasets.load_bdd100k(bdd2018, "train")
    assert isinstance(data, RoadDataset) and len(data) == 2
    assert data.names == ("a", "b") and data.unlabelled == ("c",)
    a, b = data[0], data[1]
    assert a.image.shape == (H, W, 3) and a.image.dtype == np.uint8
    assert a.labels.shape == (H, W) and a.labels.dtype == np.uint8
    expected = IDS.copy()
    box = np.zeros((H, W), bool)
    box[1:3, 1:4] = True
    expected[box] = 3  # the car stands on the road (row 3 under it is drivable): all of it is an obstacle
    np.testing.assert_array_equal(a.labels, expected)
    cut = datasets.load_bdd100k(bdd2018, obstacle_policy="drivable")[0].labels
    np.testing.assert_array_equal(cut, np.where(box & (IDS > 0), 3, IDS))  # only the drivable pixels it covers
    assert a.attributes["timeofday"] == "night" and a.conditions == {"night", "rain"}
    assert a.source == "bdd100k" and a.label_path.name == "a_drivable_id.png"
    np.testing.assert_array_equal(b.labels, IDS)  # read from the colour label, no obstacles
    assert b.conditions == {"glare", "construction"}
    # Policies and schemes.
    whole = datasets.load_bdd100k(bdd2018, obstacle_policy="box")[0].labels
    assert (whole[box] == 3).all()
    np.testing.assert_array_equal(datasets.load_bdd100k(bdd2018, obstacle_policy="none")[0].labels, IDS)
    binary = datasets.load_bdd100k(bdd2018, scheme="binary")[0].labels
    np.testing.assert_array_equal(binary, np.where(box, 0, IDS > 0).astype(np.uint8))
    # Slicing keeps the set lazy and the names.
    assert data[1:].names == ("b",) and len(list(data)) == 2


def test_on_drivable_attribute_decides(bdd2018: Path) -> None:
    """A label that says whether its object stands on the drivable area (``onDrivable``) overrides the map."""
    path = bdd2018 / "labels" / "bdd100k_labels_images_train.json"
    frames = json.loads(path.read_text())
    frames[0]["labels"][0]["attributes"] = {"onDrivable": False}
    path.write_text(json.dumps(frames))
    np.testing.assert_array_equal(
        datasets.load_bdd100k(bdd2018)[0].labels, IDS
    )  # the map alone would make it an obstacle
    frames[0]["labels"][0]["attributes"] = {"onDrivable": "yes"}
    path.write_text(json.dumps(frames))
    with pytest.raises(FreespaceInputError, match="onDrivable") as info:
        datasets.load_bdd100k(bdd2018)[0]
    assert "bdd100k_labels_images_train.json" in str(info.value)


def test_pickles(bdd2018: Path) -> None:
    """DataLoader workers pickle the data set and the samples they return."""
    import pickle

    data = pickle.loads(pickle.dumps(datasets.load_bdd100k(bdd2018, scheme="binary")))
    assert data.scheme == SCHEMES["binary"] and data.names == ("a", "b")
    sample = pickle.loads(pickle.dumps(data[0]))
    np.testing.assert_array_equal(sample.labels, data[0].labels)
    assert sample.conditions == {"night", "rain"}


def test_bdd2018_per_image_json(bdd2018: Path) -> None:
    (bdd2018 / "labels" / "bdd100k_labels_images_train.json").unlink()
    per_image = bdd2018 / "labels" / "100k" / "train"
    per_image.mkdir(parents=True)
    frame = {
        "name": "a",
        "attributes": {"weather": "snowy", "timeofday": "daytime"},
        "frames": [
            {"timestamp": 10000, "objects": [{"category": "person", "box2d": {"x1": 0, "y1": 2, "x2": 2, "y2": 4}}]}
        ],
    }
    (per_image / "a.json").write_text(json.dumps(frame))
    a = datasets.load_bdd100k(bdd2018)[0]
    assert a.conditions == {"snow"}
    np.testing.assert_array_equal(a.labels[2:4, 0:2], [[3, 3], [3, 3]])
    np.testing.assert_array_equal(a.labels[:, 2:], IDS[:, 2:])


# --- BDD100K, later layout ---


def test_bdd_later_layout(tmp_path: Path) -> None:
    root = tmp_path / "bdd100k"
    for i, name in enumerate(("x", "y", "z")):
        _save(root / "images" / "100k" / "val" / f"{name}.jpg", _photo(i))
    later = np.array([2, 0, 1], np.uint8)[IDS]  # 0 direct, 1 alternative, 2 background
    _save(root / "labels" / "drivable" / "masks" / "val" / "x.png", later)
    palette_map = Image.fromarray(later, mode="L").convert("P")
    palette_map.putpalette([c for rgb in (BDD_LATER_COLORS[1], BDD_LATER_COLORS[2], BLACK) for c in rgb])
    (root / "labels" / "drivable" / "colormaps" / "val").mkdir(parents=True)
    palette_map.save(root / "labels" / "drivable" / "colormaps" / "val" / "y.png")
    rgb = np.array(BDD_LATER_COLORS, np.uint8)[IDS]
    _save(root / "labels" / "drivable" / "colormaps" / "val" / "z.png", rgb)
    det = [{"name": "x.jpg", "attributes": {"weather": "foggy"}, "labels": []}]
    (root / "labels" / "det_20").mkdir(parents=True)
    (root / "labels" / "det_20" / "det_val.json").write_text(json.dumps(det))
    data = datasets.load_road_dataset(root, "bdd100k", "val")
    assert data.names == ("x", "y", "z")
    kinds = [r.kind for r in data.refs]
    assert kinds == ["bdd_mask", "bdd_colormap", "bdd_colormap"]
    for sample in data:
        np.testing.assert_array_equal(sample.labels, IDS)
    assert data[0].conditions == {"fog"} and data[1].attributes == {}


# --- KITTI road ---


@pytest.fixture
def kitti(tmp_path: Path) -> Path:
    root = tmp_path / "data_road"
    train = root / "training"
    road = np.array([BLACK, RED, MAGENTA], np.uint8)[np.array([[1, 1, 1, 1, 1, 1]] * 2 + [[0, 2, 2, 2, 2, 0]] * 2)]
    lane = np.array([BLACK, RED, MAGENTA], np.uint8)[np.array([[1, 1, 1, 1, 1, 1]] * 2 + [[0, 1, 2, 2, 1, 0]] * 2)]
    for name in ("um_000000", "uu_000001"):
        _save(train / "image_2" / f"{name}.png", _photo())
        category, number = name.split("_")
        _save(train / "gt_image_2" / f"{category}_road_{number}.png", road)
    _save(train / "gt_image_2" / "um_lane_000000.png", lane)
    (train / "calib").mkdir()
    p2 = " ".join(str(float(v)) for v in range(12))
    (train / "calib" / "um_000000.txt").write_text(
        f"P0: {p2}\nP2: {p2}\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: {p2}\n\n"
    )
    return root


def test_kitti(kitti: Path) -> None:
    data = datasets.load_road_dataset(kitti, "kitti", "train")
    assert data.names == ("um_000000", "uu_000001")
    um, uu = data[0], data[1]
    ign = 255
    np.testing.assert_array_equal(um.labels[:2], 0)
    np.testing.assert_array_equal(um.labels[2:], [[ign, 2, 1, 1, 2, ign]] * 2)  # ego lane 1, other road 2
    np.testing.assert_array_equal(uu.labels[2:], [[ign, ign, ign, ign, ign, ign]] * 2)  # lane unknown: ignore
    assert um.attributes == {"category": "um"} and um.source == "kitti"
    assert um.calib["P2"].shape == (3, 4) and um.calib["R0_rect"].shape == (3, 3)
    assert um.calib["P2"][1, 0] == 4.0 and dict(uu.calib) == {}
    binary = datasets.load_kitti_road(kitti, scheme="binary")[1].labels
    np.testing.assert_array_equal(binary[2:], [[ign, 1, 1, 1, 1, ign]] * 2)
    no_lane = datasets.load_kitti_road(kitti, with_lane=False)[0].labels
    np.testing.assert_array_equal(no_lane, datasets.load_kitti_road(kitti)[1].labels)
    inner = datasets.load_road_dataset(kitti / "training", "kitti", "training")  # the split's folder itself
    assert inner.names == data.names and inner[0].calib["P2"][1, 0] == 4.0


def test_kitti_rejects(kitti: Path) -> None:
    gt = kitti / "training" / "gt_image_2"
    _rejects(lambda: datasets.load_kitti_road(kitti, "testing"), kitti, "no ground truth")
    green = np.zeros((H, W, 3), np.uint8)
    green[0, 0] = (0, 255, 0)
    _save(gt / "um_lane_000000.png", green)
    _rejects(lambda: datasets.load_kitti_road(kitti)[0], gt / "um_lane_000000.png", "colours outside")
    _save(gt / "um_lane_000000.png", np.zeros((H + 1, W, 3), np.uint8))
    _rejects(lambda: datasets.load_kitti_road(kitti)[0], gt / "um_lane_000000.png", "must match")
    calib = kitti / "training" / "calib" / "um_000000.txt"
    calib.write_text("P2 1 2 3\n")
    _rejects(lambda: read_kitti_calib(calib), calib, "line 1", "NAME: numbers")
    calib.write_text("P2: 1 2 x\n")
    _rejects(lambda: read_kitti_calib(calib), calib, "numbers")


# --- Cityscapes ---


def test_cityscapes(tmp_path: Path) -> None:
    root = tmp_path / "cityscapes"
    name = "aachen_000000_000019"
    _save(root / "leftImg8bit" / "train" / "aachen" / f"{name}_leftImg8bit.png", _photo())
    ids = np.full((H, W), 23, np.uint8)  # sky
    ids[2:, :] = 7  # road
    ids[2, 1] = 26  # car
    ids[3, :] = 1  # ego vehicle
    _save(root / "gtFine" / "train" / "aachen" / f"{name}_gtFine_labelIds.png", ids)
    _save(root / "leftImg8bit" / "train" / "aachen" / "aachen_000001_000019_leftImg8bit.png", _photo())
    data = datasets.load_cityscapes(root, "train", "drivable_obstacles")
    assert data.names == (name,) and data.unlabelled == ("aachen_000001_000019",)
    sample = data[0]
    expected = np.zeros((H, W), np.uint8)
    expected[2, :] = 1
    expected[2, 1] = 2
    expected[3, :] = 255
    np.testing.assert_array_equal(sample.labels, expected)
    assert sample.attributes == {"city": "aachen"} and sample.source == "cityscapes"
    ids[0, 0] = 40
    label = _save(root / "gtFine" / "train" / "aachen" / f"{name}_gtFine_labelIds.png", ids)
    _rejects(lambda: datasets.load_cityscapes(root)[0], label, "[40] outside 0..33")


# --- conditions and the dispatcher ---


def test_conditions() -> None:
    assert datasets.conditions({"timeofday": "Night", "weather": "rainy", "scene": "highway"}) == {"night", "rain"}
    assert datasets.conditions({"timeofday": "daytime", "weather": "clear"}) == frozenset()
    assert datasets.conditions({"weather": "snowy", "tags": "unmarked, construction"}) == {
        "snow",
        "unmarked",
        "construction",
    }
    assert datasets.conditions({"weather": "foggy", "unmarked": True, "scene": "tunnel"}) == {
        "fog",
        "unmarked",
        "tunnel",
    }
    assert datasets.conditions({"timeofday": "dawn/dusk"}) == {"glare"}


def test_dispatcher_rejects(tmp_path: Path, bdd2018: Path) -> None:
    with pytest.raises(FreespaceInputError, match="unknown road data set format 'nuscenes'"):
        datasets.load_road_dataset(tmp_path, "nuscenes")
    with pytest.raises(FreespaceInputError, match=r"unknown \['with_lane'\]"):
        datasets.load_road_dataset(bdd2018, "bdd100k", with_lane=True)
    with pytest.raises(FreespaceInputError, match="policy"):
        datasets.load_bdd100k(bdd2018, obstacle_policy="sometimes")  # type: ignore[arg-type]


# --- malformed input: always a FreespaceInputError naming the file ---


def test_missing_folders(tmp_path: Path, bdd2018: Path) -> None:
    _rejects(lambda: datasets.load_bdd100k(tmp_path / "nowhere"), tmp_path / "nowhere", "missing folder")
    _rejects(lambda: datasets.load_bdd100k(bdd2018, "val"), bdd2018 / "images" / "100k" / "val", "missing folder")
    _rejects(lambda: datasets.load_kitti_road(tmp_path), tmp_path / "training" / "image_2", "missing folder")
    _rejects(lambda: datasets.load_cityscapes(tmp_path), tmp_path / "leftImg8bit" / "train", "missing folder")
    import shutil

    shutil.rmtree(bdd2018 / "drivable_maps")
    _rejects(lambda: datasets.load_bdd100k(bdd2018), bdd2018, "no drivable labels")


def test_no_labelled_images(bdd2018: Path) -> None:
    for f in (bdd2018 / "drivable_maps").rglob("*.png"):
        f.unlink()
    _rejects(lambda: datasets.load_bdd100k(bdd2018), bdd2018 / "images" / "100k" / "train", "no labelled", "3 images")


def _id_map(root: Path) -> Path:
    return root / "drivable_maps" / "labels" / "train" / "a_drivable_id.png"


@pytest.mark.parametrize(
    ("label", "fragments"),
    [
        (np.zeros((H + 1, W), np.uint8), ("6x5", "must match")),
        (np.full((H, W), 5, np.uint8), ("values [5] outside",)),
        (np.zeros((H, W), np.uint16) + 1000, ("not 8-bit",)),
        (np.zeros((H, W, 3), np.uint8), ("colour",)),
    ],
    ids=["size", "values", "16-bit", "rgb"],
)
def test_bad_id_map(bdd2018: Path, label: np.ndarray, fragments: tuple[str, ...]) -> None:
    _save(_id_map(bdd2018), label)
    data = datasets.load_bdd100k(bdd2018)
    _rejects(lambda: data[0], _id_map(bdd2018), *fragments)


def test_bad_files(bdd2018: Path) -> None:
    image = bdd2018 / "images" / "100k" / "train" / "a.jpg"
    whole = image.read_bytes()
    image.write_bytes(whole[: len(whole) // 2])
    _rejects(lambda: datasets.load_bdd100k(bdd2018)[0], image, "corrupt or truncated")
    image.write_bytes(b"this is not a jpeg at all")
    _rejects(lambda: read_rgb(image), image, "cannot read image")
    image.write_bytes(b"")
    _rejects(lambda: read_rgb(image), image, "empty")
    _save(image, _photo(), quality=90)
    label = _id_map(bdd2018)
    png = label.read_bytes()
    label.write_bytes(png[: len(png) - 20])
    _rejects(lambda: datasets.load_bdd100k(bdd2018)[0], label, "truncated")
    flipped = bytearray(png)
    flipped[png.index(b"IDAT") + 6] ^= 0xFF  # a bit error in the pixel data
    label.write_bytes(bytes(flipped))
    _rejects(lambda: datasets.load_bdd100k(bdd2018)[0], label, "corrupt")
    _save(label, IDS)
    colour = bdd2018 / "drivable_maps" / "color_labels" / "train" / "b_drivable_color.png"
    _save(colour, np.full((H, W, 3), 7, np.uint8))
    _rejects(lambda: datasets.load_bdd100k(bdd2018)[1], colour, "colours outside")
    _save(colour, np.zeros((H, W), np.uint16) + 9)
    _rejects(lambda: datasets.load_bdd100k(bdd2018)[1], colour, "mode I")
    jpeg_label = _save(bdd2018 / "x.png", _photo(), format="JPEG")
    _rejects(lambda: __import__("freespace.io.images").io.images.read_label_ids(jpeg_label), jpeg_label, "PNG")


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ("[{not json", ("not valid JSON",)),
        ('{"name": "a.jpg"}', ("JSON list of frames",)),
        ('[{"attributes": {}}]', ("frame 0", "string 'name'")),
        ('[{"name": "a.jpg", "labels": [{"category": "car", "box2d": {"x1": "0", "y1": 0, "x2": 1, "y2": 1}}]}]',
         ("box2d x1 must be a finite number",)),
        ('[{"name": "a.jpg", "labels": [{"category": "car", "box2d": {"x1": 0, "y1": 0, "x2": 1}}]}]',
         ("lacks 'y2'",)),
        ('[{"name": "a.jpg", "labels": [{"category": "car", "box2d": {"x1": 5, "y1": 0, "x2": 1, "y2": 1}}]}]',
         ("x2 < x1",)),
        ('[{"name": "a.jpg", "labels": [{"category": "car", "poly2d": [{"vertices": [[0, 0]]}]}]}]',
         ("at least 3",)),
        ('[{"name": "a.jpg", "attributes": [1]}]', ("'attributes' must be an object",)),
        ("", ("empty",)),
    ],
    ids=["syntax", "object", "no-name", "box-type", "box-key", "box-order", "poly", "attributes", "empty"],
)  # fmt: skip
def test_bad_labels_json(bdd2018: Path, text: str, fragments: tuple[str, ...]) -> None:
    path = bdd2018 / "labels" / "bdd100k_labels_images_train.json"
    path.write_text(text)
    _rejects(lambda: datasets.load_bdd100k(bdd2018), path, *fragments)


# --- CamVid (SegNet tutorial layout) ---

# CamVid ids by hand: sky 0, building 1, road 3, pavement 4, car 8, pedestrian 9, unlabelled 11 (UNLABELLED).
UNLABELLED = 11
CAMVID = np.array(
    [
        [0, 0, 0, 1, 1, 1],
        [1, 4, 4, 8, 8, 1],
        [4, 3, 3, 3, 9, 4],
        [3, 3, 3, 3, 3, UNLABELLED],
    ],
    dtype=np.uint8,
)
# default scheme: road -> road_surface 4, unlabelled -> ignore, the rest -> not_drivable 5
CAMVID_DEFAULT = np.where(CAMVID == 3, 4, np.where(CAMVID == 11, 255, 5)).astype(np.uint8)


@pytest.fixture
def camvid(tmp_path: Path) -> Path:
    root = tmp_path / "CamVid"
    for split, names in (("train", ("0001TP_006690", "Seq05VD_f00000")), ("val", ("0016E5_07959",))):
        lines = []
        for i, name in enumerate(names):
            _save(root / split / f"{name}.png", _photo(i))
            _save(root / f"{split}annot" / f"{name}.png", CAMVID)
            lines.append(f"/SegNet/CamVid/{split}/{name}.png /SegNet/CamVid/{split}annot/{name}.png")
        (root / f"{split}.txt").write_text("\n".join(reversed(lines)) + "\n")  # the list decides the order
    return root


def test_camvid(camvid: Path) -> None:
    data = datasets.load_camvid(camvid)
    assert data.names == ("Seq05VD_f00000", "0001TP_006690") and data.source == "camvid"
    assert {r.kind for r in data.refs} == {"camvid"} and data.unlabelled == ()
    sample = data[1]
    assert sample.image.shape == (H, W, 3) and sample.labels.shape == (H, W) and sample.labels.dtype == np.uint8
    np.testing.assert_array_equal(sample.labels, CAMVID_DEFAULT)
    np.testing.assert_array_equal(sample.source_ids, CAMVID)
    assert sample.attributes == {"sequence": "0001TP"} and data[0].attributes == {"sequence": "Seq05VD"}
    assert sample.source == "camvid" and sample.label_path == camvid / "trainannot" / "0001TP_006690.png"
    binary = datasets.load_road_dataset(camvid, "camvid", "val", "binary")
    np.testing.assert_array_equal(binary[0].labels, np.where(CAMVID == 3, 2, np.where(CAMVID == 11, 255, 0)))
    # Without the list file every image of the folder is taken, in name order; one without a map is unlabelled.
    (camvid / "train.txt").unlink()
    _save(camvid / "train" / "0001TP_006720.png", _photo(5))
    plain = datasets.load_camvid(camvid)
    assert plain.names == ("0001TP_006690", "Seq05VD_f00000") and plain.unlabelled == ("0001TP_006720",)


def test_camvid_rejects(camvid: Path) -> None:
    listed = camvid / "train.txt"
    listed.write_text(listed.read_text() + "/SegNet/CamVid/train/0001TP_009999.png /x/trainannot/0001TP_009999.png\n")
    _rejects(lambda: datasets.load_camvid(camvid), listed, "lists 2 files that are missing", "train/0001TP_009999.png")
    listed.write_text("a.png b.png c.png\n")
    _rejects(lambda: datasets.load_camvid(camvid), listed, "line 1", "two paths")
    listed.write_text("")
    _rejects(lambda: datasets.load_camvid(camvid), listed, "no labelled CamVid samples")
    label = _save(camvid / "valannot" / "0016E5_07959.png", np.full((H, W), 12, np.uint8))
    _rejects(lambda: datasets.load_camvid(camvid, "val")[0], label, "values [12] outside 0..11")
    _save(camvid / "valannot" / "0016E5_07959.png", np.zeros((H + 1, W), np.uint8))
    _rejects(lambda: datasets.load_camvid(camvid, "val")[0], label, "must match")
    _rejects(lambda: datasets.load_camvid(camvid, "test"), camvid / "test", "missing folder")
    (camvid / "val").rename(camvid / "valimages")
    _rejects(lambda: datasets.load_camvid(camvid, "val"), camvid / "val", "missing folder")
    (camvid / "trainannot").rename(camvid / "labels")
    _rejects(lambda: datasets.load_camvid(camvid), camvid / "trainannot", "missing folder", "trainannot")


# --- IDD ---

# IDD level-1 ids by hand: 0 drivable, 1 non-drivable, 2 living things, 3 vehicles, 6 sky, 255 ignore (VOID).
VOID = 255
IDD = np.array(
    [
        [6, 6, 6, 6, 6, 6],
        [1, 3, 3, 2, 1, 1],
        [0, 0, 3, 0, 0, 1],
        [0, 0, 0, 0, VOID, VOID],
    ],
    dtype=np.uint8,
)
IDD_DEFAULT = np.where(IDD == 0, 4, np.where(IDD == 255, 255, 5)).astype(np.uint8)


@pytest.fixture
def idd_lite(tmp_path: Path) -> Path:
    lite = tmp_path / "idd-lite" / "idd20k_lite"
    for split, frames in (("train", (("0", "024541"), ("1", "024541"), ("0", "024703"))), ("test", (("3", "1"),))):
        for i, (seq, frame) in enumerate(frames):
            _save(lite / "leftImg8bit" / split / seq / f"{frame}_image.jpg", _photo(i), quality=95)
            if split != "test":
                _save(lite / "gtFine" / split / seq / f"{frame}_label.png", IDD)
    (lite / "leftImg8bit" / "train" / "0" / "notes.txt").write_text("not an image")
    return lite.parent


def test_idd_lite(idd_lite: Path) -> None:
    data = datasets.load_idd(idd_lite)
    # IDD repeats frame ids across sequences: names carry the sequence.
    assert data.names == ("0_024541", "0_024703", "1_024541") and data.source == "idd"
    sample = data[2]
    assert sample.image.shape == (H, W, 3) and sample.attributes == {"sequence": "1"}
    np.testing.assert_array_equal(sample.labels, IDD_DEFAULT)
    np.testing.assert_array_equal(sample.source_ids, IDD)
    assert datasets.load_idd(idd_lite / "idd20k_lite").names == data.names  # the idd20k_lite folder itself
    assert datasets.load_road_dataset(idd_lite, "idd", "train").names == data.names
    obstacles = datasets.load_idd(idd_lite, scheme="drivable_obstacles")[0]
    np.testing.assert_array_equal(obstacles.labels, np.where(IDD == 0, 3, np.where(IDD == 255, 255, 4)))
    # The test split has no labels.
    _rejects(lambda: datasets.load_idd(idd_lite, "test"), idd_lite / "idd20k_lite" / "leftImg8bit" / "test", "1 images")
    _rejects(
        lambda: datasets.load_idd(idd_lite, "val"), idd_lite / "idd20k_lite" / "leftImg8bit" / "val", "missing folder"
    )
    label = _save(
        idd_lite / "idd20k_lite" / "gtFine" / "train" / "0" / "024541_label.png", np.full((H, W), 7, np.uint8)
    )
    _rejects(lambda: datasets.load_idd(idd_lite)[0], label, "values [7] outside 0..6 and 255")
    _save(label, np.zeros((H, W + 1), np.uint8))
    _rejects(lambda: datasets.load_idd(idd_lite)[0], label, "must match")


def test_idd_full_layout(tmp_path: Path) -> None:
    root = tmp_path / "IDD_Segmentation"
    _save(root / "leftImg8bit" / "val" / "119" / "903127_leftImg8bit.png", _photo())
    _save(root / "gtFine" / "val" / "119" / "903127_gtFine_labellevel1Ids.png", IDD)
    _save(root / "gtFine" / "val" / "119" / "903127_gtFine_labellevel3Ids.png", IDD)  # other levels: not read
    _save(root / "leftImg8bit" / "val" / "120" / "000001_leftImg8bit.png", _photo(1))  # no level-1 map
    data = datasets.load_idd(root, "val")
    assert data.names == ("119_903127",) and data.unlabelled == ("120_000001",)
    np.testing.assert_array_equal(data[0].labels, IDD_DEFAULT)


def test_other_formats_have_no_source_ids(camvid: Path, bdd2018: Path) -> None:
    assert datasets.load_bdd100k(bdd2018)[0].source_ids is None
    assert datasets.load_camvid(camvid)[0].source_ids is not None


@pytest.mark.shared
def test_real_bdd100k(shared_data: Path) -> None:
    """The 7 real frames load through the 2018 layout, id maps preferred over colour labels."""
    data = datasets.load_road_dataset(shared_data / "bdd100k", "bdd100k", "train")
    assert len(data) == 7 and data.unlabelled == ()
    assert {r.kind for r in data.refs} == {"bdd_id"}
    for sample in data:
        assert sample.image.shape == (720, 1280, 3) and sample.image.dtype == np.uint8
        assert sample.labels.shape == (720, 1280) and set(np.unique(sample.labels).tolist()) <= {0, 1, 2}
        assert (sample.labels == 1).any()
        assert sample.attributes == {} and sample.conditions == frozenset()  # no labels JSON in the sample
    binary = datasets.load_bdd100k(shared_data / "bdd100k", scheme=SCHEMES["binary"])
    np.testing.assert_array_equal(binary[0].labels, (data[0].labels > 0).astype(np.uint8))

"""Road data set generation: the BDD100K layout, the split, same bytes for any number of workers, and a round trip
through the project's loader that gives back the simulator's own class maps."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.drive.datasets import load_road_dataset
from freespace.synth import RoadConfig, generate_road_dataset, road_frame
from freespace.synth.road_dataset import DEPTH_SCALE, depth_png, frame_name, frame_seed, split_counts

CFG = RoadConfig(width=160, height=90)


def contents(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def four(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four frames, all in train."""
    return generate_road_dataset(tmp_path_factory.mktemp("road") / "set", 4, 7, val_fraction=0.0, config=CFG,
                                 progress=False)  # fmt: skip


def test_split_counts_and_names() -> None:
    assert split_counts(10, 0.1) == {"train": 9, "val": 1}
    assert split_counts(3, 0.1) == {"train": 2, "val": 1}  # at least one val frame
    assert split_counts(1, 0.5) == {"train": 1, "val": 0}
    assert split_counts(10, 0.0) == {"train": 10, "val": 0}
    assert frame_name(123) == "sim-000123"
    seeds = {frame_seed(7, i) for i in range(1000)}
    assert len(seeds) == 1000 and all(0 <= s < 2**53 for s in seeds)


def test_layout_and_card(four: Path) -> None:
    names = [f"sim-{i:06d}" for i in range(4)]
    for n in names:
        assert (four / "images/100k/train" / f"{n}.jpg").is_file()
        ids = np.asarray(Image.open(four / "drivable_maps/labels/train" / f"{n}_drivable_id.png"))
        assert ids.dtype == np.uint8 and ids.shape == (90, 160) and ids.max() <= 2
        color = np.asarray(Image.open(four / "drivable_maps/color_labels/train" / f"{n}_drivable_color.png"))
        np.testing.assert_array_equal(color[ids == 1], np.tile([255, 0, 0], ((ids == 1).sum(), 1)))
        np.testing.assert_array_equal(color[ids == 2], np.tile([0, 0, 255], ((ids == 2).sum(), 1)))
        depth = Image.open(four / "depth/train" / f"{n}_depth.png")
        assert depth.mode == "I;16"
        calib = json.loads((four / "calib/train" / f"{n}.json").read_text())
        assert np.asarray(calib["intrinsics"]).shape == (3, 3) and "world_from_camera" in calib
    labels = json.loads((four / "labels/bdd100k_labels_images_train.json").read_text())
    assert [f["name"] for f in labels] == [f"{n}.jpg" for n in names]
    for frame in labels:
        assert set(frame["attributes"]) == {"weather", "scene", "timeofday", "tags"}
        for lab in frame["labels"]:
            assert "poly2d" in lab and "box2d" not in lab and isinstance(lab["id"], int)
    card = json.loads((four / "card.json").read_text())
    assert card["seed"] == 7 and card["n"] == 4 and card["counts"] == {"train": 4, "val": 0}
    assert card["config"]["width"] == 160 and card["names"]["train"] == names
    on_disk = {k for k in contents(four) if k != "card.json"}
    assert set(card["files"]) == on_disk
    assert not (four / "labels/bdd100k_labels_images_val.json").exists()


def test_depth_png_round_trip(four: Path) -> None:
    f = road_frame(frame_seed(7, 2), CFG)
    stored = np.asarray(Image.open(four / "depth/train/sim-000002_depth.png")).astype(np.float64) / DEPTH_SCALE
    near = (f.depth > 0) & (f.depth < 255)
    np.testing.assert_allclose(stored[near], f.depth[near], atol=0.5 / DEPTH_SCALE + 1e-6)
    assert (stored[f.depth == 0] == 0).all()
    assert (depth_png(np.array([[300.0, 0.0, 1.0]], dtype=np.float32)) == [[0, 0, 256]]).all()


def test_loader_round_trip_gives_the_simulators_class_maps(four: Path) -> None:
    """Loaded and merged by the project's loader (default scheme and obstacle policy), each frame's 4-class map
    equals ``RoadFrame.class_map()`` on every pixel; with the ``box`` policy it equals ``class_map("box")``, so the
    written polygons rasterise to the objects' exact silhouettes."""
    ds = load_road_dataset(four, "bdd100k", "train")
    boxes = load_road_dataset(four, "bdd100k", "train", obstacle_policy="box")
    assert ds.names == tuple(f"sim-{i:06d}" for i in range(4))
    obstacles = 0
    for i in range(4):
        f = road_frame(frame_seed(7, i), CFG)
        sample = ds[i]
        assert sample.image.shape == (90, 160, 3)
        np.testing.assert_array_equal(sample.labels, f.class_map())
        np.testing.assert_array_equal(boxes[i].labels, f.class_map("box"))
        obstacles += int((boxes[i].labels == 3).sum())
        assert sample.attributes["scene"] == f.attributes["scene"]
        assert sample.conditions >= {t for t in f.attributes["tags"] if t != "glare"}
    assert obstacles > 0


def test_same_bytes_for_one_and_two_workers(tmp_path: Path) -> None:
    a = generate_road_dataset(tmp_path / "a", 3, 11, val_fraction=0.34, config=CFG, workers=1, progress=False)
    b = generate_road_dataset(tmp_path / "b", 3, 11, val_fraction=0.34, config=CFG, workers=2, progress=False)
    ca, cb = contents(a), contents(b)
    assert ca == cb
    assert "images/100k/val/sim-000002.jpg" in ca and "labels/bdd100k_labels_images_val.json" in ca
    assert load_road_dataset(a, "bdd100k", "val").names == ("sim-000002",)


def test_amodal_round_trip(tmp_path: Path) -> None:
    cfg = RoadConfig(width=160, height=90, drivable_under_objects=True, p_lead_vehicle=1.0, p_hood=0.0)
    out = generate_road_dataset(tmp_path / "set", 2, 3, val_fraction=0.0, config=cfg, progress=False)
    ds = load_road_dataset(out, "bdd100k", "train", obstacle_policy="drivable")
    standing = load_road_dataset(out, "bdd100k", "train")
    total = 0
    for i in range(2):
        f = road_frame(frame_seed(3, i), cfg)
        np.testing.assert_array_equal(ds[i].labels, f.class_map("drivable"))
        np.testing.assert_array_equal(f.class_map("drivable"), f.class_map("on_road"))
        np.testing.assert_array_equal(standing[i].labels, f.class_map())  # the default policy reads these maps too
        total += int((f.class_map("drivable") == 3).sum())
    assert total > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"n": 0}, "n must"), ({"seed": -1}, "seed"), ({"val_fraction": 1.0}, "val_fraction"),
     ({"workers": 0}, "workers"), ({"config": {}}, "RoadConfig")],
)  # fmt: skip
def test_bad_arguments(tmp_path: Path, kwargs: dict, match: str) -> None:
    args = {"n": 1, "seed": 0, **kwargs}
    n, seed = args.pop("n"), args.pop("seed")
    with pytest.raises(FreespaceInputError, match=match):
        generate_road_dataset(tmp_path / "x", n, seed, progress=False, **args)


def test_out_dir_that_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(FreespaceInputError, match="not a folder"):
        generate_road_dataset(f, 1, 0, config=CFG, progress=False)

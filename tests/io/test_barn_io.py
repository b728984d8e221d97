"""Loading barn data sets: the round trip against frames regenerated from their seeds, and every malformed file
refused with its name."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, depth_to_cgm
from freespace.grid.storage import npz_bytes
from freespace.grid.voxel import voxel_grid
from freespace.io.barn import load_barn_dataset
from freespace.io.depth import depth_to_points
from freespace.synth.barn import barn_frame
from freespace.synth.barn_dataset import generate_barn_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_barn_dataset(tmp_path_factory.mktemp("barn") / "set", 2, 1, test_fraction=0.5, progress=False)


@pytest.fixture
def copy(dataset: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(dataset, tmp_path / "copy"))


def test_round_trip(dataset: Path) -> None:
    data = load_barn_dataset(dataset)
    assert data.classes == ("no_collision", "collision") and data.spec == GridSpec(cell_depth="nearest")
    assert data.card["counts"]["train"] == {"collision": 1, "no_collision": 1}
    for split in (data.train, data.test):
        assert len(split) == 2 and sorted(split.labels.tolist()) == [0, 1]
        assert split.cgm.shape == (2, 2, 100, 150) and split.cgm.dtype == np.float32
        assert split.voxels.shape == (2, 32, 32, 32) and split.voxels.dtype == np.uint8
        assert split.labels.dtype == np.int64
        assert [f["label"] for f in split.frames] == split.labels.tolist()
    # Each stored frame is what its seed gives.
    frame_meta = data.test.frames[0]
    frame = barn_frame(frame_meta["seed"], bool(frame_meta["label"]))
    camera = frame.camera
    cgm = depth_to_cgm(frame.depth, camera.intrinsics, data.spec, camera.depth_scale)
    np.testing.assert_array_equal(data.test.cgm[0], cgm)
    points = depth_to_points(frame.depth.astype(np.float64) * camera.depth_scale, camera.intrinsics)
    np.testing.assert_array_equal(data.test.voxels[0], voxel_grid(points, data.spec, 32).astype(np.uint8))
    assert {k: v for k, v in frame_meta.items() if k not in ("split", "index")} == frame.metadata


def rewrite(folder: Path, name: str, data: bytes) -> None:
    """Replace a data file and update the card's size and hash, so that only the content check can object."""
    (folder / name).write_bytes(data)
    card = json.loads((folder / "card.json").read_text())
    card["files"][name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (folder / "card.json").write_text(json.dumps(card))


def edit_card(folder: Path, **changes: object) -> None:
    card = json.loads((folder / "card.json").read_text())
    card.update(changes)
    (folder / "card.json").write_text(json.dumps(card))


def test_missing_folder_and_card(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match="no such folder"):
        load_barn_dataset(tmp_path / "nowhere")
    with pytest.raises(FreespaceInputError, match=r"card\.json: no such file"):
        load_barn_dataset(tmp_path)


@pytest.mark.parametrize(
    ("damage", "file", "message"),
    [
        (lambda d: (d / "card.json").write_text("{not json"), "card.json", "not valid JSON"),
        (lambda d: edit_card(d, format="something"), "card.json", "format"),
        (lambda d: edit_card(d, version=2), "card.json", "version 2"),
        (lambda d: edit_card(d, classes=["collision", "no_collision"]), "card.json", "classes"),
        (lambda d: edit_card(d, spec={"x_min": 1.0, "x_max": 0.0}), "card.json", "bad grid spec"),
        (lambda d: edit_card(d, files={}), "card.json", "files lacks"),
        (lambda d: (d / "test.vox.npz").unlink(), "test.vox.npz", "no such file"),
        (
            lambda d: (d / "train.cgm.npz").write_bytes((d / "train.cgm.npz").read_bytes()[:-10]),
            "train.cgm.npz",
            "half-written",
        ),
        (
            lambda d: (d / "train.vox.npz").write_bytes(bytes(len((d / "train.vox.npz").read_bytes()))),
            "train.vox.npz",
            "SHA-256",
        ),
        (lambda d: rewrite(d, "train.vox.npz", b"garbage"), "train.vox.npz", "unreadable"),
        (
            lambda d: rewrite(d, "train.vox.npz", npz_bytes({"voxels": np.zeros((2, 32, 32, 32), np.uint8)})),
            "train.vox.npz",
            "expected 'voxels' and 'labels'",
        ),
        (
            lambda d: rewrite(
                d,
                "train.vox.npz",
                npz_bytes({"voxels": np.zeros((2, 16, 16, 16), np.uint8), "labels": np.array([0, 1])}),
            ),
            "train.vox.npz",
            "uint8",
        ),
        (
            lambda d: rewrite(
                d,
                "test.vox.npz",
                npz_bytes({"voxels": np.zeros((2, 32, 32, 32), np.uint8), "labels": np.array([1, 1])}),
            ),
            "test.vox.npz",
            "labels differ",
        ),
        (lambda d: rewrite(d, "test.cgm.npz", b"PK\x03\x04 not a zip"), "test.cgm.npz", "CGM file is corrupt"),
        (
            lambda d: edit_card(d, counts={"train": {"collision": 2, "no_collision": 0}, "test": {}}),
            "train.vox.npz",
            "card.json says",
        ),
    ],
)
def test_malformed_files_are_named(copy: Path, damage: object, file: str, message: str) -> None:
    damage(copy)  # type: ignore[operator]
    with pytest.raises(FreespaceInputError, match=message) as info:
        load_barn_dataset(copy)
    assert info.value.path == str(copy / file)


def test_cgm_meta_must_match(copy: Path) -> None:
    from freespace.grid import encode_cgm, load_cgm

    stored = load_cgm(copy / "train.cgm.npz")
    meta = {"labels": stored.meta["labels"][:1], "frames": stored.meta["frames"]}
    rewrite(copy, "train.cgm.npz", encode_cgm(stored.cgm, stored.spec, meta=meta))
    with pytest.raises(FreespaceInputError, match="one per CGM") as info:
        load_barn_dataset(copy)
    assert info.value.path == str(copy / "train.cgm.npz")
    other = GridSpec(resolution=0.05)
    rewrite(copy, "train.cgm.npz", encode_cgm(np.zeros((2, *other.shape), np.float32), other, meta=stored.meta))
    with pytest.raises(FreespaceInputError, match="differs from card"):
        load_barn_dataset(copy)


def test_split_by_name_and_all_frames(dataset: Path) -> None:
    data = load_barn_dataset(dataset)
    assert data.split("test") is data.test and data.split("train") is data.train
    every = data.split("all")  # the test frames first, then the training ones
    assert len(every) == len(data.test) + len(data.train)
    np.testing.assert_array_equal(every.cgm, np.concatenate([data.test.cgm, data.train.cgm]))
    np.testing.assert_array_equal(every.voxels, np.concatenate([data.test.voxels, data.train.voxels]))
    assert every.labels.tolist() == data.test.labels.tolist() + data.train.labels.tolist()
    assert [f["seed"] for f in every.frames] == [f["seed"] for f in data.test.frames + data.train.frames]
    with pytest.raises(FreespaceInputError, match="split must be one of"):
        data.split("val")


def test_concat_joins_splits_in_order_and_refuses_what_does_not_fit(dataset: Path, copy: Path, tmp_path: Path) -> None:
    from freespace.io.barn import concat_barn_datasets

    other = generate_barn_dataset(tmp_path / "other", 2, 2, test_fraction=0.5, progress=False)
    a, b = load_barn_dataset(dataset), load_barn_dataset(other)
    both = concat_barn_datasets([a, b])
    for split in ("train", "test"):
        x, y, j = getattr(a, split), getattr(b, split), getattr(both, split)
        assert len(j) == len(x) + len(y) == 4
        np.testing.assert_array_equal(j.cgm, np.concatenate([x.cgm, y.cgm]))
        np.testing.assert_array_equal(j.voxels, np.concatenate([x.voxels, y.voxels]))
        assert j.labels.tolist() == x.labels.tolist() + y.labels.tolist()
        assert [f["seed"] for f in j.frames] == [f["seed"] for f in x.frames + y.frames]
    assert both.card["counts"]["train"] == {"collision": 2, "no_collision": 2}
    assert [s["seed"] for s in both.card["sources"]] == [1, 2] and both.spec == a.spec
    assert concat_barn_datasets([a]) is a
    # the same seed and counts again: the same frames
    with pytest.raises(FreespaceInputError, match="the same frames") as info:
        concat_barn_datasets([a, load_barn_dataset(copy)])
    assert str(copy / "card.json") in str(info.value)
    coarse = generate_barn_dataset(
        tmp_path / "coarse", 2, 3, test_fraction=0.5, spec=GridSpec(resolution=0.02), progress=False
    )
    with pytest.raises(FreespaceInputError, match="grid spec"):
        concat_barn_datasets([a, load_barn_dataset(coarse)])
    small = generate_barn_dataset(tmp_path / "small", 2, 4, test_fraction=0.5, voxel_size=16, progress=False)
    with pytest.raises(FreespaceInputError, match="voxel size"):
        concat_barn_datasets([a, load_barn_dataset(small)])
    with pytest.raises(FreespaceInputError, match="no barn data set"):
        concat_barn_datasets([])

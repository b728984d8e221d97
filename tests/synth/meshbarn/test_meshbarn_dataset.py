"""A mesh-barn test set on disk: it loads with load_barn_dataset, says what made it, is all test frames, gives
the same bytes for the same seed with one worker or two, writes clouds when asked, refuses bad arguments."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.io import read_ply
from freespace.io.barn import load_barn_dataset
from freespace.synth.meshbarn import generate_mesh_barn_dataset


def contents(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_mesh_barn_dataset(tmp_path_factory.mktemp("mesh") / "set", 1, 5, save_clouds=True, progress=False)


def test_the_set_loads_and_is_test_only(small: Path) -> None:
    data = load_barn_dataset(small)
    card = data.card
    assert card["generator"] == "mesh" and card["test_only"] is True and card["format"] == "freespace-barn"
    assert card["counts"] == {"train": {"no_collision": 0, "collision": 0}, "test": {"no_collision": 1, "collision": 1}}
    assert card["camera"]["resolution"] == "848x480" and card["spec"]["cell_depth"] == "nearest"
    assert len(data.train) == 0 and len(data.test) == 2 and sorted(data.test.labels.tolist()) == [0, 1]
    assert data.test.cgm.shape == (2, 2, 100, 150) and data.test.voxels.shape == (2, 32, 32, 32)
    assert [f["label"] for f in data.test.frames] == data.test.labels.tolist()
    assert all(f["generator"] == "mesh" and "families" in f for f in data.test.frames)
    assert data.test.cgm[:, 0].sum() > 1000  # points fell in the grid
    assert len(data.split("all")) == 2


def test_clouds_are_the_frames_points(small: Path) -> None:
    for f in load_barn_dataset(small).test.frames:
        cloud = read_ply(small / f["cloud"])
        assert cloud.points.dtype == np.float32 and len(cloud.points) == f["valid_pixels"]
        assert np.all(cloud.points[:, 2] >= 0.27)  # the minimum range, to a disparity step


def test_same_seed_same_bytes_with_any_workers(small: Path, tmp_path: Path) -> None:
    again = generate_mesh_barn_dataset(tmp_path / "again", 1, 5, save_clouds=True, progress=False, workers=2)
    assert contents(again) == contents(small)
    card = json.loads((small / "card.json").read_text())
    assert (
        card["files"]["test.cgm.npz"]["sha256"]
        == json.loads((again / "card.json").read_text())["files"]["test.cgm.npz"]["sha256"]
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"per_class": 0, "seed": 1}, "per_class"),
        ({"per_class": 1, "seed": -1}, "seed"),
        ({"per_class": 1, "seed": 1.5}, "seed"),
        ({"per_class": 1, "seed": 1, "workers": 0}, "workers"),
        ({"per_class": 1, "seed": 1, "voxel_size": 0}, "voxel_size"),
        ({"per_class": 1, "seed": 1, "config": object()}, "MeshBarnConfig"),
        ({"per_class": 1, "seed": 1, "spec": {}}, "GridSpec"),
    ],
)
def test_bad_arguments_raise_freespace_input_error(tmp_path: Path, kwargs: dict, match: str) -> None:
    with pytest.raises(FreespaceInputError, match=match):
        generate_mesh_barn_dataset(tmp_path / "x", progress=False, **kwargs)


def test_a_file_in_the_way_is_refused(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(FreespaceInputError, match="not a folder"):
        generate_mesh_barn_dataset(tmp_path / "file", 1, 1, progress=False)

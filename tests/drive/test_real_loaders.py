"""Integration: the real CamVid and IDD-Lite samples in ../shared/data, through the loaders (a few frames each)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from freespace.drive.datasets import load_camvid, load_idd, load_road_dataset
from freespace.drive.labels import CAMVID_OBSTACLE_IDS, DEFAULT_SCHEME, IDD_LITE_OBSTACLE_IDS, SCHEMES

pytestmark = pytest.mark.shared

ROAD_SURFACE = DEFAULT_SCHEME.partial_id("road_surface")
NOT_DRIVABLE = DEFAULT_SCHEME.partial_id("not_drivable")
# A few frames spread over each split: enough to see the merge, fast to read.
PICKS = (0, 37, -1)


def _check_frames(data, shape: tuple[int, int], picks=PICKS) -> None:
    """Shapes, label values in the scheme's ids, and a plausible share of road surface on a few frames (on
    average 0.1..0.6 of the frame; some frames, e.g. CamVid train's first, turn off the road: 9 %)."""
    shares = []
    for i in picks:
        sample = data[i]
        assert sample.image.shape == (*shape, 3) and sample.image.dtype == np.uint8
        assert sample.labels.shape == shape and sample.labels.dtype == np.uint8
        assert sample.source_ids is not None and sample.source_ids.shape == shape
        values = set(np.unique(sample.labels).tolist())
        assert values <= {ROAD_SURFACE, NOT_DRIVABLE, DEFAULT_SCHEME.ignore_index}, values
        shares.append(float(np.mean(sample.labels == ROAD_SURFACE)))
        assert 0.05 < shares[-1] < 0.6, (sample.name, shares[-1])
        # Every pixel the loss sees is a set of classes the scheme knows.
        allowed = DEFAULT_SCHEME.allowed_matrix()[sample.labels]
        assert (allowed.any(axis=-1) == (sample.labels != DEFAULT_SCHEME.ignore_index)).all()
    assert 0.1 < float(np.mean(shares)) < 0.6, shares


def test_camvid_val(shared_data: Path) -> None:
    data = load_camvid(shared_data / "camvid", "val")
    assert len(data) == 101 and data.unlabelled == ()
    assert data.names[0] == "0016E5_07959"  # val.txt's first line
    _check_frames(data, (360, 480))
    sample = data[0]
    assert sample.attributes == {"sequence": "0016E5"}
    np.testing.assert_array_equal(sample.labels == ROAD_SURFACE, sample.source_ids == 3)
    np.testing.assert_array_equal(sample.labels == DEFAULT_SCHEME.ignore_index, sample.source_ids == 11)
    assert np.isin(sample.source_ids, CAMVID_OBSTACLE_IDS).any()  # cars, pedestrians: kept in the source ids


def test_camvid_train_and_dispatch(shared_data: Path) -> None:
    train = load_camvid(shared_data / "camvid")
    assert len(train) == 367
    _check_frames(train, (360, 480), picks=(0, -1))
    val = load_road_dataset(shared_data / "camvid", "camvid", "val")
    assert len(val) == 101 and val.source == "camvid"
    binary = load_road_dataset(shared_data / "camvid", "camvid", "val", SCHEMES["binary"])[0]
    assert set(np.unique(binary.labels).tolist()) <= {0, 2, 255}


def test_idd_lite_train_and_val(shared_data: Path) -> None:
    root = shared_data / "idd-lite"
    train = load_idd(root, "train")
    assert len(train) == 1403 and train.unlabelled == ()
    assert len(set(train.names)) == 1403  # ids repeat across sequences; names carry the sequence
    _check_frames(train, (227, 320))
    val = load_road_dataset(root, "idd", "val")
    assert len(val) == 204
    _check_frames(val, (227, 320), picks=(0, -1))
    sample = val[0]
    assert sample.attributes["sequence"] == sample.image_path.parent.name
    np.testing.assert_array_equal(sample.labels == ROAD_SURFACE, sample.source_ids == 0)
    assert np.isin(sample.source_ids, IDD_LITE_OBSTACLE_IDS).any()


def test_idd_lite_test_split_has_no_labels(shared_data: Path) -> None:
    from freespace.core.errors import FreespaceInputError

    with pytest.raises(FreespaceInputError, match=r"no labelled IDD samples \(404 images, none with a label\)"):
        load_idd(shared_data / "idd-lite" / "idd20k_lite", "test")

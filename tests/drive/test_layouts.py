"""Layout statistics and the layout prior, on hand-made maps and on the real BDD100K layouts in shared/."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.drive.layouts import (
    compare_layouts,
    layout_prior,
    layout_statistics,
    read_layouts,
    resize_layout,
)


def _road(h: int = 20, w: int = 40, top: int = 10, ego: tuple[int, int] = (10, 30), other: bool = True) -> np.ndarray:
    """Background above row ``top``; below it the ego lane in columns ego[0]:ego[1], other lanes left of it."""
    m = np.zeros((h, w), np.uint8)
    m[top:, ego[0] : ego[1]] = 1
    if other:
        m[top:, : ego[0]] = 2
    return m


def test_statistics_by_hand():
    maps = [_road(), _road(top=15, ego=(20, 40), other=False), np.zeros((20, 40), np.uint8)]
    s = layout_statistics(maps, size=(20, 40))
    assert s.frames == 3 and s.frequency.shape == (3, 20, 40)
    np.testing.assert_allclose(s.frequency.sum(axis=0), 1.0)
    assert s.with_direct == pytest.approx(2 / 3) and s.with_alternative == pytest.approx(1 / 3)
    assert s.background_only == pytest.approx(1 / 3)
    np.testing.assert_allclose(s.top_rows, [0.5, 0.75, np.nan])
    # row 85 % down = row 17: ego 20 of 40 columns in both roads, centred at 0 and at +0.25 of the width
    np.testing.assert_allclose(s.bottom_direct_width, [0.5, 0.5, 0.0])
    np.testing.assert_allclose(s.bottom_direct_centre, [0.0, 0.25, np.nan], atol=1e-12)
    # ego cells: 10 rows x 20 + 5 rows x 20 = 300 of 3 x 800; other lanes 10 x 10 = 100
    assert s.shares == pytest.approx([1 - 400 / 2400, 300 / 2400, 100 / 2400])
    d = s.to_dict()
    assert d["top_row_median"] == pytest.approx(0.625) and d["bottom_direct_offset_median"] == pytest.approx(0.125)
    bands = s.band_profile()
    assert bands.shape == (9,) and bands[0] == 0 and bands[-1] > 0


def test_resizing_is_nearest_and_the_prior_is_the_majority():
    big = np.kron(_road(), np.ones((4, 4), np.uint8))  # 80 x 160
    np.testing.assert_array_equal(resize_layout(big, (20, 40)), _road())
    s = layout_statistics([_road(), _road(), _road(other=False)], size=(20, 40))
    np.testing.assert_array_equal(layout_prior(s), _road())  # 2 of 3 hold other lanes on the left
    same = compare_layouts(s, s)
    assert same["frequency_l1"] == 0 and same["share_direct"] == 0 and same["bands_drivable"] == 0
    other = layout_statistics([np.zeros((20, 40), np.uint8)], size=(20, 40))
    assert compare_layouts(s, other)["share_direct"] == pytest.approx(-s.shares[1])
    with pytest.raises(FreespaceInputError, match="grids differ"):
        compare_layouts(s, layout_statistics([_road()], size=(10, 20)))


@pytest.mark.parametrize(
    ("bad", "needle"),
    [
        (np.zeros((4, 4), np.int32), "uint8 drivable map"),
        (np.zeros((4, 4, 3), np.uint8), "uint8 drivable map"),
        (np.full((4, 4), 3, np.uint8), "holds id 3"),
    ],
)
def test_bad_maps_are_refused(bad, needle):
    with pytest.raises(FreespaceInputError, match=needle):
        layout_statistics([bad])
    with pytest.raises(FreespaceInputError, match="no drivable maps"):
        layout_statistics([])


def test_read_layouts_names_the_bad_file(tmp_path):
    folder = tmp_path / "drivable_maps" / "labels" / "train"
    with pytest.raises(FreespaceInputError, match="missing folder"):
        list(read_layouts(tmp_path))
    folder.mkdir(parents=True)
    with pytest.raises(FreespaceInputError, match=r"no \*_drivable_id\.png"):
        list(read_layouts(tmp_path))
    Image.fromarray(_road()).save(folder / "a_drivable_id.png")
    ((path, layout),) = read_layouts(tmp_path)
    assert path.name == "a_drivable_id.png" and layout.shape == (20, 40)
    for name, data, needle in (
        ("b", np.full((4, 4), 7, np.uint8), "holds id 7"),
        ("c", b"not a png", "cannot read"),
        ("d", np.zeros((4, 4, 3), np.uint8), "mode RGB"),
    ):
        bad = folder / f"{name}_drivable_id.png"
        if isinstance(data, bytes):
            bad.write_bytes(data)
        else:
            Image.fromarray(data).save(bad)
        with pytest.raises(FreespaceInputError, match=needle) as info:
            list(read_layouts(tmp_path))
        assert bad.name in str(info.value)
        bad.unlink()


def test_the_real_bdd100k_layouts(shared_data):
    """The 2,000 real maps of shared/: every one read, the figures in the ranges a dash camera gives."""
    root = shared_data / "bdd100k-layouts"
    s = layout_statistics(m for _, m in read_layouts(root, "train"))
    assert s.frames == 2000
    d = s.to_dict()
    assert 0.05 < d["share_direct"] < 0.25 and 0.01 < d["share_alternative"] < 0.15
    assert 0.8 < d["with_direct"] <= 1 and 0.2 < d["with_alternative"] < 0.9 and d["background_only"] < 0.1
    assert 0.3 < d["top_row_median"] < 0.7  # the road meets the horizon near the middle of the frame
    bands = np.array(d["bands_drivable"])
    assert bands[:2].max() < 0.01 and bands.argmax() >= 5  # sky at the top, road in the lower half
    prior = layout_prior(s)
    assert prior.shape == (90, 160) and prior[0].max() == 0 and (prior == 1).any()

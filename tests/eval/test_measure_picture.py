"""The measurement picture explains itself: a legend of its colours, and distance labels that never overlap one
another nor cross a ring (checked by their boxes against densely sampled rings)."""

from __future__ import annotations

import itertools
import math

import numpy as np

from freespace.core.annotate import Placer, font_size, overlaps
from freespace.core.camera import PinholeIntrinsics
from freespace.drive.labels import SCHEMES
from freespace.geometry import RoadCamera
from freespace.predict.measure import (
    BOUNDARY_COLOUR,
    RING_COLOUR,
    draw_measurement,
    measure_free_space,
    ring_labels,
    ring_points,
)

# A level camera 1.5 m over a flat road, 640 x 360: the ring of radius r crosses the centre column at row
# 179.5 + 750 / r, so rings crowd toward the horizon (10 m: 254.5, 20 m: 217, 30 m: 204.5, ... 100 m: 187).
CAMERA = RoadCamera(PinholeIntrinsics(500.0, 500.0, 319.5, 179.5, 640, 360), height_m=1.5)


def _ring_inside(radius: float, box: tuple[int, int, int, int]) -> bool:
    """Whether the ring of ``radius`` passes through the inside of ``box`` (1 px in from its edge)."""
    u, v = ring_points(CAMERA, radius, samples=20001)
    with np.errstate(invalid="ignore"):
        hit = (u > box[0] + 1) & (u < box[2] - 2) & (v > box[1] + 1) & (v < box[3] - 2)
    return bool(hit.any())


def test_ring_labels_never_overlap_each_other_nor_cross_a_ring() -> None:
    font_px = font_size(360)
    rings = ring_labels(CAMERA, 10.0, 100.0, font_px)
    radii = [r for r, _ in rings]
    assert radii[:2] == [10.0, 20.0] and radii == sorted(radii)
    assert 3 <= len(radii) < 10  # near the horizon the rings thin out instead of piling up
    boxes = [b for _, b in rings]
    for a, b in itertools.combinations(boxes, 2):
        assert not overlaps(a, b, gap=2), (a, b)
    for box in boxes:
        assert 0 <= box[0] and 0 <= box[1] and box[2] <= 640 and box[3] <= 360
        for r in radii:
            assert not _ring_inside(r, box), (r, box)
    # each label sits against its own ring: its top-left corner 3 px right of and below a point of it
    for r, box in rings:
        u, v = ring_points(CAMERA, r)
        assert np.nanmin(np.hypot(u - (box[0] - 3), v - (box[1] - 3))) < 1.0


def test_ring_labels_keep_clear_of_what_is_drawn() -> None:
    free = ring_labels(CAMERA, 10.0, 100.0, 12)
    placer = Placer(640, 360)
    block = placer.take((200, 240, 440, 275))  # over the straight-ahead point of the 10 m ring's label
    moved = ring_labels(CAMERA, 10.0, 100.0, 12, placer)
    assert overlaps(dict(free)[10.0], block)
    assert 10.0 in dict(moved) and not any(overlaps(b, block, gap=2) for _, b in moved)
    assert placer.boxes[0] == block and len(placer.boxes) == 1 + len(moved)


def test_measurement_picture_has_a_legend_and_draws_labelled_rings_only() -> None:
    image = np.zeros((360, 640, 3), np.uint8)
    classes = np.zeros((360, 640), np.uint8)  # nothing free: no boundary, no class painted
    m = measure_free_space(classes, CAMERA, ego_available=True)
    picture = draw_measurement(image, classes, m, CAMERA, SCHEMES["default"])
    top_right = picture[: 360 // 3, 640 // 2 :]
    side = font_size(360)  # a swatch is about a text row square
    for colour in SCHEMES["default"].palette[1:]:
        exact = (picture == np.asarray(colour, np.uint8)).all(axis=2)
        assert (top_right == np.asarray(colour, np.uint8)).all(axis=2).sum() >= (side - 2) ** 2
        assert exact.sum() == (top_right == np.asarray(colour, np.uint8)).all(axis=2).sum()  # only in the legend
    red = (picture == np.asarray(BOUNDARY_COLOUR, np.uint8)).all(axis=2)
    assert red.any() and red[: 360 // 3, 640 // 2 :].sum() == red.sum()  # the boundary's line swatch
    white = (picture == np.asarray(RING_COLOUR, np.uint8)).all(axis=2)
    drawn = dict(ring_labels(CAMERA, 10.0, 100.0, font_size(360)))
    for r in (10.0, 20.0, 30.0, 100.0):
        row = 179.5 + 750 / r
        assert white[math.floor(row) - 1 : math.ceil(row) + 2, 320].any() == (r in drawn), r  # straight ahead

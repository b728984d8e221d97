"""Class overlays that name their colours: a legend swatch per class drawn, panel titles on the picture."""

from __future__ import annotations

import numpy as np
import pytest

from freespace.core.annotate import PAD, Placer, font_size, place_legend
from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import SCHEMES, overlay
from freespace.drive.pictures import class_legend, labels_and_prediction, overlay_picture

H, W = 360, 640
DEFAULT = SCHEMES["default"]


def _exact(picture: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    return (picture == np.asarray(colour, np.uint8)).all(axis=2)


def test_class_legend_names_every_painted_class_and_the_partial_sets_in_use() -> None:
    assert [(e.name, e.colour) for e in class_legend(DEFAULT)] == [
        ("ego lane", DEFAULT.palette[1]),
        ("other lanes", DEFAULT.palette[2]),
        ("obstacle", DEFAULT.palette[3]),
    ]  # background is not painted: no entry
    assert [e.name for e in class_legend(SCHEMES["binary"])] == ["drivable"]
    labels = np.zeros((4, 4), np.uint8)
    labels[0, 0] = DEFAULT.partial_id("road_surface")
    names = [e.name for e in class_legend(DEFAULT, [labels])]
    assert names[-1] == "road surface (partial label)" and len(names) == 4
    assert "not drivable (partial label)" not in names  # not in the map


@pytest.mark.parametrize("scheme", ["default", "binary", "drivable_obstacles"])
def test_overlay_picture_draws_a_swatch_of_each_class_colour(scheme: str) -> None:
    s = SCHEMES[scheme]
    image = np.full((H, W, 3), 100, np.uint8)
    classes = np.zeros((H, W), np.uint8)  # background only: the class colours can only be in the legend
    picture = overlay_picture(image, classes, s)
    assert picture.shape == (H, W, 3) and picture.dtype == np.uint8
    legend = place_legend((W, H), class_legend(s), font_size(H), Placer(W, H))
    assert legend is not None and legend.box[0] > W // 2 and legend.box[1] < H // 4  # top right
    for entry, swatch in zip(legend.entries, legend.swatches, strict=True):
        exact = _exact(picture, entry.colour)
        inner = exact[swatch[1] + 1 : swatch[3] - 1, swatch[0] + 1 : swatch[2] - 1]
        assert inner.all(), entry.name
        assert exact.sum() == inner.size  # nowhere else
    assert (picture[legend.box[3] + 2 :] == 100).all()  # the rest of the picture untouched


def test_overlay_picture_keeps_the_overlay_outside_the_legend() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    classes = rng.integers(0, 4, (H, W), dtype=np.uint8)
    picture = overlay_picture(image, classes, DEFAULT, alpha=0.4)
    plain = overlay(image, classes, DEFAULT, 0.4)
    legend = place_legend((W, H), class_legend(DEFAULT, [classes]), font_size(H), Placer(W, H))
    assert legend is not None
    outside = np.ones((H, W), bool)
    outside[legend.box[1] : legend.box[3], legend.box[0] : legend.box[2]] = False
    np.testing.assert_array_equal(picture[outside], plain[outside])


def test_labels_and_prediction_are_titled_on_the_picture() -> None:
    image = np.full((120, 200, 3), 90, np.uint8)
    labels = np.zeros((120, 200), np.uint8)
    pred = np.zeros((120, 200), np.uint8)
    labels[60:, :] = 1
    pred[80:, :] = 2
    picture = labels_and_prediction(image, labels, pred, DEFAULT)
    strip = font_size(120) + 4 * PAD
    assert picture.shape == (strip + 120, 400, 3)
    for half in (picture[:strip, :200], picture[:strip, 200:]):
        assert (half[:, -20:] == 255).all() and half.min() < 80  # white strip, dark title text at its left
    body = picture[strip:]
    np.testing.assert_array_equal(body[100:, :200], overlay(image, labels, DEFAULT)[100:])
    np.testing.assert_array_equal(body[100:, 200:], overlay(image, pred, DEFAULT)[100:])
    with pytest.raises(FreespaceInputError, match="class map"):
        labels_and_prediction(image, labels[:10], pred, DEFAULT)

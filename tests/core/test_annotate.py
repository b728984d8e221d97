"""Labels, legends, titles and colour bars drawn with Pillow: placement by boxes, pixels of swatches and ramps."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from PIL import Image

from freespace.core.annotate import (
    MAX_LEGEND_COVER,
    PAD,
    LegendEntry,
    Placer,
    bar_values,
    choose_scale,
    colour_bar,
    draw_legend,
    fit_text,
    label_box,
    legend_size,
    nice_ticks,
    overlaps,
    text_size,
    titled_panels,
)
from freespace.core.errors import FreespaceInputError

RED, GREEN = (230, 20, 20), (20, 200, 60)


def test_overlaps_and_gap_by_hand() -> None:
    assert overlaps((0, 0, 10, 10), (9, 9, 20, 20))
    assert not overlaps((0, 0, 10, 10), (10, 0, 20, 10))  # right edge exclusive: touching is not sharing
    assert overlaps((0, 0, 10, 10), (11, 0, 20, 10), gap=2)  # 1 px apart is closer than 2
    assert not overlaps((0, 0, 10, 10), (12, 0, 20, 10), gap=2)


def test_placer_takes_the_first_free_box_inside_the_picture() -> None:
    placer = Placer(100, 50, gap=2)
    assert placer.place([(90, 0, 110, 10), (0, 0, 20, 10)]) == (0, 0, 20, 10)  # the first is off the picture
    assert placer.place([(5, 5, 30, 15), (0, 13, 20, 23)]) == (0, 13, 20, 23)  # the first overlaps, the second keeps 3
    assert placer.place([(0, 0, 100, 50)]) is None
    assert placer.boxes == [(0, 0, 20, 10), (0, 13, 20, 23)]


def test_label_box_holds_its_text() -> None:
    left, top, right, bottom = text_size("20 m", 12)
    box = label_box(50, 40, "20 m", 12)
    assert box == (50 + left - PAD, 40 + top - PAD, 50 + right + PAD, 40 + bottom + PAD)
    assert fit_text("a short one", 500, 10) == "a short one"
    cut = fit_text("a title far too long for its panel", 60, 10)
    assert cut.endswith("...") and text_size(cut, 10)[2] <= 60


def _entries() -> list[LegendEntry]:
    return [LegendEntry("ego lane", GREEN), LegendEntry("boundary", RED, "line")]


def test_legend_swatches_show_their_colours_next_to_their_names() -> None:
    picture = Image.new("RGB", (320, 200), (100, 100, 100))
    legend = draw_legend(picture, _entries(), 10)
    assert legend is not None and legend.box[2] <= 320 - 4 and legend.box[1] == 4  # top right
    pixels = np.asarray(picture)
    patch = legend.swatches[0]
    inner = pixels[patch[1] + 1 : patch[3] - 1, patch[0] + 1 : patch[2] - 1]
    assert (inner == GREEN).all()  # a filled square of the class colour
    line = legend.swatches[1]
    mid = (line[1] + line[3]) // 2
    assert (pixels[mid, line[0] : line[2]] == RED).all() and not (pixels[line[1] + 1, line[0] : line[2]] == RED).any()
    for name in legend.names:  # white text on the dark backing
        assert pixels[name[1] : name[3], name[0] : name[2]].max() > 200
    # names and swatches sit in the frame, in rows that do not overlap
    for a, b in itertools.combinations([*legend.swatches, *legend.names[:1]], 2):
        if a in legend.swatches and b in legend.swatches:
            assert not overlaps(a, b)
    assert all(legend.box[0] <= b[0] and b[2] <= legend.box[2] for b in (*legend.swatches, *legend.names))


def test_legend_moves_below_what_is_drawn_and_skips_thumbnails() -> None:
    picture = Image.new("RGB", (320, 200))
    placer = Placer(320, 200)
    placer.take((0, 0, 320, 30))  # a caption across the top
    legend = draw_legend(picture, _entries(), 10, placer)
    assert legend is not None and legend.box[1] > 30 and not overlaps(legend.box, (0, 0, 320, 30))
    w, h = legend_size(_entries(), 10)
    tiny = Image.new("RGB", (w + 8, h + 8))  # it would fit, but cover most of the picture
    assert (w * h) > MAX_LEGEND_COVER * tiny.size[0] * tiny.size[1]
    assert draw_legend(tiny, _entries(), 10) is None and not np.asarray(tiny).any()
    assert draw_legend(picture, [], 10) is None


def test_titled_panels_put_a_title_strip_over_each_panel() -> None:
    a = np.zeros((60, 120, 3), np.uint8)
    b = np.full((60, 80, 3), 50, np.uint8)
    out = titled_panels([a, b], ["left", "right"], font_px=10)
    strip = out.shape[0] - 60
    assert out.shape[1:] == (200, 3) and strip == 10 + 4 * PAD
    assert (out[strip:, :120] == 0).all() and (out[strip:, 120:] == 50).all()
    assert out[:strip, :120].min() < 100 and out[:strip, 120:].min() < 100  # dark text in both halves
    with pytest.raises(FreespaceInputError, match="one title per panel"):
        titled_panels([a], ["x", "y"])
    with pytest.raises(FreespaceInputError, match="one height"):
        titled_panels([a, b[:30]], ["x", "y"])


def test_choose_scale_by_the_span_of_the_data() -> None:
    assert choose_scale(np.array([0, 1, 3, 500])) == "log"  # 2.7 decades
    assert choose_scale(np.array([0, 3, 40, 99])) == "linear"  # 1.5 decades
    assert choose_scale(np.array([0.0, np.nan])) == "linear"
    assert choose_scale(np.array([1.0, 20.0]), decades=1.0) == "log"


def test_nice_ticks() -> None:
    assert nice_ticks(0.0, 1.0, "linear", target=5) == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert nice_ticks(3.0, 47.0, "linear", target=4) == [10.0, 20.0, 30.0, 40.0]
    log = nice_ticks(0.5, 80.0, "log")
    assert log[:2] == [1.0, 10.0] and sorted(log) == [0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]  # decades first
    with pytest.raises(FreespaceInputError, match="lo > 0"):
        nice_ticks(0.0, 10.0, "log")
    with pytest.raises(FreespaceInputError, match="lo < hi"):
        nice_ticks(2.0, 2.0, "linear")


def _grey(values: np.ndarray) -> np.ndarray:
    g = np.clip(np.rint(np.asarray(values) / 10.0 * 255), 0, 255).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=-1)


def test_colour_bar_ramp_ticks_and_label() -> None:
    strip, bar = colour_bar(400, _grey, 0.0, 10.0, "depth [m]", font_px=10)
    assert strip.shape[1:] == (400, 3) and strip.dtype == np.uint8
    assert bar.label == "depth [m], linear scale" and bar.scale == "linear"
    left, top, right, bottom = bar.bar
    row = strip[(top + bottom) // 2, left:right]
    np.testing.assert_array_equal(row, _grey(bar_values(0.0, 10.0, right - left, "linear")))  # the very colours
    assert bar.ticks == tuple(sorted(bar.ticks)) and {0.0, 10.0} <= set(bar.ticks)
    boxes = [*bar.tick_boxes, bar.label_box]
    assert not any(overlaps(a, b) for a, b in itertools.combinations(bar.tick_boxes, 2))
    assert all(0 <= b[0] and b[2] <= 400 and b[3] <= strip.shape[0] for b in boxes)
    lbox = bar.label_box
    assert strip[lbox[1] : lbox[3], lbox[0] : lbox[2]].min() < 100  # the label is drawn


def test_colour_bar_log_and_narrow() -> None:
    _, bar = colour_bar(600, _grey, 0.5, 80.0, "depth [m]", scale="log", font_px=10)
    assert bar.label.endswith("log scale") and {1.0, 10.0} <= set(bar.ticks)
    x1, x10 = (b[0] + b[2] for b in (bar.tick_boxes[bar.ticks.index(1.0)], bar.tick_boxes[bar.ticks.index(10.0)]))
    x01 = bar.tick_boxes[bar.ticks.index(0.5)]
    assert x10 - x1 > (x1 - (x01[0] + x01[2])) * 2  # a decade is wider than the 0.5-1 octave on the page
    _, narrow = colour_bar(64, _grey, 0.5, 80.0, "depth [m]", scale="log", font_px=10)
    assert 1 <= len(narrow.ticks) < len(bar.ticks)  # crowded ticks are left out, none overlaps
    assert not any(overlaps(a, b) for a, b in itertools.combinations(narrow.tick_boxes, 2))
    with pytest.raises(FreespaceInputError, match="scale"):
        colour_bar(100, _grey, 0.0, 1.0, "x", scale="sqrt")  # type: ignore[arg-type]

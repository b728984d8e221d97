"""Pictures that explain themselves: CGM panels named by what the map holds, colour bars with units and the scale
the data chose, legends of the layout prior, depth pictures with their colour bars."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from freespace.core.annotate import font_size
from freespace.core.errors import FreespaceInputError
from freespace.eval.figures import cgm_figure, cgm_input_kind, channel_labels, count_scale_for, plot_depth
from freespace.grid import FusedCGM, GridSpec, LogOddsConfig
from freespace.predict.depth import colorize_depth, depth_color_picture, depth_picture

SPEC = GridSpec(x_min=-0.2, x_max=0.2, y_min=-0.1, y_max=0.1, resolution=0.02)  # 20 x 10 cells
NEAREST = GridSpec(x_min=-0.2, x_max=0.2, y_min=-0.1, y_max=0.1, resolution=0.02, cell_depth="nearest")


def counts_map(spec: GridSpec, low: float, high: float) -> np.ndarray:
    cgm = np.zeros(spec.shape, np.float32)
    cgm[0, 2:5, 3:8] = low
    cgm[0, 6:8, 10:15] = high
    cgm[1][cgm[0] > 0] = 1.2
    return cgm


def bar_labels(fig) -> list[str]:
    """The colour bars' labels of a figure (vertical bars: their y label)."""
    return [ax.get_ylabel() for ax in fig.axes if ax.get_label() == "<colorbar>"]


def titles(fig) -> list[str]:
    return [ax.get_title() for ax in fig.axes if ax.get_label() != "<colorbar>"]


# --------------------------------------------------------------------------------------------------- CGM panels


def test_count_scale_is_chosen_by_the_span_of_the_counts() -> None:
    wide, narrow = counts_map(SPEC, 1, 400), counts_map(SPEC, 3, 40)
    assert count_scale_for(wide[0]) == "log" and count_scale_for(narrow[0]) == "linear"
    assert bar_labels(cgm_figure(wide, SPEC))[0] == "hit count [points/cell], log scale"
    assert bar_labels(cgm_figure(narrow, SPEC))[0] == "hit count [points/cell], linear scale"
    assert bar_labels(cgm_figure(narrow, SPEC, count_scale="log"))[0].endswith("log scale")  # asked for
    assert count_scale_for(np.zeros((3, 3))) == "linear"  # an empty map


def test_depth_channel_is_named_by_the_spec() -> None:
    cgm = counts_map(SPEC, 3, 40)
    mean, nearest = cgm_figure(cgm, SPEC), cgm_figure(cgm, NEAREST)
    assert bar_labels(mean)[1] == "mean depth z [m], linear scale"
    assert bar_labels(nearest)[1] == "nearest depth z [m], linear scale"
    assert titles(nearest)[1].startswith("channel 1: nearest depth z (smallest z per cell)")
    assert "20 x 10 cells of 0.02 m" in titles(mean)[0]


def test_fused_log_odds_are_not_called_hit_counts() -> None:
    fused = FusedCGM(NEAREST, LogOddsConfig(), backend="reference")
    pts = np.array([[0.01, 0.01, 1.0], [0.05, -0.03, 1.5]])
    fused.integrate(pts)
    fused.integrate(pts[:1])
    cgm = fused.cgm()
    assert cgm_input_kind(cgm) == "log_odds"  # fractional channel 0: no hit count
    fig = cgm_figure(cgm, NEAREST)
    assert bar_labels(fig) == ["log-odds (> 0 occupied, < 0 free), linear scale", "nearest depth z [m], linear scale"]
    assert titles(fig)[0].startswith("channel 0: fused log-odds") and "averaged over the frames" in titles(fig)[1]
    assert not any("hit count" in t for t in [*bar_labels(fig), *titles(fig)])
    # log-odds are a log already: never a log colour scale, whatever is asked for counts
    assert bar_labels(cgm_figure(cgm, NEAREST, count_scale="log"))[0].endswith("linear scale")


def test_input_kind_comes_from_the_metadata_first() -> None:
    counts = counts_map(SPEC, 3, 40)
    assert cgm_input_kind(counts) == "counts"
    assert cgm_input_kind(counts, {"input_kind": "log_odds"}) == "log_odds"  # a fused set whose values are whole
    assert cgm_input_kind(np.stack([counts, counts])) == "counts"  # (B, 2, H, W)
    negative = counts.copy()
    negative[0, 0, 0] = -0.4  # a miss update
    assert cgm_input_kind(negative, {}) == "log_odds"
    with pytest.raises(FreespaceInputError, match="input_kind"):
        cgm_input_kind(counts, {"input_kind": "hits"})
    with pytest.raises(FreespaceInputError, match="input_kind"):
        cgm_figure(counts, SPEC, input_kind="hits")  # type: ignore[arg-type]
    assert channel_labels(SPEC, "counts")["title1"] == "channel 1: mean depth z"


def test_collision_report_labels_its_maps_by_the_card(monkeypatch, tmp_path: Path) -> None:
    import freespace.eval.report_collision as report

    seen = []
    monkeypatch.setattr(report, "plot_cgm", lambda cgm, spec, path, **kw: seen.append((spec, kw)) or Path(path))
    cgm = counts_map(NEAREST, 1, 2)  # whole numbers, but the card says the set is fused
    data = SimpleNamespace(test=SimpleNamespace(labels=[1, 0], cgm=np.stack([cgm, cgm])), spec=NEAREST)
    data.card = {"input_kind": "log_odds"}
    report._cgm_section(tmp_path, data, {"collision": 0, "no_collision": 1}, "test split")
    assert [kw["input_kind"] for _, kw in seen] == ["log_odds", "log_odds"] and seen[0][0].nearest
    seen.clear()
    data.card = {}  # a single-frame set's card says nothing: read off the values
    report._cgm_section(tmp_path, data, {"collision": 0}, "test split")
    assert seen[0][1]["input_kind"] == "counts" and "count_scale" not in seen[0][1]  # the data choose the scale


def test_depth_figure_says_metres(monkeypatch) -> None:
    import freespace.eval.figures as figures

    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: figs.append(fig) or Path(path))
    plot_depth(np.linspace(0.5, 3.0, 64).reshape(8, 8), "unused.png")
    assert bar_labels(figs[0]) == ["depth z [m], linear scale"]


def test_layout_prior_and_confusion_name_their_colours(monkeypatch) -> None:
    import freespace.eval.figures as figures
    import freespace.eval.figures_training as training
    from freespace.drive.layouts import layout_statistics

    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: figs.append(fig) or Path(path))
    monkeypatch.setattr(training, "_save", lambda fig, path: figs.append(fig) or Path(path))
    road = np.zeros((20, 40), np.uint8)
    road[10:, 10:30] = 1
    figures.plot_layouts({"real": layout_statistics([road], size=(20, 40))}, "unused.png")
    (legend,) = [ax.get_legend() for ax in figs[0].axes if ax.get_legend() is not None]
    assert [t.get_text() for t in legend.get_texts()] == ["background", "ego lane", "other lanes"]
    colours = [tuple(np.rint(np.asarray(h.get_facecolor()[:3]) * 255).astype(int)) for h in legend.legend_handles]
    assert colours == [tuple(c) for c in figures.LAYOUT_COLOURS]
    assert bar_labels(figs[0]) == ["share of maps, linear"] * 2
    training.plot_confusion(np.array([[5, 1], [2, 7]]), "unused.png")
    assert bar_labels(figs[1]) == ["frames, linear scale"]


# --------------------------------------------------------------------------------------------------- depth pictures


def test_depth_colour_picture_has_its_colour_bar() -> None:
    depth = np.tile(np.geomspace(1.0, 60.0, 320), (100, 1))
    picture = depth_color_picture(depth, 0.5, 80.0)
    assert picture.shape[0] > 100 and picture.shape[1:] == (320, 3)
    np.testing.assert_array_equal(picture[:100], colorize_depth(depth, 0.5, 80.0))
    bar = picture[100:]
    assert (bar[:, :3] == 255).all()  # a white strip ...
    ramp = bar[(bar != 255).any(axis=2).any(axis=1)]
    near, far = colorize_depth(np.array([[0.5, 80.0]]), 0.5, 80.0)[0]
    assert (ramp == near).all(axis=2).any() and (ramp == far).all(axis=2).any()  # ... with both ends' colours


def test_depth_picture_titles_and_bars() -> None:
    image = np.zeros((60, 90, 3), np.uint8)
    gt = np.full((60, 90), 10.0)
    pred = np.full((60, 90), 12.0)
    picture = depth_picture(image, pred, gt, min_depth=1.0, max_depth=50.0)
    assert picture.shape[1:] == (360, 3) and picture.shape[0] > 60 + 2 * font_size(60)
    without = depth_picture(image, pred, min_depth=1.0, max_depth=50.0)
    assert without.shape[1:] == (180, 3) and without.shape[0] == picture.shape[0]

"""CGM, depth and layout pictures: PNGs that open, of a sensible size, and refused inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.eval.figures import plot_cgm, plot_depth, plot_layouts
from freespace.grid import GridSpec

SPEC = GridSpec()


def small_cgm(spec: GridSpec = SPEC) -> np.ndarray:
    cgm = np.zeros(spec.shape, dtype=np.float32)
    cgm[0, 40:60, 70:80] = 12.0
    cgm[1, 40:60, 70:80] = np.linspace(0.5, 1.5, 10, dtype=np.float32)[None, :]
    return cgm


def opened(path: Path) -> Image.Image:
    image = Image.open(path)
    image.load()
    return image


def test_plot_cgm_writes_a_png(tmp_path: Path) -> None:
    out = plot_cgm(small_cgm(), SPEC, tmp_path / "sub" / "cgm.png", title="two channels")
    assert out == tmp_path / "sub" / "cgm.png"
    image = opened(out)
    assert image.format == "PNG"
    w, h = image.size
    assert 800 <= w <= 3000 and 300 <= h <= 1500 and w > h  # two panels side by side
    assert [p.name for p in out.parent.iterdir()] == ["cgm.png"]  # no temporary file left behind
    assert len(np.unique(np.asarray(image.convert("RGB")).reshape(-1, 3), axis=0)) > 20  # not blank


def test_plot_cgm_empty_log_and_other_grids(tmp_path: Path) -> None:
    opened(plot_cgm(np.zeros(SPEC.shape, np.float32), SPEC, tmp_path / "empty.png"))
    opened(plot_cgm(small_cgm(), SPEC, tmp_path / "log.png", count_scale="log"))
    spec = GridSpec(x_min=-0.2, x_max=0.2, y_min=-0.1, y_max=0.3, resolution=0.02)
    opened(plot_cgm(np.ones(spec.shape, np.float32), spec, tmp_path / "small.png"))  # (2, 20, 20)
    # The PNG format is chosen explicitly, whatever the file is called.
    assert opened(plot_cgm(small_cgm(), SPEC, tmp_path / "cgm.figure")).format == "PNG"


def test_plot_cgm_refuses_wrong_shapes_and_values(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match=r"\(2, 100, 150\)"):
        plot_cgm(np.zeros((2, 150, 100), np.float32), SPEC, tmp_path / "x.png")
    with pytest.raises(FreespaceInputError):
        plot_cgm(np.zeros((100, 150), np.float32), SPEC, tmp_path / "x.png")
    with pytest.raises(FreespaceInputError):
        plot_cgm(small_cgm().tolist(), SPEC, tmp_path / "x.png")  # type: ignore[arg-type]
    bad = small_cgm()
    bad[1, 0, 0] = np.nan
    with pytest.raises(FreespaceInputError, match="finite"):
        plot_cgm(bad, SPEC, tmp_path / "x.png")
    with pytest.raises(FreespaceInputError, match="GridSpec"):
        plot_cgm(small_cgm(), None, tmp_path / "x.png")  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match="count_scale"):
        plot_cgm(small_cgm(), SPEC, tmp_path / "x.png", count_scale="sqrt")  # type: ignore[arg-type]
    assert not list(tmp_path.iterdir())


def test_plot_depth_float_and_z16(tmp_path: Path) -> None:
    depth = np.full((48, 85), 1.5)
    depth[:, :10] = np.inf  # no depth: drawn white
    depth[30:, :] = np.linspace(0.5, 3.0, 85)[None, :]
    image = opened(plot_depth(depth, tmp_path / "depth.png", "ideal"))
    assert image.format == "PNG" and image.size[0] > image.size[1] >= 200
    z16 = np.rint(np.nan_to_num(depth, posinf=0.0) * 1000).astype(np.uint16)
    opened(plot_depth(z16, tmp_path / "z16.png"))
    opened(plot_depth(np.zeros((10, 10), np.uint16), tmp_path / "none.png", vmin=0.3, vmax=2.0))


def test_plot_depth_refuses_bad_input(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match=r"\(H, W\)"):
        plot_depth(np.ones((2, 4, 4)), tmp_path / "x.png")
    with pytest.raises(FreespaceInputError):
        plot_depth(np.ones((4, 4), dtype=bool), tmp_path / "x.png")
    with pytest.raises(FreespaceInputError, match="depth_scale"):
        plot_depth(np.ones((4, 4), np.uint16), tmp_path / "x.png", depth_scale=0.0)
    with pytest.raises(FreespaceInputError, match="path"):
        plot_depth(np.ones((4, 4)), 3)  # type: ignore[arg-type]


def test_layout_figure(tmp_path: Path) -> None:
    from freespace.drive.layouts import layout_statistics

    road = np.zeros((20, 40), np.uint8)
    road[10:, 10:30] = 1
    road[10:, :10] = 2
    a = layout_statistics([road, np.zeros_like(road)], size=(20, 40))
    b = layout_statistics([road], size=(20, 40))
    path = plot_layouts({"real": a, "simulated": b}, tmp_path / "fig" / "layouts.png", "title")
    image = opened(path)
    assert image.format == "PNG" and image.size[0] > image.size[1] > 200
    with pytest.raises(FreespaceInputError, match="grids differ"):
        plot_layouts({"a": a, "b": layout_statistics([road], size=(10, 20))}, tmp_path / "x.png")
    with pytest.raises(FreespaceInputError, match="LayoutStats"):
        plot_layouts({}, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()

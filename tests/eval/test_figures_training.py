import numpy as np
import pytest
from PIL import Image

from freespace.core.errors import FreespaceInputError
from freespace.eval.figures_training import plot_confusion, plot_feature_maps, plot_filters, plot_learning_curves


def _is_png(path, min_side=200):
    with Image.open(path) as im:
        assert im.format == "PNG" and min(im.size) >= min_side


def test_all_figures(tmp_path):
    h = {
        "epoch": [1, 2, 3],
        "train_loss": [0.7, 0.4, 0.2],
        "test_loss": [0.7, 0.5, 0.3],
        "train_accuracy": [0.5, 0.8, 0.9],
        "test_accuracy": [0.5, 0.7, 0.85],
    }
    _is_png(plot_learning_curves({"cgmnet": h, "voxnet": h}, tmp_path / "lc.png"))
    _is_png(plot_filters(np.random.default_rng(0).normal(size=(20, 2, 3, 3)), tmp_path / "f.png"), 100)
    _is_png(plot_feature_maps(np.random.default_rng(0).random((20, 49, 74)), tmp_path / "m.png"))
    _is_png(plot_confusion(np.array([[90, 5], [10, 95]]), tmp_path / "c.png"))


def test_shape_errors(tmp_path):
    with pytest.raises(FreespaceInputError):
        plot_filters(np.zeros((3, 3)), tmp_path / "x.png")
    with pytest.raises(FreespaceInputError):
        plot_feature_maps(np.zeros((3, 3)), tmp_path / "x.png")
    with pytest.raises(FreespaceInputError):
        plot_confusion(np.zeros((3, 3)), tmp_path / "x.png")
    with pytest.raises(FreespaceInputError):
        plot_learning_curves({}, tmp_path / "x.png")
    assert not list(tmp_path.iterdir())

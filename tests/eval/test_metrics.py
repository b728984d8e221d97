import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.eval.metrics import (
    accuracy,
    confusion_figure13,
    expected_calibration_error,
    markdown_confusion,
    wilson_interval,
)


def test_accuracy_and_wilson_worked_example():
    acc = accuracy([1, 1, 0, 0, 1], [1, 0, 0, 0, 1])
    assert (acc.correct, acc.total) == (4, 5) and acc.value == 0.8
    # Wilson 95 % for 4/5: centre (0.8 + 1.92/5) / (1 + 3.84/5), worked by hand: 0.3755 .. 0.9638
    lo, hi = acc.interval
    assert lo == pytest.approx(0.3755, abs=1e-3) and hi == pytest.approx(0.9638, abs=1e-3)
    assert "80.0 %" in str(acc)


def test_wilson_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(100, 100)
    assert hi == 1.0 and 0.96 < lo < 0.97
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and 0.0 < hi < 0.08


def test_confusion_layout_is_figure13():
    y_true = [1, 1, 1, 0, 0]
    y_pred = [1, 1, 0, 1, 0]
    m = confusion_figure13(y_true, y_pred)
    # rows: detected collision / no collision; columns: true collision / no collision
    np.testing.assert_array_equal(m, [[2, 1], [1, 1]])
    assert "| collision | 2 | 1 |" in markdown_confusion(m)


def test_ece_worked_example():
    # Two frames at confidence 0.9, both right; two at 0.6, one right: ECE = 0.5*0.1 + 0.5*0.1 = 0.1
    y = [1, 0, 1, 0]
    p = [0.9, 0.1, 0.6, 0.6]
    assert expected_calibration_error(y, p) == pytest.approx(0.1)
    assert expected_calibration_error([1, 0], [1.0, 0.0]) == pytest.approx(0.0)


@pytest.mark.parametrize(
    "args",
    [([0, 2], [0, 1]), ([0, 1], [0]), ([[0, 1]], [[0, 1]]), ([0.5, 1.0], [0, 1])],
)
def test_bad_labels(args):
    with pytest.raises(FreespaceInputError):
        accuracy(*args)


def test_bad_probabilities():
    with pytest.raises(FreespaceInputError):
        expected_calibration_error([0, 1], [0.2, 1.5])

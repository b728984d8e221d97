import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec
from freespace.models.rule import FenceRule

SPEC = GridSpec()


def fence_cgm(slope=0.1, z0=1.0, head_cells=0, head_gap=0.1):
    """Rails at rows 20-29 and 60-69 along z = z0 + slope * x; a 'head' block of cells head_gap in front."""
    cgm = np.zeros(SPEC.shape, np.float32)
    xs, _ = SPEC.cell_centers()
    for rows in (slice(20, 30), slice(60, 70)):
        cgm[0, rows] = 5
        cgm[1, rows] = z0 + slope * xs[None, :]
    if head_cells:
        side = int(np.sqrt(head_cells))
        cgm[0, 40 : 40 + side, 70 : 70 + side] = 30
        cgm[1, 40 : 40 + side, 70 : 70 + side] = z0 + slope * xs[70] - head_gap
    return cgm


def test_fence_line_found_with_slope():
    a, b = FenceRule().fence_line(fence_cgm(slope=0.1, z0=1.2, head_cells=100))
    assert b == pytest.approx(0.1, abs=0.013) and a == pytest.approx(1.2, abs=0.02)


def test_score_counts_cells_in_front():
    rule = FenceRule(margin=0.04, min_cells=5)
    assert rule.score(fence_cgm()) == 0
    assert rule.score(fence_cgm(head_cells=49, head_gap=0.10)) == 49
    assert rule.score(fence_cgm(head_cells=49, head_gap=0.02)) == 0  # inside the margin
    assert rule.predict(np.stack([fence_cgm(), fence_cgm(head_cells=49)])).tolist() == [0, 1]
    assert rule.score(np.zeros(SPEC.shape, np.float32)) == 0


def test_fit_uses_the_training_labels():
    cgms = np.stack([fence_cgm(head_cells=n, head_gap=g) for n, g in [(0, 0), (9, 0.02), (25, 0.1), (49, 0.15)]])
    labels = np.array([0, 0, 1, 1])
    rule = FenceRule().fit(cgms, labels)
    assert rule.predict(cgms).tolist() == labels.tolist()


def test_save_load(tmp_path):
    rule = FenceRule(margin=0.05, min_cells=7)
    assert FenceRule.load(rule.save(tmp_path / "rule.json")) == rule
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(FreespaceInputError, match=r"bad\.json"):
        FenceRule.load(tmp_path / "bad.json")


def test_wrong_shape():
    with pytest.raises(FreespaceInputError):
        FenceRule().score(np.zeros((2, 10, 10), np.float32))

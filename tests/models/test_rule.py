import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec
from freespace.models.rule import FenceRule

SPEC = GridSpec()


def fence_cgm(slope=0.1, z0=1.0, head_cells=0, head_gap=0.1, pitch_slope=0.0):
    """Rails at rows 20-29 and 60-69 on z = z0 + slope * x + pitch_slope * y; a 'head' block head_gap in front."""
    cgm = np.zeros(SPEC.shape, np.float32)
    xs, ys = SPEC.cell_centers()
    face = z0 + slope * xs[None, :] + pitch_slope * ys[:, None]
    for rows in (slice(20, 30), slice(60, 70)):
        cgm[0, rows] = 5
        cgm[1, rows] = face[rows]
    if head_cells:
        side = int(np.sqrt(head_cells))
        cgm[0, 40 : 40 + side, 70 : 70 + side] = 30
        cgm[1, 40 : 40 + side, 70 : 70 + side] = face[40 : 40 + side, 70 : 70 + side] - head_gap
    return cgm


@pytest.mark.parametrize("slope, pitch_slope", [(0.1, 0.0), (-0.2, 0.4), (0.0, -0.3)])
def test_fence_plane_found_with_yaw_and_pitch(slope, pitch_slope):
    plane = FenceRule().fence_plane(fence_cgm(slope=slope, z0=1.2, head_cells=100, pitch_slope=pitch_slope))
    assert plane.b == pytest.approx(slope, abs=1e-6) and plane.c == pytest.approx(pitch_slope, abs=1e-6)
    assert plane.a == pytest.approx(1.2, abs=1e-5) and plane.support == 2 * 10 * 150


def test_pitched_fence_head_counts_and_floor_does_not():
    cgm = fence_cgm(slope=0.05, pitch_slope=0.4, head_cells=49, head_gap=0.1)
    rule = FenceRule(margin=0.04, min_cells=5, max_front=0.3)
    assert rule.score(cgm) == 49
    cgm[0, 90:] = 50  # floor near the sensor: far in front of the fence
    cgm[1, 90:] = 0.3
    assert rule.score(cgm) == 49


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
    rule = FenceRule(margin=0.05, min_cells=7, max_front=0.35)
    assert FenceRule.load(rule.save(tmp_path / "rule.json")) == rule
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(FreespaceInputError, match=r"bad\.json"):
        FenceRule.load(tmp_path / "bad.json")


def test_wrong_shape():
    with pytest.raises(FreespaceInputError):
        FenceRule().score(np.zeros((2, 10, 10), np.float32))

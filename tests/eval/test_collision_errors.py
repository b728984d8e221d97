import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.eval.collision_errors import head_reading, true_face_depth
from freespace.grid import GridSpec

# 10 x 6 cells of 1 cm: centres x = -0.045 ... 0.045, y = -0.025 ... 0.025.
SPEC = GridSpec(x_min=-0.05, x_max=0.05, y_min=-0.03, y_max=0.03, resolution=0.01)


def frame(**kw):
    base = {"fence_distance_m": 1.0, "yaw_deg": 0.0, "pitch_deg": 0.0, "head_x_m": None, "head_y_m": None}
    base.update(kw)
    return base


def flat_maps(depth=1.0, n=1):
    cgm = np.zeros((n, *SPEC.shape), dtype=np.float32)
    cgm[:, 0] = 5
    cgm[:, 1] = depth
    return cgm


def test_true_face_depth_by_hand():
    face, known = true_face_depth([frame(yaw_deg=45.0, pitch_deg=0.0), frame(pitch_deg=30.0), {}], SPEC)
    assert face.shape == (3, 1, 6, 10) and face.dtype == np.float32
    assert known.tolist() == [True, True, False]
    # yaw 45 degrees: z = 1 + x; first column's centre x = -0.045, last 0.045
    assert face[0, 0, 0, 0] == pytest.approx(0.955, abs=1e-6)
    assert face[0, 0, 5, 9] == pytest.approx(1.045, abs=1e-6)
    # pitch 30 degrees: z = 1 + tan(30) y; bottom row's centre y = 0.025
    assert face[1, 0, 5, 3] == pytest.approx(1.0 + math.tan(math.radians(30)) * 0.025, abs=1e-6)
    assert not face[2].any()  # unknown: zeros


def test_head_reading_takes_the_most_protruding_cell_in_the_window():
    cgm = flat_maps(1.0, 3)
    cgm[0, 1, 2:4, 5:7] = 0.93  # a head 7 cm out around (0.01, 0.0)
    cgm[0, 1, 0, 0] = 0.80  # something 20 cm out far from the head point: outside a 2 cm window
    face, _ = true_face_depth([frame()] * 3, SPEC)
    frames = [frame(head_x_m=0.01, head_y_m=0.0), frame(), frame(head_x_m=0.01, head_y_m=0.0)]
    cgm[2, 0] = 0  # an empty map: no cell to read
    out = head_reading(cgm, face, frames, SPEC, window_m=0.02)
    assert out[0] == pytest.approx(0.07, abs=1e-6)
    assert np.isnan(out[1]) and np.isnan(out[2])  # no head point; no occupied cell
    # a window that reaches the far cell reads it
    assert head_reading(cgm[:1], face[:1], frames[:1], SPEC, window_m=0.1)[0] == pytest.approx(0.2, abs=1e-6)


def test_head_reading_leaves_floor_like_cells_out():
    cgm = flat_maps(1.0)
    for r in (3, 4, 5):  # the floor: depth falls 4 cm a row (dz/dy = -4), its nearest cell 12 cm out
        cgm[0, 1, r, :] = 1.0 - 0.04 * (r - 2)
    cgm[0, 1, 1, 4] = 0.95  # the head, 5 cm out, on flat rows
    face, _ = true_face_depth([frame()], SPEC)
    frames = [frame(head_x_m=-0.005, head_y_m=0.0)]
    assert head_reading(cgm, face, frames, SPEC, window_m=0.1)[0] == pytest.approx(0.12, abs=1e-6)
    assert head_reading(cgm, face, frames, SPEC, window_m=0.1, floor_slope=1.3)[0] == pytest.approx(0.05, abs=1e-6)


def test_head_reading_rejects_bad_arguments():
    cgm = flat_maps()
    face, _ = true_face_depth([frame()], SPEC)
    with pytest.raises(FreespaceInputError, match="cgms must be"):
        head_reading(cgm[0], face, [frame()], SPEC)
    with pytest.raises(FreespaceInputError, match="reference must be"):
        head_reading(cgm, face[:, :, :3], [frame()], SPEC)
    with pytest.raises(FreespaceInputError, match="metadata for 1 maps"):
        head_reading(cgm, face, [frame(), frame()], SPEC)
    for bad in (0.0, -1.0, float("nan"), "2"):
        with pytest.raises(FreespaceInputError, match="window_m"):
            head_reading(cgm, face, [frame()], SPEC, window_m=bad)

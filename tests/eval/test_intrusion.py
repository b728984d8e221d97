import numpy as np
import pytest

from freespace.eval.intrusion import nearest_intrusion
from freespace.grid import GridSpec, collision_grid_map


def _fence_cloud(with_head: bool):
    xs = np.linspace(-0.7, 0.7, 300)
    rails = [np.stack([xs, np.full_like(xs, y), np.full_like(xs, 1.0)], 1) for y in np.linspace(-0.3, 0.3, 20)]
    pts = np.concatenate(rails)
    if with_head:
        head = np.array([[0.1, 0.0, 0.85], [0.12, 0.01, 0.80], [0.11, -0.02, 0.90]])
        pts = np.concatenate([pts, np.repeat(head, 5, axis=0)])
    return pts


def test_nearest_intruding_point_worked_by_hand():
    pts = _fence_cloud(True)
    hit = nearest_intrusion(pts, collision_grid_map(pts), GridSpec())
    assert hit is not None
    assert (hit.x, hit.y, hit.z) == pytest.approx((0.12, 0.01, 0.80))
    assert hit.distance == pytest.approx(np.sqrt(0.12**2 + 0.01**2 + 0.8**2))
    assert hit.depth_in_front == pytest.approx(0.2, abs=0.02) and hit.points == 15


def test_no_intrusion():
    pts = _fence_cloud(False)
    assert nearest_intrusion(pts, collision_grid_map(pts)) is None
    empty = np.zeros((0, 3))
    assert nearest_intrusion(empty, collision_grid_map(empty)) is None


def test_the_floor_in_front_of_the_fence_does_not_intrude():
    """A floor sloping up to the sensor below the rails (dz/dy = -3) is in front of the fence but is not a head:
    with it counted, its nearest point would be the answer."""
    pts = _fence_cloud(True)
    xs = np.linspace(-0.7, 0.7, 150)
    ys = np.linspace(0.36, 0.49, 14)
    gx, gy = np.meshgrid(xs, ys)
    floor = np.stack([gx.ravel(), gy.ravel(), (1.0 - 3.0 * (gy - 0.35)).ravel()], 1)
    cloud = np.concatenate([pts, np.repeat(floor, 3, axis=0)])
    cgm = collision_grid_map(cloud)
    hit = nearest_intrusion(cloud, cgm)
    assert (hit.x, hit.y, hit.z) == pytest.approx((0.12, 0.01, 0.80)) and hit.points == 15
    counted = nearest_intrusion(cloud, cgm, floor_slope=None)
    assert counted.y > 0.35 and counted.points > 15

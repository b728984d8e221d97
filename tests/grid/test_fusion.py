import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.grid import FusedCGM, GridSpec, LogOddsConfig, collision_grid_map
from freespace.grid.fusion import logit

SPEC = GridSpec(x_min=0, x_max=0.03, y_min=0, y_max=0.02, resolution=0.01)
A = np.array([[0.005, 0.005, 1.0]])  # cell (0, 0)
B = np.array([[0.025, 0.015, 2.0], [0.025, 0.015, 1.0]])  # cell (1, 2), two points


@pytest.mark.parametrize("backend", ["native", "reference"])
def test_log_odds_accumulate_and_clamp(backend):
    cfg = LogOddsConfig()
    m = FusedCGM(SPEC, cfg, backend=backend)
    m.integrate(A)
    m.integrate(np.concatenate([A, B]))
    assert m.frames == 2
    assert m.log_odds[0, 0] == pytest.approx(2 * cfg.hit)
    assert m.log_odds[1, 2] == pytest.approx(cfg.hit)  # once per cell and frame, not per point
    assert m.log_odds[0, 1] == 0
    for _ in range(10):
        m.integrate(A)
    assert m.log_odds[0, 0] == pytest.approx(cfg.clamp_max)
    assert m.probability[0, 0] == pytest.approx(0.97, abs=1e-6)
    cgm = m.cgm()
    assert cgm.shape == SPEC.shape and cgm.dtype == np.float32
    assert cgm[1, 1, 2] == pytest.approx(1.5)  # running mean depth of the points in the cell
    assert cgm[1, 0, 0] == pytest.approx(1.0)


def test_octomap_defaults():
    cfg = LogOddsConfig()
    assert cfg.hit == pytest.approx(logit(0.7))
    assert cfg.clamp_min == pytest.approx(-1.9924, abs=1e-3)
    assert cfg.clamp_max == pytest.approx(3.4761, abs=1e-3)


def test_per_point_and_miss():
    m = FusedCGM(SPEC, LogOddsConfig(hit=1.0, miss=-0.5, per_point=True, clamp_min=-1.0, clamp_max=5.0))
    m.integrate(B)
    assert m.log_odds[1, 2] == 2.0
    assert m.log_odds[0, 0] == -0.5
    m.integrate(B)
    m.integrate(B)
    assert m.log_odds[0, 0] == -1.0  # clamped


def test_decay_makes_a_withdrawn_head_fade():
    m = FusedCGM(SPEC, LogOddsConfig(decay=0.5))
    for _ in range(5):
        m.integrate(A)
    peak = m.log_odds[0, 0]
    for _ in range(8):
        m.integrate(np.zeros((0, 3)))
    assert m.log_odds[0, 0] < peak / 100
    # the depth channel keeps the last known mean while its weight fades
    assert m.mean_depth[0, 0] == pytest.approx(1.0)


def test_nearest_is_the_decayed_mean_of_each_frames_nearest_z():
    spec = GridSpec(x_min=0, x_max=0.02, y_min=0, y_max=0.01, z_min=0, z_max=3, resolution=0.01, cell_depth="nearest")
    m = FusedCGM(spec, LogOddsConfig(decay=0.5))
    m.integrate(np.array([[0.005, 0.005, 1.0], [0.005, 0.005, 1.4]]))  # cell 0 nearest 1.0
    m.integrate(np.array([[0.005, 0.005, 2.0], [0.015, 0.005, 0.8]]))  # cell 0 nearest 2.0, cell 1 0.8
    # cell 0: weights 0.5 (decayed) and 1 for the frames' nearest 1.0 and 2.0; cell 1: one frame
    assert m.nearest_depth[0, 0] == pytest.approx((0.5 * 1.0 + 2.0) / 1.5)
    assert m.nearest_depth[0, 1] == pytest.approx(0.8)
    np.testing.assert_array_equal(m.cgm()[1], m.nearest_depth)
    assert m.mean_depth[0, 0] == pytest.approx((0.5 * 2.4 + 2.0) / 2.0)  # the mean is still kept
    one = FusedCGM(GridSpec(cell_depth="nearest"))
    pts = np.random.default_rng(1).uniform([-0.8, -0.6, 0], [0.8, 0.6, 2.2], (5000, 3))
    one.integrate(pts)
    np.testing.assert_array_equal(one.cgm()[1], collision_grid_map(pts, GridSpec(cell_depth="nearest"))[1])


def test_single_frame_channel_one_matches_cgm():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.8, -0.6, 0], [0.8, 0.6, 2.2], (5000, 3))
    m = FusedCGM()
    m.integrate(pts)
    np.testing.assert_allclose(m.cgm()[1], collision_grid_map(pts)[1], rtol=1e-6)


def test_sensor_pose_moves_points_into_the_map_frame():
    m = FusedCGM(SPEC)
    pose = np.eye(4)
    pose[:3, 3] = [0.02, 0.01, 0.0]  # the sensor sits 2 cm right, 1 cm down in the map
    m.integrate(A, world_from_sensor=pose)
    assert m.log_odds[1, 2] > 0 and m.log_odds[0, 0] == 0


def test_posed_depth_frame_equals_posed_cloud():
    intr = PinholeIntrinsics(100.0, 100.0, 0.0, 0.0)
    depth = np.array([[1000, 0], [2500, 1000]], dtype=np.uint16)
    pose = np.eye(4)
    pose[:3, 3] = [0.01, 0.0, 0.0]
    a = FusedCGM(SPEC)
    a.integrate_depth(depth, intr, world_from_sensor=pose)
    b = FusedCGM(SPEC)
    b.integrate(np.array([[0.0, 0.0, 1.0], [0.01, 0.01, 1.0]]), world_from_sensor=pose)
    np.testing.assert_array_equal(a.cgm(), b.cgm())
    c = FusedCGM(SPEC)
    c.integrate_depth(depth, intr)
    assert c.log_odds[0, 0] > 0 and c.log_odds[1, 1] > 0


@pytest.mark.parametrize(
    "kwargs",
    [{"hit": 0.0}, {"miss": 0.1}, {"decay": 1.0}, {"decay": -0.1}, {"clamp_min": 0.5}, {"hit": float("nan")}],
)
def test_config_validation(kwargs):
    with pytest.raises(FreespaceInputError):
        LogOddsConfig(**kwargs)


def test_pose_validation():
    m = FusedCGM(SPEC)
    with pytest.raises(FreespaceInputError, match="rigid"):
        m.integrate(A, world_from_sensor=np.eye(4) * 2)
    with pytest.raises(FreespaceInputError, match="4, 4"):
        m.integrate(A, world_from_sensor=np.eye(3))

"""The mesh barn's building blocks: outward winding of the meshes, the rasteriser against hand-worked depths,
near-plane clipping and culling, and the stereo model's right-imager visibility (which agrees with the training
simulator's stereo shadow)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.synth.depth_camera import stereo_occlusion
from freespace.synth.meshbarn.mesh import Mesh, box, height_field, loft, merge, superquadric, tube
from freespace.synth.meshbarn.raster import clip_near, rasterize
from freespace.synth.meshbarn.stereo import StereoParams, measurable, right_visible, stereo_depth

SMALL = PinholeIntrinsics(100.0, 100.0, 31.5, 23.5, 64, 48)


def signed_volume(mesh: Mesh) -> float:
    """Divergence theorem: positive for a closed mesh wound outward."""
    t = mesh.vertices[mesh.faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6)


@pytest.mark.parametrize(
    ("mesh", "volume"),
    [
        (box((0.1, 0.2, 0.3), 0), 8 * 0.1 * 0.2 * 0.3),
        (superquadric((0.1, 0.2, 0.3), (1.0, 1.0), 0, rings=40, sides=60), 4 / 3 * math.pi * 0.1 * 0.2 * 0.3),
        (tube([(0, 0, 0), (1, 0, 0), (1, 1, 0)], 0.05, 0, sides=32), 2 * math.pi * 0.05**2),
        (loft(np.linspace([0, 0, 0], [0, 0, 1], 5), np.full(5, 0.1), np.full(5, 0.2), 0, sides=64), math.pi * 0.02),
    ],
)
def test_closed_meshes_are_wound_outward(mesh: Mesh, volume: float) -> None:
    assert signed_volume(mesh) == pytest.approx(volume, rel=0.03)


def test_height_field_faces_up() -> None:
    hf = height_field(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.zeros((2, 2)), np.zeros((1, 1), np.int64))
    t = hf.vertices[hf.faces]
    assert np.all(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])[:, 2] > 0)


def test_mesh_checks_its_arrays() -> None:
    with pytest.raises(FreespaceInputError, match="vertices"):
        Mesh(np.zeros((3, 2)), np.zeros((1, 3), np.int64), np.zeros(1, np.int64))
    with pytest.raises(FreespaceInputError, match="outside"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]), np.zeros(1, np.int64))


def _square(z: float, half: float, facing_camera: bool = True) -> Mesh:
    """A square at depth z, sensor frame, its two faces wound toward the camera (normal -z) or away (+z)."""
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    faces = np.array([[0, 2, 1], [0, 3, 2]]) if facing_camera else np.array([[0, 1, 2], [0, 2, 3]])
    return Mesh(v, faces, np.array([4, 4]))


def test_a_square_covers_the_pixels_whose_centres_it_holds() -> None:
    # Half width 0.1 m at 2 m: |u - cx| <= 100 * 0.1 / 2 = 5 px, the same in v.
    depth, face = rasterize(_square(2.0, 0.1), SMALL)
    us = np.arange(64)[None, :]
    vs = np.arange(48)[:, None]
    inside = (np.abs(us - 31.5) <= 5) & (np.abs(vs - 23.5) <= 5)
    assert np.array_equal(np.isfinite(depth), inside)
    assert np.allclose(depth[inside], 2.0, atol=1e-12) and set(np.unique(face[inside])) <= {0, 1}
    assert np.all(face[~inside] == -1)


def test_depth_of_a_tilted_plane_is_exact_and_the_nearest_face_wins() -> None:
    far = _square(3.0, 5.0)
    # A plane through (0, 0, 1) tilted about y: z = 1 + 0.5 x
    v = np.array([[-0.6, -0.6, 0.7], [0.6, -0.6, 1.3], [0.6, 0.6, 1.3], [-0.6, 0.6, 0.7]])
    tilted = Mesh(v, np.array([[2, 1, 0], [3, 2, 0]]), np.array([7, 7]))
    mesh = merge([far, tilted])
    depth, face = rasterize(mesh, SMALL)
    parts = mesh.parts[face]
    x = (np.arange(64)[None, :] - 31.5) / 100.0
    y = (np.arange(48)[:, None] - 23.5) / 100.0
    z = 1.0 / (1.0 - 0.5 * x) * np.ones_like(y)  # the ray (x t, y t, t) meets z = 1 + 0.5 x t at t = 1 / (1 - 0.5 x)
    hit = parts == 7
    assert hit.sum() > 1000 and np.allclose(depth[hit], z[hit], rtol=1e-9)
    assert np.allclose(depth[parts == 4], 3.0)


def test_back_faces_are_culled_only_when_asked() -> None:
    away = _square(2.0, 0.1, facing_camera=False)
    assert not np.isfinite(rasterize(away, SMALL)[0]).any()
    assert np.isfinite(rasterize(away, SMALL, cull=False)[0]).sum() == 100  # 10 x 10 pixel centres


def test_a_floor_passing_under_the_camera_is_clipped_not_dropped() -> None:
    # The floor y = 0.5 (sensor frame, y down) from z = -2 to 10, two huge faces wound toward the camera (up).
    v = np.array([[-5.0, 0.5, -2.0], [5.0, 0.5, -2.0], [5.0, 0.5, 10.0], [-5.0, 0.5, 10.0]])
    floor = Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), np.zeros(2, np.int64))
    depth, _ = rasterize(floor, SMALL)
    rows = np.arange(48) - 23.5
    below = rows > 0
    expected = 0.5 / (rows[below] / 100.0)  # y / z = (v - cy) / fy on the floor
    seen = depth[below][:, 32]
    visible = expected <= 10.0
    assert np.allclose(seen[visible], expected[visible], rtol=1e-9)
    assert not np.isfinite(depth[~below]).any()


def test_clip_near_keeps_the_front_part_and_the_winding() -> None:
    tri = np.array([[[0.0, 0.0, -1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]])
    out, ids = clip_near(tri, np.array([5]), 0.5)
    assert len(out) == 2 and ids.tolist() == [5, 5] and np.all(out[:, :, 2] >= 0.5 - 1e-12)
    normal = np.cross(tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0])
    for t in out:
        assert np.cross(t[1] - t[0], t[2] - t[0]) @ normal > 0


def test_right_visibility_shadows_the_background_left_of_a_foreground() -> None:
    d = np.full((1, 40), 5.0)  # background: 5 px of disparity
    d[0, 20:30] = 12.0  # foreground: 7 px nearer
    ok = right_visible(d, 0.5)
    assert not ok[0, :5].any()  # columns u - 5 < 0: outside the right image
    assert ok[0, 5:13].all() and not ok[0, 13:20].any()  # the shadow: 12 - 5 = 7 px left of the foreground
    assert ok[0, 20:].all()


def test_measurable_and_stereo_depth_on_a_wall() -> None:
    k = PRESETS["d435-848x480"]
    depth = np.full((k.height, k.width), 1.0)
    params = StereoParams(left_band_px=4, speckle_fraction=0.0, dropout_fraction=0.0, flying_prob=0.0)
    ok = measurable(depth, k, params)
    band = math.ceil(k.fx * 0.05 / 1.0 - 0.5)  # the disparity at 1 m: columns the right imager does not see
    assert not ok[:, : max(band, 4)].any() and ok[:, band + 1 :].all()
    z16 = stereo_depth(depth, np.zeros(depth.shape, np.int64), k, params, np.random.default_rng(0))
    z = z16[ok] / 1000.0
    assert z16.dtype == np.uint16 and np.all(z16[~ok] == 0)
    assert abs(z.mean() - 1.0) < 0.002 and 0.001 < z.std() < 0.01  # ~0.08 px of disparity is ~4 mm at 1 m
    again = stereo_depth(depth, np.zeros(depth.shape, np.int64), k, params, np.random.default_rng(0))
    assert np.array_equal(z16, again)


def test_stereo_params_refuse_nonsense() -> None:
    with pytest.raises(FreespaceInputError):
        StereoParams(min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(FreespaceInputError):
        StereoParams(speckle_fraction=1.0)
    with pytest.raises(FreespaceInputError):
        StereoParams(left_band_px=-1)


def test_right_visibility_agrees_with_the_training_simulators_stereo_shadow() -> None:
    k = PRESETS["d435-848x480"]
    rng = np.random.default_rng(3)
    depth = np.full((k.height, k.width), 2.5)
    for _ in range(12):  # boxes at random depths in front of a wall
        v0, u0 = rng.integers(0, k.height - 60), rng.integers(0, k.width - 80)
        depth[v0 : v0 + rng.integers(10, 60), u0 : u0 + rng.integers(10, 80)] = rng.uniform(0.4, 2.0)
    fb = k.fx * 0.05
    ours = right_visible(fb / depth, 0.5)
    theirs = ~stereo_occlusion(depth, k.fx, 0.05)
    assert np.mean(ours == theirs) > 0.995

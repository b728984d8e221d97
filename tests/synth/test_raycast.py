"""Ray casting against cases worked by hand (sensor frame, metres: x right, y down, z forward)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.camera import PRESETS, PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.synth.fence import fence_scene
from freespace.synth.raycast import (
    Box,
    Cylinder,
    Ellipsoid,
    Plane,
    Scene,
    axis_angle,
    cast_rays,
    frame_from_axis,
    pixel_rays,
    render_scene,
    render_scene_ids,
)

# 21 x 21 pixels, principal point on the centre pixel (10, 10): its ray is exactly (0, 0, 1).
K = PinholeIntrinsics(fx=100.0, fy=100.0, cx=10.0, cy=10.0, width=21, height=21)
C = (10, 10)  # (v, u) of the centre pixel


def render(*prims: object) -> np.ndarray:
    return render_scene(Scene(primitives=prims), K)  # type: ignore[arg-type]


def test_pixel_rays_follow_the_intrinsics_convention() -> None:
    rays = pixel_rays(K)
    assert rays.shape == (21, 21, 3) and rays.dtype == np.float64
    np.testing.assert_array_equal(rays[C], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(rays[0, 20], [(20 - 10) / 100, (0 - 10) / 100, 1.0])  # (v=0, u=20)


def test_plane_facing_the_camera_gives_its_depth_everywhere() -> None:
    depth = render(Plane(point=(0.0, 0.0, 1.0), normal=(0.0, 0.0, 1.0)))
    assert depth.shape == (21, 21) and depth.dtype == np.float64
    np.testing.assert_array_equal(depth, 1.0)  # z, not the ray length


def test_tilted_plane_depth_per_row() -> None:
    # Plane y + z = 2: a ray (a, b, 1) meets it at t (b + 1) = 2.
    depth = render(Plane(point=(0.0, 0.0, 2.0), normal=(0.0, 1.0, 1.0)))
    b = (np.arange(21) - 10) / 100
    np.testing.assert_allclose(depth, np.broadcast_to((2 / (1 + b))[:, None], (21, 21)), rtol=1e-12)


def test_planes_behind_or_through_the_camera_are_not_seen() -> None:
    assert np.all(np.isinf(render(Plane(point=(0.0, 0.0, -1.0), normal=(0.0, 0.0, 1.0)))))
    assert np.all(np.isinf(render(Plane(point=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0)))))


def test_sphere_straight_ahead() -> None:
    depth = render(Ellipsoid.sphere((0.0, 0.0, 2.0), 0.1))
    assert depth[C] == pytest.approx(1.9, abs=1e-12)  # centre_z - r
    # Pixel u = 11: ray (0.01, 0, 1); |t d - c|^2 = r^2 -> t^2 (1 + a^2) - 4 t + 4 - r^2 = 0, nearer root.
    a2 = 0.01**2
    expected = (2 - math.sqrt(4 - (1 + a2) * (4 - 0.01))) / (1 + a2)
    assert depth[10, 11] == pytest.approx(expected, abs=1e-12)
    # At u = 20 the ray passes 2 * 0.1 / sqrt(1.01) = 0.199 m from the centre: a miss.
    assert np.isinf(depth[10, 20]) and np.isinf(depth[0, 0])


def test_camera_inside_a_sphere_sees_its_far_side() -> None:
    depth = render(Ellipsoid.sphere((0.0, 0.0, 0.0), 1.0))
    assert depth[C] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.isfinite(depth))


def test_sphere_behind_the_camera_is_not_seen() -> None:
    assert np.all(np.isinf(render(Ellipsoid.sphere((0.0, 0.0, -2.0), 0.5))))


def test_ellipsoid_radii_and_rotation() -> None:
    e = Ellipsoid(center=(0.0, 0.0, 2.0), radii=(0.2, 0.3, 0.5))
    assert render(e)[C] == pytest.approx(1.5, abs=1e-12)
    quarter = axis_angle((0, 1, 0), math.pi / 2)
    turned = Ellipsoid(center=(0.0, 0.0, 2.0), radii=(0.2, 0.3, 0.5), rotation=quarter)
    assert render(turned)[C] == pytest.approx(1.8, abs=1e-12)  # the 0.2 m semi-axis now points along z


def test_box_front_face() -> None:
    depth = render(Box(center=(0.0, 0.0, 2.0), half_size=(0.5, 0.5, 0.5)))
    np.testing.assert_array_equal(depth, 1.5)  # |x| <= 0.1 * 1.5 < 0.5: every pixel sees the front face


def test_box_turned_45_degrees_shows_its_edge() -> None:
    box = Box(center=(0.0, 0.0, 2.0), half_size=(0.5, 0.5, 0.5), rotation=axis_angle((0, 1, 0), math.pi / 4))
    depth = render(box)
    assert depth[C] == pytest.approx(2 - 0.5 * math.sqrt(2), abs=1e-12)
    assert depth[10, 15] > depth[C]  # faces recede from the edge


def test_box_off_to_the_side_and_camera_inside() -> None:
    assert np.all(np.isinf(render(Box(center=(5.0, 0.0, 2.0), half_size=(0.5, 0.5, 0.5)))))
    inside = render(Box(center=(0.0, 0.0, 0.0), half_size=(1.0, 1.0, 3.0)))
    np.testing.assert_array_equal(inside, 3.0)  # the far face, z = 3


def test_cylinder_side_and_cap() -> None:
    rail = Cylinder(center=(0.0, 0.0, 2.0), radius=0.25, half_length=1.0, rotation=frame_from_axis((1, 0, 0)))
    depth = render(rail)
    assert depth[C] == pytest.approx(1.75, abs=1e-12)
    # Row v = 15: ray (0, 0.05, 1) against the circle y^2 + (z - 2)^2 = r^2 in the y-z plane.
    b2 = 0.05**2
    expected = (2 - math.sqrt(4 - (1 + b2) * (4 - 0.0625))) / (1 + b2)
    assert depth[15, 10] == pytest.approx(expected, abs=1e-12)
    cap = render(Cylinder.between((0.0, 0.0, 1.5), (0.0, 0.0, 2.5), 0.25))
    assert cap[C] == pytest.approx(1.5, abs=1e-12)
    np.testing.assert_allclose(cap, 1.5)  # the cap disc (r 0.25) covers the whole 0.2 x 0.2 m view at 1.5 m


def test_short_cylinder_missed_beside_it() -> None:
    depth = render(Cylinder.between((0.0, -0.05, 1.0), (0.0, 0.05, 1.0), 0.01))  # a 1 cm pin, vertical
    assert depth[C] == pytest.approx(0.99, abs=1e-12)
    assert np.isinf(depth[10, 12])  # x = 0.02 m at z = 1: beside the pin


def test_nearest_primitive_wins_and_ids_name_it() -> None:
    scene = Scene(
        primitives=(Plane((0.0, 0.0, 3.0), (0.0, 0.0, 1.0)), Ellipsoid.sphere((0.0, 0.0, 2.0), 0.1)),
        names=("wall", "ball"),
    )
    depth, ids = render_scene_ids(scene, K)
    assert ids.dtype == np.int16
    assert depth[C] == pytest.approx(1.9) and ids[C] == 1
    assert depth[0, 0] == 3.0 and ids[0, 0] == 0
    t, index = cast_rays(scene.primitives, pixel_rays(K).reshape(-1, 3))
    np.testing.assert_array_equal(t.reshape(21, 21), depth)
    np.testing.assert_array_equal(index.reshape(21, 21), ids)
    assert np.all(render_scene_ids(Scene(primitives=()), K)[1] == -1)


def test_windowed_rendering_matches_casting_every_ray() -> None:
    k = PRESETS["d435-848x480"].scaled(0.25)  # 212 x 120
    rays = pixel_rays(k).reshape(-1, 3)
    for seed in (0, 5):
        scene = fence_scene(seed, head=True)
        depth, ids = render_scene_ids(scene, k)
        t, index = cast_rays(scene.primitives, rays)
        t = t.reshape(depth.shape)
        hit = np.isfinite(depth)
        np.testing.assert_array_equal(hit, np.isfinite(t))
        np.testing.assert_allclose(depth[hit], t[hit], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(ids, index.reshape(depth.shape))


def test_support_is_the_extent_along_a_direction() -> None:
    box = Box(center=(1.0, 2.0, 3.0), half_size=(0.1, 0.2, 0.3))
    assert box.support(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.1)
    assert -box.support(np.array([0.0, 0.0, -1.0])) == pytest.approx(2.7)
    rod = Cylinder.between((0.0, 0.0, 1.0), (0.0, 0.0, 3.0), 0.5)
    assert rod.support(np.array([0.0, 0.0, 1.0])) == pytest.approx(3.0)
    assert rod.support(np.array([1.0, 0.0, 0.0])) == pytest.approx(0.5)
    assert math.isinf(Plane((0.0, 0.0, 1.0), (0.0, 0.0, 1.0)).support(np.array([1.0, 0.0, 0.0])))


@pytest.mark.parametrize(
    "make",
    [
        lambda: Box(center=(0, 0, 1), half_size=(0.1, -0.1, 0.1)),
        lambda: Box(center=(0, 0, 1), half_size=(0.1, 0.1, 0.1), rotation=np.diag([1.0, 1.0, 2.0])),
        lambda: Box(center=(0, 0, 1), half_size=(0.1, 0.1, 0.1), rotation=np.diag([1.0, 1.0, -1.0])),
        lambda: Ellipsoid(center=(0, 0, math.nan), radii=(0.1, 0.1, 0.1)),
        lambda: Ellipsoid.sphere((0, 0, 1), 0.0),
        lambda: Cylinder.between((0, 0, 1), (0, 0, 1), 0.1),
        lambda: Cylinder(center=(0, 0, 1), radius=0.1, half_length=-1.0),
        lambda: Plane(point=(0, 0, 1), normal=(0, 0, 0)),
        lambda: Plane(point=(0, 0), normal=(0, 0, 1)),
        lambda: Scene(primitives=("not a primitive",)),  # type: ignore[arg-type]
        lambda: Scene(primitives=(Plane((0, 0, 1), (0, 0, 1)),), names=("a", "b")),
    ],
)
def test_bad_primitives_are_refused(make: object) -> None:
    with pytest.raises(FreespaceInputError):
        make()  # type: ignore[operator]


def test_render_needs_an_image_size_and_a_scene() -> None:
    scene = Scene(primitives=(Plane((0, 0, 1), (0, 0, 1)),))
    with pytest.raises(FreespaceInputError, match="image size"):
        render_scene(scene, PinholeIntrinsics(100.0, 100.0, 10.0, 10.0))
    with pytest.raises(FreespaceInputError, match="Scene"):
        render_scene([Plane((0, 0, 1), (0, 0, 1))], K)  # type: ignore[arg-type]
    with pytest.raises(FreespaceInputError, match=r"\(N, 3\)"):
        cast_rays(scene.primitives, np.ones((4, 2)))


def test_scene_info_is_read_only() -> None:
    scene = Scene(primitives=(), info={"a": 1.0})
    with pytest.raises(TypeError):
        scene.info["a"] = 2.0  # type: ignore[index]

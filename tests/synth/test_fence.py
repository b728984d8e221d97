"""Procedural feed-fence scenes: determinism, geometry, and what the CGM sees in front of the fence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, depth_to_cgm
from freespace.synth.depth_camera import D435Config, render_depth
from freespace.synth.fence import FenceConfig, fence_face_z, fence_scene
from freespace.synth.raycast import Scene, render_scene, render_scene_ids

CFG = D435Config()
K = CFG.intrinsics
SPEC = GridSpec()
SEEDS = (0, 1, 2, 3)
#: Only quantisation (1 mm): what the geometry alone puts where.
EXACT = D435Config(subpixel=0.0, edge_dropout_prob=0.0, dropout_fraction=0.0)


def in_front_of_face(scene: Scene, depth: np.ndarray, min_points: int = 1) -> np.ndarray:
    """(H, W) metres by which each CGM cell's mean depth is nearer than the fence face; -inf when empty."""
    count, mean_z = depth_to_cgm(depth, K, SPEC)
    xs, _ = SPEC.cell_centers()
    face = fence_face_z(scene, xs)[None, :]  # (1, W): the face is vertical
    return np.where(count >= min_points, face - mean_z, -np.inf)


def shot(scene: Scene, cfg: D435Config = CFG, seed: int = 0) -> np.ndarray:
    return render_depth(render_scene(scene, K), cfg, np.random.default_rng(seed))


def test_scene_contents_and_info() -> None:
    scene = fence_scene(0, head=True)
    assert {
        "floor",
        "back_wall",
        "post",
        "rail_top",
        "rail_neck",
        "rail_bottom",
        "skull",
        "muzzle",
        "neck",
        "body",
    } == set(scene.names)
    assert 10 <= len(scene.primitives) <= 20
    for seed in range(20):
        info = fence_scene(seed, head=True).info
        assert 0.4 <= info["fence_distance_m"] <= 1.5
        assert abs(info["fence_yaw_rad"]) <= math.radians(10.0)
        assert 0.05 <= info["head_protrusion_m"] <= 0.30
        assert info["head"] == 1.0
        behind = fence_scene(seed, head=False).info
        gap = -behind["head_protrusion_m"] - behind["fence_back_m"]  # fence back to the nearest cow point
        assert 0.05 <= gap <= 0.30
        assert behind["head_min_z_m"] > behind["fence_distance_m"] - 0.5  # behind the face, yaw aside


def test_same_seed_same_scene_and_bytes() -> None:
    a, b = fence_scene(7, head=True), fence_scene(7, head=True)
    assert a == b
    assert render_scene(a, K).tobytes() == render_scene(b, K).tobytes()
    assert shot(a, seed=3).tobytes() == shot(b, seed=3).tobytes()
    other = fence_scene(8, head=True)
    assert render_scene(other, K).tobytes() != render_scene(a, K).tobytes()


def test_head_flag_keeps_the_fence() -> None:
    front, back = fence_scene(4, head=True), fence_scene(4, head=False)
    cow = {"skull", "muzzle", "neck", "body"}

    def fence(scene: Scene) -> list[object]:
        return [p for p, n in zip(scene.primitives, scene.names, strict=True) if n not in cow]

    assert fence(front) == fence(back)
    assert front.info["fence_distance_m"] == back.info["fence_distance_m"]


def test_fence_parts_lie_behind_the_face_and_the_floor_below() -> None:
    for seed in SEEDS:
        scene = fence_scene(seed, head=False)
        depth, ids = render_scene_ids(scene, K)
        v, u = np.mgrid[0 : K.height, 0 : K.width]
        x = depth * (u - K.cx) / K.fx
        names = np.array(scene.names)
        parts = ["post", "rail_top", "rail_neck", "rail_bottom"]
        on_fence = (ids >= 0) & np.isin(names[np.maximum(ids, 0)], parts)
        assert on_fence.any()
        gap = depth[on_fence] - fence_face_z(scene, x[on_fence])  # metres behind the face along z
        assert gap.min() >= -1e-9
        assert gap.max() <= scene.info["fence_back_m"] / math.cos(scene.info["fence_yaw_rad"]) + 0.05
        floor = ids == scene.names.index("floor")
        assert floor.any() and np.all(v[floor] > K.cy)  # y down: the floor is in the lower half of the image


def test_head_through_the_fence_is_seen_in_front_of_it() -> None:
    for seed in SEEDS:
        scene = fence_scene(seed, head=True)
        near = in_front_of_face(scene, shot(scene, seed=seed), min_points=3) > 0.04
        assert near.sum() >= 5, f"seed {seed}: {near.sum()} cells with the head 4 cm in front of the fence"


def test_head_behind_the_fence_puts_nothing_in_front_of_it() -> None:
    for seed in SEEDS:
        scene = fence_scene(seed, head=False)
        # The same detector as above finds nothing...
        margin = in_front_of_face(scene, shot(scene, seed=seed), min_points=3)
        assert not np.any(margin > 0.04), f"seed {seed}: {margin.max():.3f} m in front"
        # ...and without noise no cell is even 1 cm in front of the face (1 mm rounding is all there is).
        assert in_front_of_face(scene, shot(scene, EXACT, seed)).max() < 0.01, f"seed {seed}"


def test_the_check_can_fail() -> None:
    scene = fence_scene(0, head=True)
    assert in_front_of_face(scene, shot(scene, EXACT)).max() > 0.04


def test_config_ranges_are_used() -> None:
    fixed = FenceConfig(distance_m=(1.0, 1.0), yaw_deg=(0.0, 0.0), protrusion_m=(0.2, 0.2))
    info = fence_scene(1, head=True, config=fixed).info
    assert info["fence_distance_m"] == 1.0 and info["fence_yaw_rad"] == 0.0
    assert info["head_protrusion_m"] == pytest.approx(0.2)
    assert info["head_min_z_m"] == pytest.approx(0.8, abs=1e-9)  # no yaw: the face is z = 1


@pytest.mark.parametrize(
    "call",
    [
        lambda: fence_scene(-1, head=True),
        lambda: fence_scene(1.5, head=True),  # type: ignore[arg-type]
        lambda: fence_scene(True, head=True),
        lambda: fence_scene(1, head=1),  # type: ignore[arg-type]
        lambda: fence_scene(1, head=True, config=None),  # type: ignore[arg-type]
        lambda: FenceConfig(distance_m=(1.5, 0.4)),
        lambda: FenceConfig(distance_m=(0.0, 1.0)),
        lambda: FenceConfig(yaw_deg=(-60.0, 0.0)),
        lambda: FenceConfig(protrusion_m=(0.1, 0.5)),  # the head would reach the camera at 0.4 m
        lambda: FenceConfig(behind_m=0.1),  # type: ignore[arg-type]
        lambda: fence_face_z(Scene(primitives=()), 0.0),
    ],
)
def test_bad_arguments_are_refused(call: object) -> None:
    with pytest.raises(FreespaceInputError):
        call()  # type: ignore[operator]

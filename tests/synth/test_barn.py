"""Barn scenes: hand-made layouts checked by hand, the label rule, random frames, determinism, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.grid import GridSpec, depth_to_cgm
from freespace.synth import barn
from freespace.synth.barn import (
    CLASSES,
    FENCE_KINDS,
    BarnConfig,
    BarnLayout,
    Cow,
    Fence,
    barn_frame,
    barn_scene,
    face_depth,
    measurable,
    protrusion,
    set_back_fence,
    visible_protrusion,
)
from freespace.synth.depth_camera import D435Config, render_depth
from freespace.synth.raycast import Scene, render_scene_ids

CAMERA = D435Config()
K = CAMERA.intrinsics
SPEC = GridSpec()
#: Only quantisation (1 mm): what the geometry alone puts where.
EXACT = D435Config(subpixel=0.0, edge_dropout_prob=0.0, dropout_fraction=0.0)


def nearer_than_face(scene: Scene, depth: np.ndarray) -> np.ndarray:
    """(H, W) metres by which each CGM cell's mean depth is nearer than the fence face; -inf where empty."""
    count, mean_z = depth_to_cgm(depth, K, SPEC)
    xs, ys = SPEC.cell_centers()
    return np.where(count > 0, face_depth(scene, xs[None, :], ys[:, None]) - mean_z, -np.inf)


def look(layout: BarnLayout) -> tuple[Scene, np.ndarray, object]:
    """Scene, noise-free z16 depth and what the label rule sees."""
    scene = barn_scene(layout, K)
    ideal, ids = render_scene_ids(scene, K)
    depth = render_depth(ideal, EXACT, np.random.default_rng(0))
    return scene, depth, visible_protrusion(scene, ideal, ids, K)


#: A fence 1 m ahead, the sensor square to it at 0.8 m above the floor.
SQUARE = BarnLayout(distance_m=1.0, yaw_deg=0.0, pitch_deg=0.0, sensor_height_m=0.8)


def test_head_through_by_10_cm_is_a_collision() -> None:
    layout = BarnLayout(distance_m=1.0, sensor_height_m=0.8, cows=(Cow(x_m=0.0, height_m=0.8, protrusion_m=0.10),))
    scene, depth, seen = look(layout)
    assert scene.info["protrusion_all_m"] == pytest.approx(0.10, abs=1e-9)
    # Square to the fence the face is the plane z = 1 m.
    assert face_depth(scene, np.array([-0.5, 0.3]), np.array([0.2, -0.4])) == pytest.approx([1.0, 1.0])
    assert seen.label == 1 and seen.pixels > 100
    assert seen.protrusion_m == pytest.approx(0.10, abs=0.002)  # a pixel lands within 2 mm of the tip
    assert seen.point_m[2] == pytest.approx(0.90, abs=0.002)
    near = nearer_than_face(scene, depth)
    assert (near >= 0.04).sum() >= 5
    assert near.max() == pytest.approx(0.10, abs=0.01)  # a cell's mean depth, 1 cm cells


def test_head_3_cm_out_is_no_collision() -> None:
    layout = BarnLayout(distance_m=1.0, sensor_height_m=0.8, cows=(Cow(x_m=0.1, height_m=0.75, protrusion_m=0.03),))
    scene, depth, seen = look(layout)
    assert seen.label == 0 and seen.pixels == 0
    assert seen.protrusion_m == pytest.approx(0.03, abs=0.002)
    assert nearer_than_face(scene, depth).max() < 0.035  # 1 mm quantisation on top of 3 cm


def test_feed_in_front_of_the_fence_is_no_collision() -> None:
    feed = (barn.FeedPile(x_m=0.0, z_m=-0.3, radii_m=(0.5, 0.25, 0.2), sink=0.0),)
    layout = BarnLayout(distance_m=1.2, sensor_height_m=0.5, pitch_deg=10.0, feed=feed)
    scene, depth, seen = look(layout)
    assert scene.info["feed_protrusion_m"] > 0.4  # the heap is half a metre in front of the face...
    assert (nearer_than_face(scene, depth) >= 0.04).sum() > 500  # ...and the CGM sees it there...
    assert seen.label == 0 and seen.protrusion_m is None  # ...but it is feed, not a cow
    assert not math.isfinite(scene.info["protrusion_all_m"])


def test_head_through_outside_the_view_is_not_a_visible_collision() -> None:
    layout = BarnLayout(distance_m=1.0, cows=(Cow(x_m=1.6, height_m=0.8, protrusion_m=0.10),))
    scene, _, seen = look(layout)
    assert scene.info["protrusion_all_m"] == pytest.approx(0.10, abs=1e-9)  # through the fence...
    assert seen.label == 0 and seen.pixels == 0  # ...where the sensor does not see it


def test_label_comes_from_the_geometry_not_the_parameter() -> None:
    cow = Cow(x_m=0.0, height_m=0.8, protrusion_m=0.10)
    _, _, seen = look(BarnLayout(distance_m=1.0, cows=(cow,)))
    assert seen.label == 1
    # The same head moved out of the label region (y >= 0.5 m below the optical axis) is not a collision.
    _, _, low = look(
        BarnLayout(distance_m=1.0, sensor_height_m=1.45, cows=(Cow(x_m=0.0, height_m=0.6, protrusion_m=0.10),))
    )
    assert low.label == 0
    # A smaller region or a higher threshold changes the label of the same render.
    scene = barn_scene(BarnLayout(distance_m=1.0, cows=(cow,)), K)
    ideal, ids = render_scene_ids(scene, K)
    assert visible_protrusion(scene, ideal, ids, K, threshold_m=0.11).label == 0
    tiny = GridSpec(x_min=0.5, x_max=0.6, y_min=-0.5, y_max=-0.4, resolution=0.01)
    assert visible_protrusion(scene, ideal, ids, K, region=tiny).label == 0


def test_what_the_stereo_pair_cannot_measure_is_no_collision() -> None:
    # The tip 10 cm out at the left image border, where the right imager does not see (the D435's left band).
    cow = Cow(x_m=-0.62, height_m=0.8, protrusion_m=0.10, head_yaw_deg=-20.0)
    layout = BarnLayout(distance_m=0.7, sensor_height_m=0.8, cows=(cow,))
    scene = barn_scene(layout, K)
    ideal, ids = render_scene_ids(scene, K)
    everything = visible_protrusion(scene, ideal, ids, K)
    assert everything.label == 1 and everything.point_m[0] / everything.point_m[2] * K.fx + K.cx < 40
    band = visible_protrusion(scene, ideal, ids, K, valid=measurable(ideal, CAMERA))
    assert band.label == 0 and band.protrusion_m < everything.protrusion_m
    # The mask is what the D435 model drops deterministically: no valid z16 pixel outside it.
    depth = render_depth(ideal, CAMERA, np.random.default_rng(0))
    assert not np.any((depth > 0) & ~measurable(ideal, CAMERA))
    # Fewer pixels than min_pixels is no collision either.
    assert visible_protrusion(scene, ideal, ids, K, min_pixels=everything.pixels + 1).label == 0


def test_yaw_and_pitch_move_the_face_plane() -> None:
    layout = BarnLayout(distance_m=1.0, yaw_deg=10.0, pitch_deg=20.0, sensor_height_m=1.0)
    scene = barn_scene(layout, K)
    assert face_depth(scene, 0.0, 0.0) == pytest.approx(1.0)  # the optical axis meets the face at 1 m
    # Perpendicular distance over n_z: a point 0.1 m in front of the face along its normal.
    n = np.array([scene.info[k] for k in ("face_nx", "face_ny", "face_nz")])
    point = np.array([[0.0, 0.0, 1.0]]) - 0.1 * n
    nz = math.cos(math.radians(10.0)) * math.cos(math.radians(20.0))
    assert protrusion(scene, point) == pytest.approx([0.1 / nz])
    # Every fence pixel lies between the face and the fence's back.
    ideal, ids = render_scene_ids(scene, K)
    names = np.array(scene.names)
    v, u = np.nonzero((ids >= 0) & np.isin(names[np.maximum(ids, 0)], ["post", "rail", "curb", "bar"]))
    z = ideal[v, u]
    pts = np.stack([z * (u - K.cx) / K.fx, z * (v - K.cy) / K.fy, z], axis=1)
    delta = protrusion(scene, pts)
    assert delta.size > 1000 and delta.max() <= 1e-9
    assert delta.min() >= -scene.info["fence_back_m"] / nz - 1e-9


def test_fence_kinds_build() -> None:
    for fence in (
        Fence(),
        Fence(kind="neck_rail", rail_heights_m=(1.2,), post_spacing_m=2.5, curb_height_m=0.4),
        Fence(kind="headlock", rail_heights_m=(0.5, 1.3), post_spacing_m=2.04, stall_width_m=0.68),
    ):
        scene = barn_scene(BarnLayout(fence=fence, cows=(Cow(x_m=fence.head_x(0.0, 0.8), protrusion_m=-0.1),)), K)
        assert {"floor", "back_wall", "post", "rail"} <= set(scene.names)
        assert ("bar" in scene.names) == (fence.kind == "headlock")
        assert ("curb" in scene.names) == (fence.curb_height_m > 0)
        assert scene.info["protrusion_all_m"] == pytest.approx(-0.1, abs=1e-9)
    lock = Fence(
        kind="headlock", rail_heights_m=(0.5, 1.3), stall_width_m=0.7, stall_phase_m=0.1, lock_width_m=(0.2, 0.3)
    )
    assert lock.head_x(0.4, 0.5) == pytest.approx(0.1 + 0.1)  # nearest opening centre at the bottom rail
    assert lock.head_x(0.7, 0.5) == pytest.approx(0.1 + 0.7 + 0.1)
    assert lock.head_x(0.4, 1.3) == pytest.approx(0.1 + 0.15)  # wider at the top


@pytest.mark.parametrize("collision", [True, False])
def test_random_frames_have_the_class_asked_for(collision: bool) -> None:
    for seed in range(4):
        frame = barn_frame(seed, collision)
        m = frame.metadata
        assert frame.label == int(collision) == m["label"] and m["class"] == CLASSES[frame.label]
        assert frame.depth.shape == (480, 848) and frame.depth.dtype == np.uint16
        assert m["fence_kind"] in FENCE_KINDS and 0.4 <= m["fence_distance_m"] <= 1.5
        assert 0 <= m["n_cows"] <= 3 and m["seed"] == seed
        # The label is the rule applied to the scene's geometry, recomputed here.
        ideal, ids = render_scene_ids(frame.scene, K)
        again = visible_protrusion(frame.scene, ideal, ids, K, valid=measurable(ideal, frame.camera))
        assert again.label == frame.label and again.protrusion_m == m["protrusion_m"]
        if collision:
            assert m["protrusion_m"] >= 0.05 and m["collision_pixels"] > 0 and m["n_cows"] >= 1
            assert SPEC.x_min <= m["head_x_m"] < SPEC.x_max and SPEC.y_min <= m["head_y_m"] < SPEC.y_max
        else:
            assert m["protrusion_all_m"] is None or m["protrusion_all_m"] < 0.05  # nowhere, seen or not
            assert m["collision_pixels"] == 0


def test_collision_frames_show_the_head_in_front_of_the_fence() -> None:
    for seed in range(3):
        frame = barn_frame(seed, True)
        assert (nearer_than_face(frame.scene, frame.depth) >= 0.04).sum() >= 5, f"seed {seed}"


def test_hard_cases_lie_near_the_threshold() -> None:
    config = BarnConfig(hard_fraction=1.0)
    for seed in range(3):
        neg = barn_frame(seed, False, config).metadata
        assert neg["hard_case"] and -0.01 <= neg["protrusion_m"] < 0.05
        pos = barn_frame(seed, True, config).metadata
        assert pos["hard_case"] and 0.05 <= pos["protrusion_m"] <= 0.0701


def test_same_seed_same_bytes_other_seed_other_frame() -> None:
    a, b = barn_frame(11, True), barn_frame(11, True)
    assert a.depth.tobytes() == b.depth.tobytes() and a.metadata == b.metadata and a.scene == b.scene
    assert barn_scene(a.layout, K) == a.scene
    assert barn_frame(12, True).depth.tobytes() != a.depth.tobytes()
    assert barn_frame(11, False).depth.tobytes() != a.depth.tobytes()


def test_config_ranges_are_used() -> None:
    config = BarnConfig(
        fence_kinds=("neck_rail",),
        distance_m=(0.8, 0.8),
        yaw_deg=(5.0, 5.0),
        pitch_deg=(0.0, 0.0),
        max_cows=1,
        feed_probability=0.0,
        subpixel=(0.07, 0.07),
    )
    m = barn_frame(3, True, config).metadata
    assert m["fence_kind"] == "neck_rail" and m["fence_distance_m"] == 0.8 and m["yaw_deg"] == 5.0
    assert m["n_cows"] == 1 and not m["feed"] and m["subpixel"] == 0.07


def test_set_back_rails_stand_behind_the_face_the_posts_on_it() -> None:
    flush, back = Fence(), Fence(setback_m=(0.0, 0.04, 0.0))
    assert back.back_m == pytest.approx(flush.back_m + 0.04 - (flush.post_size_m[1] - 2 * flush.rail_radius_m))
    ahead = {}
    for name, fence in (("flush", flush), ("back", back)):
        scene, depth, _ = look(dataclasses.replace(SQUARE, fence=fence))
        ahead[name] = nearer_than_face(scene, depth)
    for a in ahead.values():
        assert a.max() < 0.002  # nothing stands in front of the face: the posts are on it
    near = {k: int(((a > -0.01) & np.isfinite(a)).sum()) for k, a in ahead.items()}
    rails = {k: int(((a < -0.035) & (a > -0.05)).sum()) for k, a in ahead.items()}
    assert near["back"] < 0.7 * near["flush"] and rails["back"] > 2 * rails["flush"]


def test_setback_draws_keep_one_kind_of_part_on_the_face() -> None:
    fence = Fence(kind="headlock", rail_heights_m=(0.5, 1.3), post_spacing_m=2.04, stall_width_m=0.68)
    rng = np.random.default_rng(3)
    assert set_back_fence(rng, fence, (0.0, 0.0)) is fence
    assert rng.random() == np.random.default_rng(3).random()  # flush: nothing drawn
    for seed in range(20):
        for f in (fence, Fence()):
            out = set_back_fence(np.random.default_rng(seed), f, (0.02, 0.08))
            backs = out.setback_m[: 3 if f.kind == "headlock" else 2]
            assert min(backs) == 0 and max(backs) <= 0.08 and (f.kind == "headlock" or out.setback_m[2] == 0)
    cfg = BarnConfig(fence_setback_m=(0.02, 0.08))
    m = barn_frame(5, True, cfg).metadata
    assert min(m["fence_setbacks_m"]) == 0 and 0 < max(m["fence_setbacks_m"]) <= 0.08
    assert "fence_setbacks_m" not in barn_frame(5, True, BarnConfig()).metadata
    assert "fence_setback_m" not in BarnConfig().to_dict() and cfg.to_dict()["fence_setback_m"] == [0.02, 0.08]


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: Fence(setback_m=(0.01, 0.02, 0.0)), "must stand at the front face"),
        (lambda: Fence(setback_m=(0.0, -0.01, 0.0)), r"setback_m must lie in \[0, 0.15\]"),
        (lambda: Fence(setback_m=(float("nan"), 0.0, 0.0)), "Fence.setback_m must be finite"),
        (lambda: Fence(setback_m=(0.0, 0.0)), "must be 3 numbers"),
        (lambda: BarnConfig(fence_setback_m=(0.0, 0.3)), "fence_setback_m must lie in"),
    ],
)
def test_bad_setbacks_are_refused(build: object, match: str) -> None:
    with pytest.raises(FreespaceInputError, match=match):
        build()  # type: ignore[operator]


def test_fence_alone() -> None:
    m = barn_frame(2, False, BarnConfig(max_cows=0, hard_fraction=1.0)).metadata
    assert m["n_cows"] == 0 and m["protrusion_m"] is None and m["protrusion_all_m"] is None and not m["hard_case"]


def test_impossible_class_gives_up() -> None:
    # At 0.45 m no head can come 5 cm out and stay beyond 0.38 m from the sensor.
    config = BarnConfig(distance_m=(0.45, 0.45), min_head_depth_m=0.38, max_tries=3)
    with pytest.raises(FreespaceInputError, match="no collision scene in 3 draws"):
        barn_frame(0, True, config)


@pytest.mark.parametrize(
    "call",
    [
        lambda: barn_frame(-1, True),
        lambda: barn_frame(1.5, True),  # type: ignore[arg-type]
        lambda: barn_frame(True, True),
        lambda: barn_frame(1, 1),  # type: ignore[arg-type]
        lambda: barn_frame(1, True, config=None),  # type: ignore[arg-type]
        lambda: barn_frame(1, True, BarnConfig(max_cows=0)),
        lambda: BarnConfig(through_m=(0.03, 0.2)),  # a "through" head below the threshold
        lambda: BarnConfig(slight_m=(0.0, 0.06)),
        lambda: BarnConfig(distance_m=(1.5, 0.4)),
        lambda: BarnConfig(fence_kinds=("barbed_wire",)),
        lambda: BarnConfig(pitch_deg=(-60.0, 0.0)),
        lambda: Fence(kind="neck_rail", rail_heights_m=(0.4, 1.2)),
        lambda: Fence(rail_heights_m=(1.2, 0.4, 1.4)),
        lambda: Cow(scale=0.0),
        lambda: Cow(skull_m=(0.1, -0.1, 0.2)),
        lambda: barn.FeedPile(sink=1.0),
        lambda: BarnLayout(distance_m=0.05),
        lambda: BarnLayout(cows=(barn.FeedPile(),)),  # type: ignore[arg-type]
        lambda: barn_scene(None),  # type: ignore[arg-type]
        lambda: face_depth(Scene(primitives=()), 0.0, 0.0),
        lambda: protrusion(barn_scene(SQUARE), np.zeros((2, 2))),
    ],
)
def test_bad_arguments_are_refused(call: object) -> None:
    with pytest.raises(FreespaceInputError):
        call()  # type: ignore[operator]

"""Scene families of the barn simulator: selection, each family's parameters, labels, determinism, hold-outs."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.synth.barn import (
    BarnConfig,
    BarnLayout,
    Clutter,
    Cow,
    FeedPile,
    Fence,
    Floor,
    barn_frame,
    barn_scene,
    measurable,
    visible_protrusion,
    wet_mask,
)
from freespace.synth.barn_families import (
    FAMILY_AXES,
    all_families,
    check_families,
    describe,
    parse_families,
)
from freespace.synth.depth_camera import D435Config
from freespace.synth.raycast import render_scene_ids

K = D435Config().intrinsics


def only(axis: str, family: str) -> BarnConfig:
    return BarnConfig(families={**all_families(), axis: (family,)})


def test_parse_families_all_restrict_hold_out_and_classic() -> None:
    assert parse_families(None) is None
    assert parse_families(["classic"]) is None
    assert parse_families(["all"]) == all_families()
    chosen = parse_families(["fence=cable,headlock", "sensor=noisy"])
    assert chosen is not None
    assert chosen["fence"] == ("headlock", "cable")  # canonical order
    assert chosen["sensor"] == ("noisy",) and chosen["floor"] == FAMILY_AXES["floor"]
    held = parse_families([], ["fence=cable", "camera=high"])
    assert held is not None and "cable" not in held["fence"] and held["camera"] == ("low", "mid", "steep", "up")
    assert describe(held) == "fence=post_and_rail,neck_rail,headlock,diagonal,mesh,gate; camera=low,mid,steep,up"
    assert describe(None) == "classic" and describe(all_families()) == "all"


@pytest.mark.parametrize(
    ("specs", "hold", "needle"),
    [
        (["fence=wooden"], (), "fence families"),
        (["colour=red"], (), "AXIS=FAMILY"),
        (["fence"], (), "AXIS=FAMILY"),
        (["classic", "fence=cable"], (), "stands alone"),
        (["fence=cable"], ["fence=cable"], "leaves no fence"),
    ],
)
def test_parse_families_refuses_bad_items(specs: list[str], hold: list[str], needle: str) -> None:
    with pytest.raises(FreespaceInputError, match=needle):
        parse_families(specs, hold)


def test_check_families_fills_missing_axes_and_refuses_unknown() -> None:
    assert check_families({"fence": ["cable"]})["camera"] == FAMILY_AXES["camera"]
    with pytest.raises(FreespaceInputError, match="unknown family axis"):
        check_families({"weather": ("rain",)})
    with pytest.raises(FreespaceInputError, match="some of"):
        check_families({"fence": ()})
    with pytest.raises(FreespaceInputError, match="families"):
        BarnConfig(families={"fence": "cable"})  # type: ignore[dict-item]


def test_classic_config_has_no_families_in_card_or_metadata() -> None:
    config = BarnConfig()
    assert config.families is None and "families" not in config.to_dict()
    frame = barn_frame(1, True, config)
    assert "families" not in frame.metadata and frame.layout.fence.kind in config.fence_kinds


@pytest.mark.parametrize(("axis", "family"), [(a, f) for a, fs in FAMILY_AXES.items() for f in fs])
def test_every_family_makes_frames_of_both_classes(axis: str, family: str) -> None:
    config = only(axis, family)
    for collision in (True, False):
        frame = barn_frame(4, collision, config)
        assert frame.label == int(collision)
        assert frame.metadata["families"][axis] == family
        assert set(frame.metadata["families"]) == set(FAMILY_AXES)
        # The label is the geometry's: re-apply the rule to the scene.
        ideal, ids = render_scene_ids(frame.scene, K)
        seen = visible_protrusion(frame.scene, ideal, ids, K, valid=measurable(ideal, frame.camera))
        assert seen.label == frame.label
        if not collision:
            assert frame.scene.info["protrusion_all_m"] < config.threshold_m


def test_family_parameters_show_in_the_layout() -> None:
    assert barn_frame(2, True, only("fence", "cable")).layout.fence.kind == "cable"
    assert barn_frame(2, True, only("fence", "diagonal")).layout.fence.bar_lean_m != 0
    high = barn_frame(2, True, only("camera", "high")).layout
    low = barn_frame(2, True, only("camera", "low")).layout
    assert 0.95 <= high.sensor_height_m <= 1.4 and 0.3 <= low.sensor_height_m <= 0.6
    steep = barn_frame(2, True, only("camera", "steep")).layout
    up = barn_frame(2, True, only("camera", "up")).layout
    assert 1.0 <= steep.sensor_height_m <= 1.5 and 30 <= steep.pitch_deg <= 45 and abs(steep.roll_deg) <= 12
    assert 0.25 <= up.sensor_height_m <= 0.6 and -20 <= up.pitch_deg <= -5 and abs(up.roll_deg) <= 12
    assert barn_frame(2, False, only("floor", "step")).layout.floor.step_height_m >= 0.05
    assert len(barn_frame(2, False, only("floor", "rough")).layout.floor.dirt) >= 10
    assert len(barn_frame(2, False, only("floor", "wet")).layout.floor.wet) >= 1
    assert barn_frame(2, False, only("feed", "none")).layout.feed == ()
    windrow = barn_frame(2, False, only("feed", "windrow")).layout.feed
    assert windrow and all(p.radii_m[0] >= 1.5 for p in windrow)
    assert len(barn_frame(2, False, only("feed", "spread")).layout.feed) >= 20
    heavy = barn_frame(2, False, only("feed", "heavy")).layout.feed
    standing = [p.radii_m[1] * (1 - p.sink) for p in heavy]
    assert len(heavy) >= 2 and 0.1 <= max(standing) <= 0.42
    assert max(p.radii_m[2] - p.z_m for p in heavy) >= 0.15  # reaching well out from the face
    small = barn_frame(2, True, only("cows", "small")).layout.cows
    assert small and all(0.65 <= c.scale <= 0.85 for c in small)
    for kind in ("trough", "post", "legs", "gripper", "column"):
        clutter = barn_frame(2, False, only("clutter", kind)).layout.clutter
        assert [c.kind for c in clutter] == [kind]
    noisy = barn_frame(2, False, only("sensor", "noisy"))
    assert noisy.camera.subpixel >= 0.12
    holes = barn_frame(2, False, only("sensor", "holes"))
    assert holes.camera.edge_radius_px >= 2 and holes.camera.dropout_fraction >= 0.01


def test_speckle_and_wet_floor_drop_depth() -> None:
    plain = barn_frame(5, False, only("sensor", "standard"))
    speckled = barn_frame(5, False, only("sensor", "speckle"))
    assert np.mean(speckled.depth == 0) > np.mean(plain.depth == 0) + 0.02
    layout = BarnLayout(distance_m=1.0, pitch_deg=25.0, floor=Floor(wet=((0.0, -0.4, 0.3),)))
    scene = barn_scene(layout, K)
    ideal, ids = render_scene_ids(scene, K)
    wet = wet_mask(scene, layout, ideal, ids, D435Config())
    assert wet.sum() > 500 and np.all(np.asarray(scene.names)[ids[wet]] == "floor")


def test_flying_pixels_lie_between_the_surfaces() -> None:
    frame = barn_frame(6, True, only("sensor", "flying"))
    plain = barn_frame(6, True, only("sensor", "standard"))
    assert frame.layout == plain.layout  # the sensor family does not change the scene
    ideal, _ = render_scene_ids(frame.scene, K)
    z = frame.depth.astype(np.float64) / 1000
    off = (z > 0) & np.isfinite(ideal) & (np.abs(z - ideal) > 0.05)
    assert off.sum() > 50  # mixed depths away from both the ideal surface and its noise


def test_family_frames_are_deterministic_and_the_sensor_stream_is_separate() -> None:
    config = BarnConfig(families=all_families())
    a, b = barn_frame(9, True, config), barn_frame(9, True, config)
    assert hashlib.sha256(a.depth.tobytes()).digest() == hashlib.sha256(b.depth.tobytes()).digest()
    assert a.metadata == b.metadata


def test_hold_out_never_draws_the_held_family() -> None:
    config = BarnConfig(families=parse_families([], ["fence=cable,diagonal"]))
    kinds = {barn_frame(s, bool(s % 2), config).layout.fence.kind for s in range(12)}
    assert kinds and not kinds & {"cable", "diagonal"}


def test_floor_roll_and_clutter_by_hand() -> None:
    flat = barn_scene(BarnLayout(pitch_deg=20.0), K)
    sloped = barn_scene(BarnLayout(pitch_deg=20.0, floor=Floor(slope_deg=5.0)), K)
    assert flat.info["sensor_roll_rad"] == 0.0
    floor_flat = np.asarray(flat.primitives[0].normal)
    floor_sloped = np.asarray(sloped.primitives[0].normal)
    angle = math.degrees(math.acos(float(floor_flat @ floor_sloped / np.linalg.norm(floor_sloped))))
    assert angle == pytest.approx(5.0, abs=1e-6)
    rolled = barn_scene(BarnLayout(pitch_deg=20.0, roll_deg=10.0), K)
    assert rolled.info["sensor_roll_rad"] == pytest.approx(math.radians(10.0))
    # Roll turns the sensor about its optical axis: the face normal keeps its depth component and turns in x-y.
    assert rolled.info["face_nz"] == pytest.approx(flat.info["face_nz"])
    assert rolled.info["face_nx"] != pytest.approx(flat.info["face_nx"])
    legs = BarnLayout(clutter=(Clutter("legs", (0.0, 0.0, -0.4), (0.07, 0.9, 0.25)),))
    scene = barn_scene(legs, K)
    assert sum(n == "clutter_legs" for n in scene.names) == 3
    with pytest.raises(FreespaceInputError, match="Clutter\\.kind"):
        Clutter("tractor", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    with pytest.raises(FreespaceInputError, match="slopes"):
        Floor(slope_deg=30.0)
    with pytest.raises(FreespaceInputError, match="roll_deg"):
        BarnLayout(roll_deg=60.0)


def test_new_fence_kinds_by_hand() -> None:
    cable = Fence(kind="cable", rail_heights_m=(0.3, 0.6, 0.9, 1.2), rail_radius_m=0.006, post_spacing_m=2.5)
    assert cable.back_m == pytest.approx(max(0.08, 0.012))
    lo, hi = cable.head_heights()
    assert lo == pytest.approx(0.4) and hi == pytest.approx(1.1)
    diagonal = Fence(kind="diagonal", rail_heights_m=(0.4, 1.3), stall_width_m=0.65, bar_lean_m=0.3)
    # Midway between two leaning bars at the bottom rail and, shifted by the lean, at the top.
    assert diagonal.head_x(0.0, 0.4) == pytest.approx(0.325)
    assert diagonal.head_x(0.3, 1.3) == pytest.approx(0.625)
    scene = barn_scene(BarnLayout(fence=diagonal, cows=(Cow(x_m=0.3),)), K)
    assert "bar" in scene.names
    with pytest.raises(FreespaceInputError, match="3 to 6"):
        Fence(kind="cable", rail_heights_m=(0.5, 1.0))
    assert FeedPile()  # the feed solids are shared with the dirt lumps


def test_mesh_and_gate_fences_by_hand() -> None:
    mesh = Fence(
        kind="mesh",
        rail_heights_m=(0.1, 0.55, 1.2),
        rail_radius_m=0.02,
        bar_radius_m=0.003,
        wire_spacing_m=(0.1, 0.15),
        setback_m=(0.0, 0.0, 0.03),
    )
    assert mesh.has_bars and mesh.head_heights() == pytest.approx((0.67, 1.08))
    assert mesh.back_m == pytest.approx(max(0.08, 0.04, 0.03 + 0.006))
    scene = barn_scene(BarnLayout(fence=mesh, cows=(Cow(x_m=0.3, height_m=0.85),)), K)
    wires = [p for n, p in zip(scene.names, scene.primitives, strict=True) if n == "bar"]
    # Vertical wires every 0.1 m across the view, two horizontal ones (0.25 and 0.4 m up), all 3 cm back.
    horizontal = [w for w in wires if abs(w.axis[0]) > 0.99]
    assert len(wires) > 10 and len(horizontal) == 2 and all(w.radius == pytest.approx(0.003) for w in wires)
    face = BarnLayout().distance_m  # no yaw or pitch: the face is the plane z = distance
    assert all(w.center[2] == pytest.approx(face + 0.033) for w in wires)
    floor = scene.primitives[scene.names.index("floor")].point[1]
    assert sorted(round(floor - w.center[1], 6) for w in horizontal) == pytest.approx([0.25, 0.4])
    _, ids = render_scene_ids(scene, K)
    assert "bar" in {scene.names[i] for i in np.unique(ids[ids >= 0])}
    gate = Fence(
        kind="gate",
        rail_heights_m=(0.15, 0.4, 0.85, 1.1),
        rail_radius_m=0.025,
        post_spacing_m=2.0,
        post_phase_m=0.1,
        post_size_m=(0.1, 0.1),
        stall_width_m=0.5,
        stall_phase_m=0.1,
        bar_radius_m=0.02,
    )
    # Round hinge posts; the gate hangs at their axis: its rails' front 5 - 2.5 cm behind the face.
    assert gate.round_posts and gate.back_m == pytest.approx(0.1)
    assert gate.head_heights() == pytest.approx((0.52, 0.73)) and gate.head_x(0.2, 0.6) == pytest.approx(0.35)
    gate_scene = barn_scene(BarnLayout(fence=gate), K)
    posts = [p for n, p in zip(gate_scene.names, gate_scene.primitives, strict=True) if n == "post"]
    assert posts and all(type(p).__name__ == "Cylinder" for p in posts)
    with pytest.raises(FreespaceInputError, match="gate's posts"):
        Fence(kind="gate", rail_heights_m=(0.15, 0.4, 0.85), setback_m=(0.02, 0.0, 0.0))
    with pytest.raises(FreespaceInputError, match="wire_spacing"):
        Fence(kind="mesh", rail_heights_m=(0.1, 0.5, 1.2), wire_spacing_m=(0.01, 0.1))
    with pytest.raises(FreespaceInputError, match="must be 3 ascending"):
        Fence(kind="mesh", rail_heights_m=(0.5, 1.2))
    column = BarnLayout(clutter=(Clutter("column", (0.2, 0.0, -0.3), (0.25, 0.2, 3.0)),))
    column_scene = barn_scene(column, K)
    box = column_scene.primitives[column_scene.names.index("clutter_column")]
    assert box.half_size == pytest.approx((0.125, 1.5, 0.1))

"""Mesh-barn frames: the label agrees with the geometry, the classes keep their margins, the subsets and tags
are what they say, and bad arguments are refused (same seed, same bytes: test_meshbarn_dataset.py)."""

from __future__ import annotations

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.synth.meshbarn import MeshBarnConfig, mesh_barn_frame, render_parts
from freespace.synth.meshbarn.scene import COW_PARTS, PART_NAMES
from freespace.synth.meshbarn.stereo import measurable


@pytest.fixture(scope="module")
def frames() -> dict[str, object]:
    return {
        "collision": mesh_barn_frame(1, True),
        "bare": mesh_barn_frame(3, False, MeshBarnConfig(bare_fraction=1.0)),
        "heavy": mesh_barn_frame(4, False, MeshBarnConfig(feed_heavy_fraction=1.0, bare_fraction=0.0)),
    }


def face_plane(meta: dict) -> tuple[float, float, float]:
    """(d, a, b) of the face depth ``z = d + a x + b y`` (sensor frame), from the frame's metadata alone."""
    return meta["fence_distance_m"], np.tan(np.radians(meta["yaw_deg"])), np.tan(np.radians(meta["pitch_deg"]))


def cow_points(frame) -> np.ndarray:
    """(N, 3) sensor-frame vertices of every cow part."""
    mesh = frame.scene.mesh
    faces = mesh.faces[np.isin(mesh.parts, COW_PARTS)]
    return mesh.vertices[np.unique(faces)]


def seen_protrusions(frame) -> np.ndarray:
    """Protrusion (m, along z) of every measurable cow pixel in the label region, recomputed from scratch."""
    k = frame.intrinsics
    ideal, parts = render_parts(frame.scene, k)
    assert np.array_equal(parts, frame.parts) and np.array_equal(ideal, frame.ideal_m)
    v, u = np.nonzero(np.isin(parts, COW_PARTS) & measurable(ideal, k, frame.params))
    z = ideal[v, u]
    x, y = z * (u - k.cx) / k.fx, z * (v - k.cy) / k.fy
    keep = (x >= -0.75) & (x < 0.75) & (y >= -0.5) & (y < 0.5) & (z > 0) & (z <= 2.0)  # the default GridSpec
    d, a, b = face_plane(frame.metadata)
    return (d + a * x + b * y - z)[keep]


def test_a_collision_frame_really_has_ten_measurable_pixels_five_cm_out(frames: dict) -> None:
    f = frames["collision"]
    prot = seen_protrusions(f)
    assert f.label == 1 and f.metadata["class"] == "collision"
    assert np.count_nonzero(prot >= 0.05) >= 10 and np.count_nonzero(prot >= 0.05) == f.metadata["collision_pixels"]
    assert np.count_nonzero(prot >= 0.10) >= 10  # the margin: well past the threshold, not just over it
    assert f.metadata["protrusion_m"] == pytest.approx(prot.max(), abs=1e-6)


def test_no_collision_frames_keep_every_cow_part_five_cm_behind_the_face(frames: dict) -> None:
    f = frames["heavy"]
    assert f.label == 0 and f.metadata["n_cows"] >= 1
    d, a, b = face_plane(f.metadata)
    p = cow_points(f)
    perpendicular = (d + a * p[:, 0] + b * p[:, 1] - p[:, 2]) / np.sqrt(1 + a * a + b * b)
    assert perpendicular.max() <= -0.05 + 1e-9
    assert f.metadata["protrusion_all_m"] <= -0.05
    assert np.count_nonzero(seen_protrusions(f) >= 0.05) == 0


def test_collision_cows_reach_fifteen_to_fifty_cm_or_stay_behind(frames: dict) -> None:
    meta = frames["collision"].metadata
    assert 0.15 <= meta["protrusion_all_m"] <= 0.50
    for along_z, perpendicular in zip(meta["cow_protrusions_m"], meta["cow_perpendicular_m"], strict=True):
        assert 0.15 <= along_z <= 0.50 or perpendicular <= -0.05


def test_bare_fence_has_no_cow_and_feed_heavy_is_heavy(frames: dict) -> None:
    bare, heavy = frames["bare"], frames["heavy"]
    assert bare.metadata["bare_fence"] and bare.metadata["n_cows"] == 0 and bare.metadata["families"]["cows"] == "none"
    assert not np.isin(bare.parts, COW_PARTS).any() and bare.metadata["protrusion_all_m"] is None
    assert heavy.metadata["feed_heavy"] and heavy.metadata["families"]["feed"] == "heavy"
    assert heavy.metadata["feed_height_m"] >= 0.15 and heavy.metadata["feed_reach_m"] >= 0.3
    assert (heavy.parts == PART_NAMES.index("feed")).sum() > 1000


def test_metadata_carries_the_family_tags(frames: dict) -> None:
    for f in frames.values():
        m = f.metadata
        assert m["generator"] == "mesh" and m["fence_kind"] == m["fence_design"] == m["families"]["fence"]
        assert set(m["families"]) == {
            "fence",
            "feed",
            "cows",
            "clutter",
            "floor",
            "camera_height",
            "camera_pitch",
            "camera_roll",
        }
        assert m["clutter"] == m["families"]["clutter"] and m["feed_kind"] == m["families"]["feed"]
        for key in ("camera_height_m", "camera_pitch_deg", "camera_roll_deg", "fence_distance_m"):
            assert isinstance(m[key], float)
        assert f.depth.shape == (480, 848) and f.depth.dtype == np.uint16 and m["valid_pixels"] > 50_000


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: mesh_barn_frame(-1, True), "seed"),
        (lambda: mesh_barn_frame(True, True), "seed"),
        (lambda: mesh_barn_frame(1, "yes"), "collision"),
        (lambda: mesh_barn_frame(1, True, config={}), "MeshBarnConfig"),
        (lambda: MeshBarnConfig(designs=("post_and_rail",)), "designs"),
        (lambda: MeshBarnConfig(standoff_m=(1.0, 0.5)), "low <= high"),
        (lambda: MeshBarnConfig(camera_yaw_deg=(-60.0, 0.0)), "yaw"),
        (lambda: MeshBarnConfig(face_distance_m=(0.5, 3.0)), "2 m"),
        (lambda: MeshBarnConfig(bare_fraction=1.5), "bare_fraction"),
        (lambda: MeshBarnConfig(max_cows=0), "max_cows"),
    ],
)
def test_bad_arguments_raise_freespace_input_error(call, match: str) -> None:
    with pytest.raises(FreespaceInputError, match=match):
        call()

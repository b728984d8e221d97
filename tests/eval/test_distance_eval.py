"""distance_eval: the scene's free distance ahead against flat-ground geometry, on hand-made scenes and maps."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.eval.distance_eval import (
    DISTANCE_BINS_M,
    FrameDistances,
    GroundTruthAhead,
    blind_distance_m,
    depth_free_ahead,
    distance_error_rows,
    estimate_free_ahead,
    evaluate_distances,
    evaluate_frame,
    ground_truth_free_ahead,
    markdown_distance_table,
    part_footprint,
    pitch_method,
    row_footprint_m,
    summarize,
)
from freespace.geometry import RoadCamera, free_ahead, ground_distance, pitch_error_sensitivity
from freespace.synth.road_scene import Part, RoadConfig, RoadScene, SceneObject, road_scene

# A narrow (telephoto) camera on a small image: the road from about 6 m, one row is 7 cm at 10 m (0.7 %), and a
# frame renders in a fraction of a second. Straight road, no yaw, roll or hood; always a vehicle ahead.
TELE = RoadConfig(
    width=480, height=270, intrinsics=(1000.0, 1000.0, 239.5, 134.5), pitch_deg=(4.0, 4.0), roll_deg=(0.0, 0.0),
    yaw_deg=(0.0, 0.0), p_straight=1.0, p_lead_vehicle=1.0, pedestrian_density=0.0, conditions=(), p_hood=0.0,
    drivable_under_objects=True,
)  # fmt: skip
LEAD_SEED = 6  # TELE's frame 6: a car's rear 9.68 m ahead
# The data sets' field of view at 640 x 360, straight, no hood: for the hand-made scenes.
WIDE = RoadConfig(p_straight=1.0, roll_deg=(0.0, 0.0), p_hood=0.0, conditions=(), drivable_under_objects=True)

# A level camera 1.5 m over the road, 40 x 48 pixels, horizon at row 9.5: row v sees the road at h F / (v - cy).
H, W, F, CX, CY, CAM_H = 40, 48, 100.0, 23.5, 9.5, 1.5
LEVEL = RoadCamera(PinholeIntrinsics(F, F, CX, CY, W, H), height_m=CAM_H)


def row_distance(v: float) -> float:
    return CAM_H * F / (v - CY)


def bare_scene(seed: int, config: RoadConfig, **road: float) -> RoadScene:
    """A drawn scene with its objects removed, the ego lane not ending at a vehicle, road fields replaced."""
    scene = road_scene(seed, config)
    parts = tuple(p for p in scene.parts if p.obj < 0)
    return replace(scene, road=replace(scene.road, lead_s=math.inf, **road), parts=parts, objects=())


@pytest.fixture(scope="module")
def lead_frame() -> tuple[RoadScene, dict, RoadCamera]:
    scene = road_scene(LEAD_SEED, TELE)
    estimates, camera, hood = estimate_free_ahead(scene, TELE)
    assert not hood.any()
    return scene, estimates, camera


# ------------------------------------------------------------------------------------------- ground truth


def test_truth_and_estimate_agree_on_a_lead_vehicle(lead_frame) -> None:
    scene, estimates, camera = lead_frame
    truth = ground_truth_free_ahead(scene)
    # Straight road, no yaw: the truth is the rear of the vehicle ahead, the arc length the simulator records.
    assert truth.cause in ("lead", "obstacle")
    assert truth.distance_m == pytest.approx(scene.road.lead_s, abs=1e-3)
    assert 7.0 < truth.distance_m < 12.0
    for method in ("geometry", "depth"):
        assert abs(estimates[method] - truth.distance_m) / truth.distance_m < 0.01, method
    # The free space ends at the near edge of the first non-free pixel's footprint. The labels are sampled at
    # pixel centres, so the edge lies between the last free centre and the first non-free one: within half a row's
    # footprint of that near edge (here 0.29 of a row before the truth).
    assert abs(estimates["geometry"] - truth.distance_m) < 0.5 * row_footprint_m(camera, truth.distance_m)


def test_pitch_error_moves_the_estimate_as_predicted(lead_frame) -> None:
    _, estimates, camera = lead_frame
    g = estimates["geometry"]
    for error in (0.5, 1.0):
        (row,) = pitch_error_sensitivity(camera, [g], error)
        assert estimates[pitch_method(error)] == pytest.approx(row.estimate_plus_m, rel=1e-9)
        assert estimates[pitch_method(-error)] == pytest.approx(row.estimate_minus_m, rel=1e-9)
        assert estimates[pitch_method(error)] < g < estimates[pitch_method(-error)]


def test_pitch_error_on_a_hand_made_map() -> None:
    camera = replace(LEVEL, pitch_rad=math.radians(2.0))
    longitudinal = ground_distance(camera).longitudinal  # roll 0: every row is one distance
    cmap = np.where(longitudinal < 12.0, 1, 3).astype(np.uint8)
    cmap[~np.isfinite(longitudinal)] = 0
    g = free_ahead(camera, cmap, {1})
    # Row v's centre sees the road at h / tan(pitch + atan((v - cy) / F)): the first blocked row is the lowest whose
    # centre sees 12 m or more, v <= cy + F tan(atan(h / 12) - pitch): row 18; the free space ends at the near
    # edge of its footprint, row 18.5, between the last free centre (row 19) and the first blocked one.
    pitch = math.radians(2.0)

    def row_m(v: float) -> float:
        return CAM_H / math.tan(pitch + math.atan((v - CY) / F))

    v0 = math.floor(CY + F * math.tan(math.atan(CAM_H / 12.0) - pitch))
    assert v0 == 18 and row_m(v0 + 1) < 12.0 <= row_m(v0)
    assert g == pytest.approx(row_m(v0 + 0.5), rel=1e-9)
    assert row_m(v0 + 1) < g < row_m(v0)
    (row,) = pitch_error_sensitivity(camera, [g], 1.0)
    assert free_ahead(camera.with_pitch(camera.pitch_rad + math.radians(1.0)), cmap, {1}) == pytest.approx(
        row.estimate_plus_m, rel=1e-9
    )
    assert free_ahead(camera.with_pitch(camera.pitch_rad - math.radians(1.0)), cmap, {1}) == pytest.approx(
        row.estimate_minus_m, rel=1e-9
    )


def test_truth_where_the_corridor_leaves_the_lane() -> None:
    yaw = math.radians(10.0)
    scene = bare_scene(3, WIDE, yaw=yaw, curvature=0.0)
    road = scene.road
    truth = ground_truth_free_ahead(scene)
    # Straight road: d = d_cam + x cos(yaw) + y sin(yaw); the corridor's right edge x = 0.9 m meets the lane's
    # right edge e1 at y = (e1 - d_cam - 0.9 cos yaw) / sin yaw.
    expected = (road.ego_lane[1] - road.d_cam - 0.9 * math.cos(yaw)) / math.sin(yaw)
    assert truth.cause == "lane"
    assert truth.distance_m == pytest.approx(expected, abs=1e-3)
    # Pixel footprints find the grazing edge at the first pixel that touches it: early (0.5 % at 640 x 360 here),
    # not late as pixel centres did (1 %).
    estimates, _, _ = estimate_free_ahead(scene, WIDE, pitch_errors_deg=(), depth=False)
    assert 0.0 <= truth.distance_m - estimates["geometry"] < 0.03 * truth.distance_m
    # A wider corridor leaves the lane sooner, by the closed form too.
    wide = ground_truth_free_ahead(scene, 2.4)
    assert wide.distance_m == pytest.approx(
        (road.ego_lane[1] - road.d_cam - 1.2 * math.cos(yaw)) / math.sin(yaw), abs=1e-3
    )


def _person(x: float, z: float, radius: float = 0.2) -> Part:
    return Part("cyl", (x, 0.0, z), 0.0, (radius, 1.7, radius), "cloth", (0.3, 0.3, 0.3), 0)


def test_truth_of_an_obstacle_in_and_beside_the_corridor() -> None:
    scene = bare_scene(3, WIDE, yaw=0.0, curvature=0.0)
    lane = ground_truth_free_ahead(scene)
    assert lane.cause == "road_end"  # straight, no yaw: the lane runs to the road's end
    person = SceneObject("person", 12.0, 0.0, 0.4, 0.4, 1.7, 0.0)
    inside = replace(scene, parts=(*scene.parts, _person(0.5, 12.0)), objects=(person,))
    truth = ground_truth_free_ahead(inside)
    assert (truth.cause, truth.category) == ("obstacle", "person")
    assert truth.distance_m == pytest.approx(12.0 - 0.2, abs=1e-9)  # the 96-gon has a vertex straight ahead
    # Its disc reaches 0.1 m into the corridor's edge at x = 0.9: nearest corridor point at z = 12 - sqrt(0.2^2 -
    # 0.1^2), within the polygon's chord error.
    grazing = replace(scene, parts=(*scene.parts, _person(1.0, 12.0)), objects=(person,))
    assert ground_truth_free_ahead(grazing).distance_m == pytest.approx(12.0 - math.sqrt(0.03), abs=2e-4)
    beside = replace(scene, parts=(*scene.parts, _person(1.2, 12.0)), objects=(person,))
    assert ground_truth_free_ahead(beside) == lane
    # A traffic sign is not an obstacle.
    sign = SceneObject("traffic sign", 12.0, 0.0, 0.04, 0.8, 3.0, 0.0)
    assert ground_truth_free_ahead(replace(inside, objects=(sign,))) == lane


def test_truth_search_range_and_errors() -> None:
    scene = bare_scene(3, WIDE, yaw=0.0, curvature=0.0)
    assert ground_truth_free_ahead(scene, max_range_m=50.0) == GroundTruthAhead(None, None)
    for kwargs in ({"corridor_m": 0.0}, {"corridor_m": True}, {"max_range_m": -1.0}, {"corridor_offset_m": math.nan}):
        with pytest.raises(FreespaceInputError):
            ground_truth_free_ahead(scene, **kwargs)
    with pytest.raises(FreespaceInputError, match="RoadScene"):
        ground_truth_free_ahead("scene")  # type: ignore[arg-type]


def test_part_footprints() -> None:
    box = Part("box", (1.0, -0.5, 10.0), math.pi / 2, (2.0, 1.0, 4.0), "body", (0.5, 0.5, 0.5))
    fp = part_footprint(box)
    # Turned 90 degrees: its 4 m length lies along world x, its 2 m width along z.
    assert fp[:, 0].min() == pytest.approx(-1.0) and fp[:, 0].max() == pytest.approx(3.0)
    assert fp[:, 1].min() == pytest.approx(9.0) and fp[:, 1].max() == pytest.approx(11.0)
    hull = replace(box, shape="hull", yaw=0.0, cuts=(0.3, 0.1, 0.25))
    fh = part_footprint(hull)
    area = 0.5 * abs(np.dot(fh[:, 0], np.roll(fh[:, 1], 1)) - np.dot(fh[:, 1], np.roll(fh[:, 0], 1)))
    assert len(fh) == 8 and area == pytest.approx(2.0 * 4.0 - 4 * 0.25**2 / 2)
    cyl = part_footprint(_person(0.0, 5.0, 0.3))
    assert np.hypot(cyl[:, 0], cyl[:, 1] - 5.0) == pytest.approx(np.full(len(cyl), 0.3))


# ---------------------------------------------------------------------------------------------- estimates


def _wall_scene(wall_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The level camera over a flat road with a 1 m wall (class 3) across it at ``wall_m``: class map, depth."""
    v = np.arange(H, dtype=np.float64)[:, None] * np.ones((1, W))
    with np.errstate(divide="ignore"):
        ground = np.where(v > CY, CAM_H * F / (v - CY), np.inf)  # level camera: depth z = Y
    wall = (ground >= wall_m) & (CAM_H - (v - CY) / F * wall_m <= 1.0)
    depth = np.where(ground < wall_m, ground, np.where(wall, wall_m, 0.0)).astype(np.float32)
    cmap = np.where(ground < wall_m, 1, np.where(wall, 3, 0)).astype(np.uint8)
    return cmap, depth


def test_depth_free_ahead_on_a_hand_made_wall() -> None:
    cmap, depth = _wall_scene(10.0)
    assert depth_free_ahead(LEVEL, cmap, depth, {1}) == pytest.approx(10.0, rel=1e-6)
    # Flat ground puts the wall's foot at the near edge of the first wall row's footprint: row 24 (10.3 m), its
    # bottom corners on row 24.5, 1.5 * 100 / 15 = 10 m: the foot exactly, here.
    assert free_ahead(LEVEL, cmap, {1}) == pytest.approx(row_distance(24.5))
    assert row_distance(24.5) == pytest.approx(10.0)
    nothing = np.zeros((H, W), np.float32)
    assert depth_free_ahead(LEVEL, cmap, nothing, {1}) is None
    with pytest.raises(FreespaceInputError):
        depth_free_ahead(LEVEL, cmap[:-1], depth, {1})
    with pytest.raises(FreespaceInputError):
        depth_free_ahead(LEVEL, cmap, depth.astype(np.int32), {1})


def test_row_footprint_and_blind_distance() -> None:
    v = 20.0
    assert row_footprint_m(LEVEL, row_distance(v)) == pytest.approx(row_distance(v - 0.5) - row_distance(v + 0.5))
    assert blind_distance_m(LEVEL) == pytest.approx(row_distance(H - 1))
    mask = np.zeros((H, W), bool)
    mask[-5:] = True
    assert blind_distance_m(LEVEL, mask) == pytest.approx(row_distance(H - 6))
    assert blind_distance_m(LEVEL, np.ones((H, W), bool)) is None
    assert row_footprint_m(LEVEL, 1e9) is None  # half a row above is past the horizon


def test_hidden_truth() -> None:
    def frame(truth: float | None, blind: float | None) -> FrameDistances:
        return FrameDistances(0, GroundTruthAhead(truth, "lead"), {}, None, blind, 0.0, False, "highway")

    assert frame(3.0, 4.0).hidden and not frame(5.0, 4.0).hidden
    assert not frame(None, 4.0).hidden and frame(5.0, None).hidden


# ------------------------------------------------------------------------------------------------- tables


def test_rows_binned_by_hand() -> None:
    pairs = [(5.0, 5.1), (8.0, 8.0), (15.0, 16.0), (15.0, 14.4), (25.0, None), (None, 3.0), (70.0, 80.0)]
    rows = distance_error_rows(pairs, "geometry")
    assert [r.label for r in rows] == [
        "0-10 m", "10-20 m", "20-30 m", "30-40 m", "40-60 m", "60+ m", "0-40 m (target)",
    ]  # fmt: skip
    near, mid, far25, empty, _, far, target = rows
    assert near.frames == 2 and near.median_abs_pct == pytest.approx(1.0) and near.p90_abs_pct == pytest.approx(1.8)
    assert near.within_pct == 100.0 and near.median_signed_pct == pytest.approx(1.0)
    # 10-20 m: +6.67 % and -4 %.
    assert mid.median_abs_pct == pytest.approx((20 / 3 + 4) / 2) and mid.within_pct == 50.0
    assert mid.p90_abs_pct == pytest.approx(4 + 0.9 * (20 / 3 - 4))
    assert mid.median_signed_pct == pytest.approx((20 / 3 - 4) / 2)
    # No estimate: a free distance of 0, -100 %.
    assert far25.frames == 1 and far25.no_estimate == 1 and far25.median_signed_pct == pytest.approx(-100.0)
    assert empty.frames == 0 and empty.median_abs_pct is None and empty.within_pct is None
    assert far.frames == 1 and far.median_abs_pct == pytest.approx(100 / 7) and math.isinf(far.high_m)
    # Target: truths below 40 m (the None truth is skipped): |errors| 2, 0, 6.67, 4, 100 %.
    assert target.frames == 5 and target.median_abs_pct == pytest.approx(4.0) and target.within_pct == 60.0
    # An error of exactly the tolerance counts as within.
    (edge,) = distance_error_rows([(20.0, 21.0)], bins=((0.0, 30.0),), target_m=None)
    assert edge.within_pct == 100.0
    assert len(distance_error_rows([], bins=DISTANCE_BINS_M)) == len(DISTANCE_BINS_M) + 1


def test_row_errors() -> None:
    for bad in ([(5.0,)], [(0.0, 1.0)], [(math.nan, 1.0)], [("5", 1.0)], [(5.0, math.inf)]):
        with pytest.raises(FreespaceInputError):
            distance_error_rows(bad)
    with pytest.raises(FreespaceInputError, match="tolerance"):
        distance_error_rows([(5.0, 5.0)], tolerance=5.0)
    with pytest.raises(FreespaceInputError, match="bins"):
        distance_error_rows([(5.0, 5.0)], bins=((10.0, 5.0),))


def test_markdown_table() -> None:
    rows = distance_error_rows([(5.0, 5.1), (15.0, 16.0)], "geometry")
    text = markdown_distance_table(rows)
    lines = text.splitlines()
    assert len(lines) == 2 + len(rows)
    assert lines[0].startswith("| estimate | range | frames |") and "within 5 %" in lines[0]
    assert "| geometry | 0-10 m | 1 | 2.0 | 2.0 | 100 % | +2.0 | - |" in lines
    assert "| geometry | 20-30 m | 0 | - | - | - | - | - |" in lines
    assert lines[-1].startswith("| geometry | **0-40 m (target)** | 2 |") and "**50 %**" in lines[-1]


def test_evaluate_and_summarize() -> None:
    frames = evaluate_distances(2, LEAD_SEED, TELE, pitch_errors_deg=(1.0,), depth=False)
    assert [f.seed for f in frames] == [LEAD_SEED, LEAD_SEED + 1]
    assert frames[0] == evaluate_frame(LEAD_SEED, TELE, pitch_errors_deg=(1.0,), depth=False)
    assert set(frames[0].estimates) == {"geometry", "pitch+1.0"}
    summary = summarize(frames)
    assert summary.frames == 2 and sum(summary.causes.values()) == 2
    assert set(summary.rows) == {"geometry", "pitch+1.0"} and set(summary.by_cause) == {"lane", "lead/obstacle"}
    assert summary.rows["geometry"][-1].frames == 2 - summary.hidden - summary.no_truth
    json.dumps(summary.to_dict())
    json.dumps([f.to_dict() for f in frames])
    for bad in ({"n": 0}, {"n": 1, "seed": -1}, {"n": 1, "workers": 0}):
        with pytest.raises(FreespaceInputError):
            evaluate_distances(**bad)  # type: ignore[arg-type]


def test_depth_network_and_fused_estimates(tmp_path) -> None:
    import torch

    from freespace.models import save_checkpoint
    from freespace.models.depthnet import DepthNet, DepthNetConfig
    from freespace.predict.measure import FusionRule, fuse_distances

    torch.manual_seed(0)
    save_checkpoint(tmp_path / "depth", DepthNet(DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8))),
                    metadata={"input_size": [90, 160]})  # fmt: skip
    frame = evaluate_frame(LEAD_SEED, TELE, pitch_errors_deg=(), depth=False, depth_checkpoint=str(tmp_path / "depth"))
    e = frame.estimates
    assert set(e) == {"geometry", "depthnet", "fused"}
    assert e["geometry"] == evaluate_frame(LEAD_SEED, TELE, pitch_errors_deg=(), depth=False).estimates["geometry"]
    # the fused value follows the per-column rule of `drive measure`, applied to the two scalars
    pair = [np.array([np.nan if v is None else v]) for v in (e["geometry"], e["depthnet"])]
    want = fuse_distances(*pair, FusionRule())[0][0]
    assert (e["fused"] is None and not np.isfinite(want)) or e["fused"] == pytest.approx(want)
    assert e["fused"] in (e["geometry"], e["depthnet"])
    summary = summarize([frame])
    assert {"depthnet", "fused"} <= set(summary.rows)
    with pytest.raises(FreespaceInputError):
        evaluate_distances(1, LEAD_SEED, TELE, depth_checkpoint=tmp_path / "missing")


def test_depth_and_fusion_under_a_pitch_error_with_a_ground_prior_network(tmp_path) -> None:
    import torch

    from freespace.models import save_checkpoint
    from freespace.models.depthnet import DepthNet, DepthNetConfig

    torch.manual_seed(0)
    net = DepthNet(DepthNetConfig(width=0.25, decoder_channels=(8, 8, 8), ground_prior=True)).eval()
    with torch.no_grad():  # a network that copies its prior: its distance moves with the believed pitch
        net.head.weight.zero_()
        net.head.bias[1] = 40.0
    save_checkpoint(tmp_path / "prior", net, metadata={"input_size": [90, 160]})
    frame = evaluate_frame(
        LEAD_SEED, TELE, pitch_errors_deg=(1.0,), depth=False, depth_checkpoint=str(tmp_path / "prior")
    )
    e = frame.estimates
    assert {"depthnet pitch+1.0", "fused pitch+1.0", "pitch+1.0"} <= set(e)
    assert e["depthnet"] is not None and e["depthnet pitch+1.0"] is not None
    # believed to look further down: the road (and what stands on it) seems nearer
    assert e["depthnet pitch+1.0"] < e["depthnet"]
    assert e["fused pitch+1.0"] in (e["pitch+1.0"], e["depthnet pitch+1.0"])
    # two worker processes (fresh ones: torch does not survive fork) give the same figures as one
    ckpt = str(tmp_path / "prior")
    one = evaluate_distances(2, LEAD_SEED, TELE, pitch_errors_deg=(), depth=False, depth_checkpoint=ckpt)
    two = evaluate_distances(2, LEAD_SEED, TELE, pitch_errors_deg=(), depth=False, depth_checkpoint=ckpt, workers=2)
    assert [f.estimates for f in one] == [f.estimates for f in two]

"""Road-scene simulator: geometry worked by hand, labels, conditions, outlines, determinism, config validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import BDD_OBSTACLE_CATEGORIES, Obstacle, rasterize_obstacles
from freespace.synth import RoadConfig, RoadFrame, road_frame, road_scene
from freespace.synth.road import OBSTACLE_CATEGORIES
from freespace.synth.road_post import mask_polygons
from freespace.synth.road_render import cast, pixel_directions
from freespace.synth.road_scene import CATEGORIES, CONDITIONS, arc_sd

SMALL = dict(width=160, height=90)
#: A flat straight road, camera centred in its lane, level, no objects, no hood: the hand-worked case.
FX, CX, CY = 100.0, 79.5, 44.5
FLAT = RoadConfig(
    width=160,
    height=90,
    intrinsics=(FX, FX, CX, CY),
    camera_height_m=(1.4, 1.4),
    pitch_deg=(0.0, 0.0),
    roll_deg=(0.0, 0.0),
    yaw_deg=(0.0, 0.0),
    lateral_offset_m=(0.0, 0.0),
    lane_width_m=(3.5, 3.5),
    p_straight=1.0,
    conditions=(),
    p_hood=0.0,
    vehicle_density=0.0,
    pedestrian_density=0.0,
    noise=0.0,
)


@pytest.fixture(scope="module")
def flat() -> RoadFrame:
    return road_frame(3, FLAT)


def test_frame_shapes_and_dtypes() -> None:
    f = road_frame(0, RoadConfig(**SMALL))
    assert f.image.shape == (90, 160, 3) and f.image.dtype == np.uint8
    assert f.drivable_id.shape == (90, 160) and f.drivable_id.dtype == np.uint8
    assert f.depth.shape == (90, 160) and f.depth.dtype == np.float32
    assert f.instance_map.shape == (90, 160) and f.instance_map.dtype == np.int16
    assert set(np.unique(f.drivable_id)) <= {0, 1, 2}
    assert np.isfinite(f.depth).all() and (f.depth >= 0).all()
    assert set(f.attributes) == {"weather", "scene", "timeofday", "tags"} and isinstance(f.attributes["tags"], list)
    k = np.asarray(f.calibration["intrinsics"])
    assert k.shape == (3, 3) and k[0, 0] > 0 and k[2, 2] == 1
    assert np.asarray(f.calibration["world_from_camera"]).shape == (4, 4)
    for ob in f.objects:
        assert ob["category"] in CATEGORIES
        assert set(ob["box2d"]) == {"x1", "y1", "x2", "y2"}
        assert ob["poly2d"] and all(p["closed"] and len(p["vertices"]) == len(p["types"]) >= 3 for p in ob["poly2d"])


def test_horizon_ground_depth_and_projection_by_hand(flat: RoadFrame) -> None:
    scene = road_scene(3, FLAT)
    cam = scene.camera
    h = cam.height_m
    assert (cam.fx, cam.fy, cam.cx, cam.cy, h) == (FX, FX, CX, CY, 1.4)
    _, t_ground = cast(scene, pixel_directions(scene))
    v = np.arange(90, dtype=np.float64)[:, None]
    # Level camera: the horizon is the row cy; rows above it never meet the ground.
    assert np.isinf(t_ground[v[:, 0] < CY]).all() and np.isfinite(t_ground[v[:, 0] > CY]).all()
    # Depth of a ground pixel: fy h / (v - cy), every column.
    expected = np.broadcast_to(FX * h / (v - CY), (90, 160))
    below = v[:, 0] > CY
    np.testing.assert_allclose(t_ground[below], expected[below], rtol=1e-5)
    # The frame's depth map agrees wherever a pixel sees the road.
    ground = flat.drivable_id > 0
    rows = np.nonzero(ground)[0]
    assert rows.size > 1000
    np.testing.assert_allclose(flat.depth[ground], FX * h / (rows - CY), rtol=1e-5)
    # A ground point at distance Z projects to row cy + fy h / Z, on the optical axis' column.
    for z in (5.0, 12.5, 40.0):
        u, vv, depth = cam.project_world(np.array([[0.0, 0.0, z]]))
        assert u[0] == pytest.approx(CX) and vv[0] == pytest.approx(CY + FX * h / z) and depth[0] == pytest.approx(z)


def test_pitch_moves_the_horizon_up() -> None:
    scene = road_scene(3, RoadConfig(**{**FLAT.to_dict(), "pitch_deg": (3.0, 3.0)}))
    _, t_ground = cast(scene, pixel_directions(scene))
    horizon = CY - FX * math.tan(math.radians(3.0))  # a ray through row v is level there
    rows = np.nonzero(np.isfinite(t_ground[:, 80]))[0]
    assert rows[0] == math.floor(horizon) + 1


def test_ego_lane_is_centred_and_as_wide_as_it_should_be(flat: RoadFrame) -> None:
    h, lane = 1.4, 3.5
    for row in (80, 89):
        cols = np.nonzero(flat.drivable_id[row] == 1)[0]
        assert cols.size
        # Pixel centres inside the lane: |u - cx| < fx * (lane / 2) / Z with Z = fy h / (v - cy).
        z = FX * h / (row - CY)
        half = FX * lane / 2 / z
        expected = np.nonzero(np.abs(np.arange(160) - CX) < half)[0]
        assert abs(cols.mean() - CX) < 0.51
        assert abs(cols.size - expected.size) <= 2  # the label boundary runs along the lane line's centre
    # Pixels outside the ego lane but on the road of the other lanes are not "direct".
    assert not (flat.drivable_id[89, :2] == 1).any()


def test_road_coordinates_round_trip() -> None:
    scene = road_scene(11, RoadConfig(**SMALL, p_straight=0.0))
    road = scene.road
    assert road.curvature != 0.0
    s = np.array([0.0, 10.0, 55.0, 120.0])
    d = np.array([0.0, -3.0, 2.5, 7.0])
    x, z = road.to_world(s, d)
    s2, d2 = road.to_road(x, z)
    np.testing.assert_allclose(s2, s, atol=1e-6)
    np.testing.assert_allclose(d2, d, atol=1e-6)
    # A straight road: s = Z and d = X.
    zs, ds = arc_sd(0.0, np.array([1.0, -2.0]), np.array([5.0, 9.0]))
    np.testing.assert_array_equal(zs, [5.0, 9.0])
    np.testing.assert_array_equal(ds, [1.0, -2.0])


def test_same_seed_same_bytes_and_seeds_differ() -> None:
    cfg = RoadConfig(**SMALL)
    a, b, c = road_frame(5, cfg), road_frame(5, cfg), road_frame(6, cfg)
    for name in ("image", "drivable_id", "depth", "instance_map", "road_hidden"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert a.objects == b.objects and a.metadata == b.metadata and a.calibration == b.calibration
    assert a.image.tobytes() != c.image.tobytes()


@pytest.mark.parametrize("condition", CONDITIONS)
def test_each_condition_renders(condition: str) -> None:
    f = road_frame(2, RoadConfig(**SMALL, conditions=(condition,)))
    assert f.image.std() > 3
    tags = f.attributes["tags"]
    if condition == "night":
        assert f.attributes["timeofday"] == "night"
    elif condition == "glare":
        assert f.attributes["timeofday"] == "dawn/dusk" and "glare" in tags
    elif condition == "rain":
        assert f.attributes["weather"] == "rainy"
    elif condition == "unmarked":
        assert "unmarked" in tags
    else:
        assert "construction" in tags
        assert any(ob["category"] == "traffic cone" for ob in f.objects)


def test_night_is_darker_than_day() -> None:
    for seed in (1, 4):
        day = road_frame(seed, RoadConfig(**SMALL, conditions=()))
        night = road_frame(seed, RoadConfig(**SMALL, conditions=("night",)))
        assert night.image.mean() < 0.6 * day.image.mean()


def test_class_maps_hold_the_expected_classes() -> None:
    cfg = RoadConfig(**SMALL, scene="highway", lanes_ego_side=(3, 3), p_lead_vehicle=1.0, conditions=(), p_hood=0.0)
    f = road_frame(8, cfg)
    assert set(np.unique(f.drivable_id)) == {0, 1, 2}
    assert set(np.unique(f.class_map("on_road"))) == {0, 1, 2, 3}
    # BDD100K convention: vehicles occlude the drivable area, so the "drivable" policy finds no obstacle; the
    # default, "standing", takes whole objects: the lead vehicle in the ego lane is one, every pixel of it.
    assert not (f.class_map("drivable") == 3).any()
    standing = f.class_map() == 3
    rows, cols = np.nonzero(f.drivable_id == 1)
    top = rows.min()
    above = f.instance_map[top - 10 : top, cols[rows == top].min() : cols[rows == top].max() + 1]
    lead = int(np.bincount(above[above >= 0]).argmax())  # what ends the ego lane, seen over its far end
    assert f.objects[lead]["category"] in ("car", "truck", "bus") and f.objects[lead]["attributes"]["onDrivable"]
    assert standing[f.instance_map == lead].all()
    np.testing.assert_array_equal(f.class_map("none")[~standing], f.class_map()[~standing])
    for i, ob in enumerate(f.objects):  # an object is an obstacle all over or nowhere
        pixels = f.instance_map == i
        assert standing[pixels].all() or not standing[pixels].any(), ob["category"]
    np.testing.assert_array_equal(f.class_map("none"), f.drivable_id)
    assert ((f.class_map("box") == 3) == f.obstacle_mask()).all()
    # Objects never sit on visible drivable area; the ground behind them is in road_hidden.
    assert not (f.obstacle_mask() & (f.drivable_id > 0)).any()
    under = road_frame(8, RoadConfig(**{**cfg.to_dict(), "drivable_under_objects": True}))
    assert set(np.unique(under.class_map("drivable"))) == {0, 1, 2, 3}
    np.testing.assert_array_equal(under.class_map("drivable"), f.class_map("on_road"))
    with pytest.raises(FreespaceInputError):
        f.class_map("sometimes")  # type: ignore[arg-type]


def test_lead_vehicle_ends_the_ego_lane() -> None:
    cfg = RoadConfig(**SMALL, p_lead_vehicle=1.0, conditions=(), p_hood=0.0, scene="highway")
    f = road_frame(8, cfg)
    lead = f.metadata["lead_vehicle_rear_m"]
    assert lead is not None
    ego = f.drivable_id == 1
    assert (f.depth[ego] < lead + 1.0).all()  # z of an ego-lane pixel is at most its distance along the road


def test_obstacle_categories_are_the_loaders() -> None:
    assert set(OBSTACLE_CATEGORIES) <= set(BDD_OBSTACLE_CATEGORIES)
    assert "traffic sign" not in BDD_OBSTACLE_CATEGORIES


def test_outlines_rasterise_back_to_the_mask() -> None:
    rng = np.random.default_rng(0)
    for _ in range(30):
        h, w = rng.integers(1, 20, 2)
        mask = rng.random((h, w)) < rng.uniform(0.2, 0.9)
        polys = [np.asarray(p) for p in mask_polygons(mask)]
        if not mask.any():
            assert polys == []
            continue
        assert all(len(p) >= 3 for p in polys)
        drawn = rasterize_obstacles(mask.shape, [Obstacle("car", None, tuple(polys))])
        assert (drawn | ~mask).all()  # every mask pixel is covered
        extra = drawn & ~mask  # ... and nothing else but holes, which touch no background reachable from outside
        outside = ~mask
        reach = np.zeros_like(mask)
        reach[[0, -1], :] |= outside[[0, -1], :]
        reach[:, [0, -1]] |= outside[:, [0, -1]]
        for _ in range(h * w):
            grown = reach.copy()
            grown[1:] |= reach[:-1]
            grown[:-1] |= reach[1:]
            grown[:, 1:] |= reach[:, :-1]
            grown[:, :-1] |= reach[:, 1:]
            grown &= outside
            if (grown == reach).all():
                break
            reach = grown
        assert not (extra & reach).any()


def test_frame_objects_match_the_instance_map() -> None:
    f = road_frame(1, RoadConfig(**SMALL))
    assert f.objects
    for i, ob in enumerate(f.objects):
        mask = f.instance_map == i
        rows, cols = np.nonzero(mask)
        assert ob["box2d"] == {"x1": cols.min(), "y1": rows.min(), "x2": cols.max() + 1, "y2": rows.max() + 1}
        polys = tuple(np.asarray(p["vertices"]) for p in ob["poly2d"])
        drawn = rasterize_obstacles(mask.shape, [Obstacle(ob["category"], None, polys)])
        assert (drawn >= mask).all() and (drawn & ~mask).sum() <= 2
    assert (f.depth[f.instance_map >= 0] > 0).all() and (f.drivable_id[f.instance_map >= 0] == 0).all()
    ground = f.drivable_id > 0
    assert (f.depth[ground] > 0).all()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("width", 8),
        ("height", 1.5),
        ("hfov_deg", (70.0, 60.0)),
        ("camera_height_m", (1.2,)),
        ("pitch_deg", (0.0, float("nan"))),
        ("lanes_ego_side", (0, 2)),
        ("lanes_other_side", (1.5, 2)),
        ("p_night", 1.5),
        ("scene", "motorway"),
        ("conditions", ("fog",)),
        ("conditions", "night"),
        ("scene_weights", (0.0, 0.0, 0.0)),
        ("intrinsics", (100.0, -1.0, 50.0, 50.0)),
        ("drivable_under_objects", 1),
        ("jpeg_quality", (50, 101)),
        ("max_distance_m", 5.0),
    ],
)
def test_config_validation(field: str, value: object) -> None:
    with pytest.raises(FreespaceInputError, match=field):
        RoadConfig(**{field: value})


def test_config_round_trip_and_bad_arguments() -> None:
    cfg = RoadConfig(width=320, height=180, conditions=("rain", "night"))
    assert cfg.conditions == ("night", "rain")
    assert RoadConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(FreespaceInputError, match="no fields"):
        RoadConfig.from_dict({"colour": 1})
    with pytest.raises(FreespaceInputError, match="seed"):
        road_frame(-1)
    with pytest.raises(FreespaceInputError, match="RoadConfig"):
        road_frame(0, {"width": 100})  # type: ignore[arg-type]


def _centre_kind(road) -> str:
    """What the image shows between the directions: 'median', 'solid' (double solid), 'crossable' or 'unmarked'."""
    median = [b for b in road.bands if b.d0 < 0.0 < b.d1 and b.d1 - b.d0 > 0.4]
    if median and (median[0].material != "asphalt" or road.markings):
        return "median"  # barrier, grass, or painted lines either side
    if not road.markings:
        return "unmarked"
    near = [m for m in road.markings if abs(m.d) < 0.4]
    if not near:
        return "crossable"  # no centre line
    return "crossable" if any(m.dash > 0 for m in near) else "solid"


def test_alternative_labels_follow_what_the_image_shows():
    """Opposite lanes are 'alternative' exactly where the centre line may be crossed; shoulders never are."""
    seen = set()
    for seed in range(120):
        road = road_scene(seed, RoadConfig(**SMALL, vehicle_density=0.0, pedestrian_density=0.0)).road
        if not road.opposite_lanes:
            continue
        kind = _centre_kind(road)
        seen.add(kind)
        by_lane = {(b.d0, b.d1): b.label for b in road.bands}
        labels = {by_lane[lane] for lane in road.opposite_lanes}
        assert labels == ({2} if kind in ("crossable", "unmarked") else {0}), (seed, kind, labels)
        for b in road.bands:
            if b.material == "shoulder":
                assert b.label == 0, (seed, b)
    assert {"median", "solid", "crossable"} <= seen  # every case was met


def _parking_strips(road) -> list:
    """Asphalt bands 2.1-2.6 m wide outside the lanes: the parking strips."""
    lanes = [*road.lanes, *road.opposite_lanes]
    lo, hi = min(a for a, _ in lanes), max(b for _, b in lanes)
    return [
        b
        for b in road.bands
        if b.material == "asphalt" and 2.1 <= b.d1 - b.d0 <= 2.6 and (b.d0 >= hi - 1e-9 or b.d1 <= lo + 1e-9)
    ]


def test_parking_knobs():
    """parking_scale 0: no parking strips; p_parking_alternative 0: every strip is background; the default labels
    the strips beside the ego direction's lanes alternative."""
    base = dict(**SMALL, scene="city street", vehicle_density=0.0, pedestrian_density=0.0, conditions=())
    default = [s for seed in range(40) for s in _parking_strips(road_scene(seed, RoadConfig(**base)).road)]
    right = [s for s in default if s.d0 > 0]
    assert right and {s.label for s in right} == {2}
    assert not any(_parking_strips(road_scene(seed, RoadConfig(**base, parking_scale=0.0)).road) for seed in range(40))
    never = RoadConfig(**base, p_parking_alternative=0.0)
    strips = [s for seed in range(40) for s in _parking_strips(road_scene(seed, never).road)]
    assert strips and {s.label for s in strips} == {0}
    with pytest.raises(FreespaceInputError, match="parking_scale"):
        RoadConfig(parking_scale=2.0)


def test_lead_distance_is_drawn_from_its_range():
    cfg = RoadConfig(**SMALL, p_lead_vehicle=1.0, lead_distance_m=(60.0, 70.0), vehicle_density=1e-3, conditions=())
    for seed in range(6):
        assert 60.0 <= road_scene(seed, cfg).road.lead_s <= 70.0
    with pytest.raises(FreespaceInputError, match="lead_distance_m"):
        RoadConfig(lead_distance_m=(1.0, 2.0))

"""Road-scene simulator for drivable free-space segmentation: :func:`road_frame` draws one labelled frame.

A dashcam-like pinhole camera (default 640 x 360, 60..70 degrees horizontal field of view, 1.2..1.6 m above the
ground, small pitch and roll) looks along a flat road: ego-direction and opposite lanes on a constant-curvature
arc, lane markings, kerbs, shoulders, sidewalks, grass, buildings, houses, trees, poles, street lamps, signs, sky,
cars, trucks, buses, pedestrians and traffic cones, by day, at night, into a low sun, in the rain, without
markings or at a construction site. :mod:`freespace.synth.road_scene` draws the scene (its frames are documented
there), :mod:`freespace.synth.road_render` ray casts it and :mod:`freespace.synth.road_post` develops the image.

Ground truth, per pixel (H, W):

* ``drivable_id``: 2018 BDD100K drivable ids: 0 background, 1 direct (the ego lane), 2 alternative (the other lanes
  the car could move to: same-direction lanes, the opposite lanes and shoulders where the frame's draw says so,
  a crossing street). As in BDD100K, only the visible road surface is drivable: vehicles, people and cones
  occlude it (``RoadConfig.drivable_under_objects`` labels the road behind them too), the hood is background, and
  the ego lane ends at the rear of the vehicle ahead in it (``RoadConfig.ego_stops_at_lead``).
* ``depth``: float32 metres along the optical axis (z of the camera frame) of the surface each pixel sees;
  **0 where there is none**: the sky, and the car's own hood (0 is also "no depth" in the data set's PNGs).
* ``instance_map``: int16 index into ``objects`` of the object each pixel sees, -1 elsewhere.
* :meth:`RoadFrame.class_map`: the 4-class map (0 background, 1 ego lane, 2 other lanes, 3 obstacle) that
  :func:`freespace.drive.datasets.load_road_dataset` builds from the written files.

Objects (``objects``): BDD100K-style dicts ``{"category", "box2d": {"x1", "y1", "x2", "y2"}, "poly2d": [{"vertices",
"types", "closed"}], "attributes": {"truncated", "distance_m", "oncoming", "pixels", "onDrivable"}}`` for every
object with at least one visible pixel; ``onDrivable``: the lane under the object's centre is drivable (the ego
lane past the vehicle ahead too), which the loader's ``"standing"`` obstacle policy takes as given. ``poly2d``
traces the visible mask exactly, one polygon per connected piece (see
:func:`freespace.synth.road_post.mask_polygons`): filled as the loader fills polygons it gives back the mask, holes
included. ``box2d`` is the mask's pixel extent (x2 = last column + 1, y2 = last row + 1). Coordinates: the top-left
pixel's corner is (0, 0), as in BDD100K (the camera's intrinsics use pixel centres at integers instead).

Obstacles and the loader: the loader's default obstacle policy (``"standing"``) makes the whole of every object
that stands on the drivable area an obstacle (:func:`freespace.drive.labels.standing_obstacles`: what lies just
under it is drivable), and nothing of the others. BDD100K's maps, and the data sets' by default, leave the road
under objects out. ``RoadConfig.drivable_under_objects=True`` writes the road behind objects into the map; the
loader's ``"drivable"`` policy then marks exactly the object pixels in front of road as obstacles (the top of a
car against the sky stays background: a label nothing in the image shows).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from freespace.core.errors import FreespaceInputError
from freespace.drive.labels import standing_obstacles
from freespace.synth.road_post import develop, draw_hood, hood_mask, mask_polygons
from freespace.synth.road_render import (
    GROUND,
    PART,
    GroundCoords,
    Hits,
    cast,
    ground_coords,
    ground_labels,
    pixel_directions,
    shade,
)
from freespace.synth.road_scene import (
    ALTERNATIVE,
    BACKGROUND,
    CATEGORIES,
    CONDITIONS,
    DIRECT,
    SCENES,
    RoadConfig,
    RoadScene,
    road_scene,
)

#: Object categories the data set loader's default scheme cuts out of the drivable area as obstacles (all of the
#: simulator's categories but ``traffic sign``; each is in ``freespace.drive.labels.BDD_OBSTACLE_CATEGORIES``).
OBSTACLE_CATEGORIES: tuple[str, ...] = ("car", "truck", "bus", "person", "traffic cone")
#: Our four classes.
CLASS_NAMES: tuple[str, ...] = ("background", "ego_lane", "other_lanes", "obstacle")

ClassPolicy = Literal["standing", "drivable", "box", "none", "on_road"]

__all__ = [
    "ALTERNATIVE",
    "BACKGROUND",
    "CATEGORIES",
    "CLASS_NAMES",
    "CONDITIONS",
    "DIRECT",
    "OBSTACLE_CATEGORIES",
    "SCENES",
    "RoadConfig",
    "RoadFrame",
    "road_frame",
]


@dataclass(frozen=True)
class RoadFrame:
    """One simulated road frame and its ground truth (module notes).

    Attributes:
        image: (H, W, 3) uint8 sRGB, before JPEG compression.
        drivable_id: (H, W) uint8 2018 BDD100K drivable ids (0 background, 1 direct, 2 alternative).
        objects: BDD100K-style object labels (module notes), in instance-map order.
        depth: (H, W) float32 metres along the optical axis; 0 = no surface (sky, hood).
        calibration: intrinsics (3x3), ``camera_height_m``, ``pitch_deg``, ``roll_deg``, ``world_from_camera``
            (4x4), frames and conventions (see :meth:`freespace.geometry.camera.RoadCamera.to_simulator_dict`).
        attributes: BDD100K frame attributes ``weather``, ``scene``, ``timeofday``, ``tags`` (list).
        metadata: seed, conditions, road geometry, JPEG quality, ... (JSON-ready).
        instance_map: (H, W) int16 index into ``objects``, -1 where no object is seen.
        road_hidden: (H, W) uint8 drivable ids of the road surface behind objects (the labels the road would have
            with the objects removed), 0 elsewhere.
    """

    image: np.ndarray
    drivable_id: np.ndarray
    objects: list[dict[str, Any]]
    depth: np.ndarray
    calibration: dict[str, Any]
    attributes: dict[str, Any]
    metadata: dict[str, Any]
    instance_map: np.ndarray = field(repr=False)
    road_hidden: np.ndarray = field(repr=False)

    def _obstacle_ids(self) -> list[int]:
        """Indices into ``objects`` of those whose category is in :data:`OBSTACLE_CATEGORIES`."""
        return [i for i, ob in enumerate(self.objects) if ob["category"] in OBSTACLE_CATEGORIES]

    def obstacle_mask(self) -> np.ndarray:
        """(H, W) bool: pixels of objects whose category is in :data:`OBSTACLE_CATEGORIES`."""
        ids = self._obstacle_ids()
        if not ids:
            return np.zeros(self.drivable_id.shape, dtype=bool)
        lut = np.zeros(len(self.objects) + 1, dtype=bool)
        lut[np.asarray(ids) + 1] = True
        return lut[self.instance_map.astype(np.int64) + 1]

    def class_map(self, policy: ClassPolicy = "standing") -> np.ndarray:
        """The 4-class map: 0 background, 1 ego lane, 2 other lanes, 3 obstacle; (H, W) uint8.

        The drivable ids become classes 0, 1, 2; obstacle pixels (:meth:`obstacle_mask`) become 3 where the policy
        says, as :func:`freespace.drive.labels.merge_bdd` does with the written labels:

        * ``"standing"`` (the loader's default): every pixel of each object that stands on the drivable area
          (:func:`freespace.drive.labels.standing_obstacles`, object by object).
        * ``"drivable"``: where they cover drivable area. With BDD100K-style maps
          (``drivable_under_objects=False``) objects are never on the visible drivable area, so no pixel is an
          obstacle; with ``drivable_under_objects=True`` exactly the object pixels in front of road are.
        * ``"box"``: every obstacle pixel.
        * ``"none"``: none.
        * ``"on_road"`` (simulator only): object pixels in front of road surface, whatever the written map holds.

        Raises:
            FreespaceInputError: an unknown policy.
        """
        if policy not in ("standing", "drivable", "box", "none", "on_road"):
            raise FreespaceInputError(
                f"policy must be 'standing', 'drivable', 'box', 'none' or 'on_road', got {policy!r}"
            )
        out = self.drivable_id.copy()
        if policy == "none":
            return out
        if policy == "standing":
            ids = self._obstacle_ids()
            masks = self.instance_map[None] == np.asarray(ids, dtype=np.int16).reshape(-1, 1, 1)
            known = [self.objects[i]["attributes"].get("onDrivable") for i in ids]
            mask = standing_obstacles(self.drivable_id, masks, known)
        else:
            mask = self.obstacle_mask()
            if policy == "drivable":
                mask &= self.drivable_id != BACKGROUND
            elif policy == "on_road":
                mask &= (self.road_hidden != BACKGROUND) | (self.drivable_id != BACKGROUND)
        out[mask] = 3
        return out


def road_frame(seed: int, config: RoadConfig = RoadConfig()) -> RoadFrame:  # noqa: B008 (frozen dataclass)
    """Simulate one road frame.

    Args:
        seed: integer >= 0; the same seed and config give the same bytes.
        config: what to draw (:class:`~freespace.synth.road_scene.RoadConfig`).

    Returns:
        The frame (see :class:`RoadFrame` and the module notes).

    Raises:
        FreespaceInputError: a bad seed or config.
    """
    scene = road_scene(seed, config)
    return render_frame(scene, config)


def render_frame(scene: RoadScene, config: RoadConfig = RoadConfig()) -> RoadFrame:  # noqa: B008
    """Render a drawn scene into a :class:`RoadFrame` (see :func:`road_frame`)."""
    cam = scene.camera
    dirs = pixel_directions(scene)
    hits, t_ground = cast(scene, dirs)
    hood, cover = hood_mask(scene)
    coords = ground_coords(scene, dirs, t_ground)
    drivable, road_hidden, obj_of_pixel = _drivable_truth(scene, config, hits, t_ground, coords, hood)
    # Depth: z along the optical axis; 0 for sky and hood.
    depth = np.where(np.isfinite(hits.t) & ~hood, hits.t, 0.0).astype(np.float32)
    # Image.
    radiance, emissive, wet = shade(scene, hits, dirs, coords)
    radiance = draw_hood(scene, radiance, cover)
    emissive = emissive * (1.0 - cover[..., None])
    wet = wet * (1.0 - cover)
    image = develop(scene, radiance, emissive, wet)
    objects, instance = _object_labels(scene, obj_of_pixel)
    return RoadFrame(
        image=image,
        drivable_id=drivable,
        objects=objects,
        depth=depth,
        calibration=cam.to_simulator_dict(),
        attributes=scene.attributes,
        metadata=_frame_metadata(scene, config),
        instance_map=instance,
        road_hidden=road_hidden,
    )


def _drivable_truth(
    scene: RoadScene,
    config: RoadConfig,
    hits: Hits,
    t_ground: np.ndarray,
    coords: GroundCoords,
    hood: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the drivable ids (H, W) uint8 of the road each pixel sees (and behind objects, with
    ``drivable_under_objects``), the drivable ids (H, W) uint8 of the road behind objects, the index (H, W) int32
    into ``scene.objects`` of the object each pixel sees, -1 elsewhere and on the hood)."""
    H, W = scene.camera.height, scene.camera.width
    finite = coords.hit
    labels = np.zeros((H, W), dtype=np.uint8)
    labels_under = np.zeros((H, W), dtype=np.uint8)  # the road under objects: the ego lane does not stop there
    s32, d32 = coords.s[finite], coords.d[finite]
    labels[finite] = ground_labels(scene, s32, d32)
    labels_under[finite] = ground_labels(scene, s32, d32, stop_at_lead=False)
    visible = (hits.kind == GROUND) & ~hood
    part_obj = np.array([p.obj for p in scene.parts] + [-1], dtype=np.int32)
    obj_of_pixel = np.where(hits.kind == PART, part_obj[hits.index], -1)
    obj_of_pixel[hood] = -1
    behind = (obj_of_pixel >= 0) & finite & (t_ground < hits.t_scenery) & ~hood
    drivable = np.where(visible, labels, BACKGROUND).astype(np.uint8)
    road_hidden = np.where(behind, labels_under, BACKGROUND).astype(np.uint8)
    if config.drivable_under_objects:
        drivable = np.where(behind, labels_under, drivable).astype(np.uint8)
    return drivable, road_hidden, obj_of_pixel


def _object_labels(scene: RoadScene, obj_of_pixel: np.ndarray) -> tuple[list[dict[str, Any]], np.ndarray]:
    """(the BDD100K-style labels of the visible objects, in scene order, with exact outlines; the instance map
    (H, W) int16 into that list, -1 where no object is seen) of the object index map ``obj_of_pixel`` (H, W)."""
    H, W = obj_of_pixel.shape
    objects: list[dict[str, Any]] = []
    instance = np.full((H, W), -1, dtype=np.int16)
    seen = np.unique(obj_of_pixel[obj_of_pixel >= 0])
    # Where each object stands: the lane label under its centre, the ego lane past the vehicle ahead included.
    centre_s = np.array([ob.s for ob in scene.objects], dtype=np.float32)
    centre_d = np.array([ob.d for ob in scene.objects], dtype=np.float32)
    on_drivable = ground_labels(scene, centre_s, centre_d, stop_at_lead=False) != BACKGROUND
    for k in seen.tolist():
        ob = scene.objects[k]
        mask = obj_of_pixel == k
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        polys = mask_polygons(mask)
        instance[mask] = len(objects)
        x, z = scene.road.to_world(ob.s, ob.d)
        truncated = bool(rows[0] == 0 or cols[0] == 0 or rows[-1] == H - 1 or cols[-1] == W - 1)
        objects.append(
            {
                "category": ob.category,
                "box2d": {
                    "x1": float(cols[0]),
                    "y1": float(rows[0]),
                    "x2": float(cols[-1] + 1),
                    "y2": float(rows[-1] + 1),
                },
                "poly2d": [{"vertices": p, "types": "L" * len(p), "closed": True} for p in polys],
                "attributes": {
                    "truncated": truncated,
                    "distance_m": round(float(np.hypot(x, z)), 3),
                    "oncoming": bool(ob.oncoming),
                    "pixels": int(mask.sum()),
                    "onDrivable": bool(on_drivable[k]),
                },
            }
        )
    return objects, instance


def _frame_metadata(scene: RoadScene, config: RoadConfig) -> dict[str, Any]:
    """The frame's JSON-ready metadata: seed, scene, conditions, look, road geometry, hood, JPEG quality."""
    road = scene.road
    return {
        "seed": scene.seed,
        "scene": scene.scene,
        "conditions": list(scene.conditions),
        "timeofday": scene.look.timeofday,
        "weather": scene.look.weather,
        "curvature_per_m": road.curvature,
        "camera_lateral_m": road.d_cam,
        "camera_yaw_deg": float(np.degrees(road.yaw)),
        "ego_lane_m": list(road.ego_lane),
        "lanes_ego_side": len(road.lanes),
        "lanes_other_side": len(road.opposite_lanes),
        "lane_width_m": road.ego_lane[1] - road.ego_lane[0],
        "lead_vehicle_rear_m": None if not np.isfinite(road.lead_s) else float(road.lead_s),
        "crossing_m": None if road.crossing is None else list(road.crossing),
        "hood": scene.look.hood is not None,
        "jpeg_quality": scene.look.jpeg_quality,
        "depth_sky": 0.0,
        "drivable_under_objects": config.drivable_under_objects,
        "objects_in_scene": len(scene.objects),
    }

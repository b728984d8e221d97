"""Camera models, flat-ground projection, the free-space boundary and its distances, LiDAR depth images.

Frames: camera x right, y down, z forward; road X right (lateral), Y forward (longitudinal), Z up, origin on the
road below the camera (see :mod:`freespace.geometry.camera`). Distances in metres, angles in radians unless a
name ends in ``_deg``.

camera = RoadCamera.from_json("calib.json")            # or RoadCamera.from_kitti(...), RoadCamera.preset("bdd100k")
camera = CalibrationSource("bdd100k").for_size((H, W))  # a preset, JSON or KITTI .txt, fitted to the image
longitudinal, lateral = ground_distance(camera)         # (H, W) metres, NaN at or above the horizon
boundary = free_boundary(class_map, {1, 2})             # (W,) last free row per column (H: none)
metres = boundary_distances(camera, boundary)           # (W,) metres
ahead = free_ahead(camera, class_map, {1})              # float metres or None
ahead, ended = free_ahead_extent(camera, class_map, {1}, max_distance_m=100.0)  # ended: False = lower bound
"""

from freespace.geometry.camera import CalibrationSource, RoadCamera, angles_from_rotation, rotation_road_from_camera
from freespace.geometry.freespace import (
    DEFAULT_CORRIDOR_M,
    DEFAULT_MAX_DISTANCE_M,
    birdseye_polygon,
    boundary_distances,
    free_ahead,
    free_ahead_extent,
    free_boundary,
)
from freespace.geometry.ground import (
    GroundDistance,
    PitchErrorRow,
    format_pitch_sensitivity,
    ground_distance,
    ground_inverse_depth,
    ground_to_pixel,
    horizon_row,
    pitch_error_sensitivity,
    pixel_to_ground,
)
from freespace.geometry.lidar import kitti_velo_to_image, project_velodyne

__all__ = [
    "DEFAULT_CORRIDOR_M",
    "DEFAULT_MAX_DISTANCE_M",
    "CalibrationSource",
    "GroundDistance",
    "PitchErrorRow",
    "RoadCamera",
    "angles_from_rotation",
    "birdseye_polygon",
    "boundary_distances",
    "format_pitch_sensitivity",
    "free_ahead",
    "free_ahead_extent",
    "free_boundary",
    "ground_distance",
    "ground_inverse_depth",
    "ground_to_pixel",
    "horizon_row",
    "kitti_velo_to_image",
    "pitch_error_sensitivity",
    "pixel_to_ground",
    "project_velodyne",
    "rotation_road_from_camera",
]

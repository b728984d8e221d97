"""Simulators and sensor models: procedural scenes by ray casting and a RealSense D435 depth model.

Frame: sensor frame, metres: x right, y down, z forward. Barn scenes for collision prediction are in
:mod:`freespace.synth.barn`; the data set generator is :func:`freespace.synth.barn_dataset.generate_barn_dataset`.
"""

from freespace.synth.barn import (
    CLASSES,
    FENCE_KINDS,
    BarnConfig,
    BarnFrame,
    BarnLayout,
    Cow,
    FeedPile,
    Fence,
    barn_frame,
    barn_scene,
    face_depth,
)
from freespace.synth.depth_camera import RESOLUTIONS, D435Config, render_depth
from freespace.synth.fence import FenceConfig, fence_face_z, fence_scene
from freespace.synth.raycast import (
    Box,
    Cylinder,
    Ellipsoid,
    Plane,
    Primitive,
    Scene,
    cast_rays,
    pixel_rays,
    render_scene,
    render_scene_ids,
)
from freespace.synth.road import OBSTACLE_CATEGORIES, RoadFrame, road_frame
from freespace.synth.road_dataset import generate_road_dataset
from freespace.synth.road_scene import RoadConfig, RoadScene, road_scene

__all__ = [
    "CLASSES",
    "FENCE_KINDS",
    "OBSTACLE_CATEGORIES",
    "RESOLUTIONS",
    "BarnConfig",
    "BarnFrame",
    "BarnLayout",
    "Box",
    "Cow",
    "Cylinder",
    "D435Config",
    "Ellipsoid",
    "FeedPile",
    "Fence",
    "FenceConfig",
    "Plane",
    "Primitive",
    "RoadConfig",
    "RoadFrame",
    "RoadScene",
    "Scene",
    "barn_frame",
    "barn_scene",
    "cast_rays",
    "face_depth",
    "fence_face_z",
    "fence_scene",
    "generate_road_dataset",
    "pixel_rays",
    "render_depth",
    "render_scene",
    "render_scene_ids",
    "road_frame",
    "road_scene",
]

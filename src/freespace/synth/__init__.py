"""Simulators and sensor models: procedural scenes by ray casting and a RealSense D435 depth model.

Frame: sensor frame, metres: x right, y down, z forward.
"""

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

__all__ = [
    "RESOLUTIONS",
    "Box",
    "Cylinder",
    "D435Config",
    "Ellipsoid",
    "FenceConfig",
    "Plane",
    "Primitive",
    "Scene",
    "cast_rays",
    "fence_face_z",
    "fence_scene",
    "pixel_rays",
    "render_depth",
    "render_scene",
    "render_scene_ids",
]

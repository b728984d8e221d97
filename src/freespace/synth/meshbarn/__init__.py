"""A second barn simulator, for testing only: feed fences, cows, feed and clutter as triangle meshes, rendered
by a NumPy z-buffer rasteriser and seen through a disparity-domain D435-like stereo model.

It shares no geometry with :mod:`freespace.synth.barn` (the simulator the collision networks are trained on):
other fence designs (diagonal headlocks that may lean, cable fences, welded mesh panels, wooden boards,
tubular gates), cows lofted from swept profiles, feed as noise height fields (spread, windrows, heaps, heavy
windrows), sloped floors with edges and wet patches, clutter (trough, tub, a person's legs, a column), its own
camera poses (with roll) and sensor model. The label rule is the same, with margins between the classes
(:mod:`freespace.synth.meshbarn.scene`), so a model's accuracy here measures how it does on barns its
simulator did not make.

Modules, in the order of the data flow: ``mesh`` (triangle meshes), ``fences`` and ``cows`` (the objects),
``raster`` (ideal depth), ``stereo`` (the sensor), ``scene`` (random frames and labels), ``dataset`` (the
freespace-barn folder).
"""

from freespace.synth.meshbarn.dataset import GENERATOR, generate_mesh_barn_dataset
from freespace.synth.meshbarn.fences import FENCE_DESIGNS
from freespace.synth.meshbarn.mesh import Mesh
from freespace.synth.meshbarn.raster import rasterize
from freespace.synth.meshbarn.scene import (
    CLUTTER_KINDS,
    FEED_KINDS,
    PART_NAMES,
    MeshBarnConfig,
    MeshBarnFrame,
    MeshScene,
    mesh_barn_frame,
    render_parts,
    seen_protrusion,
)
from freespace.synth.meshbarn.stereo import StereoParams, measurable, stereo_depth

__all__ = [
    "CLUTTER_KINDS",
    "FEED_KINDS",
    "FENCE_DESIGNS",
    "GENERATOR",
    "PART_NAMES",
    "Mesh",
    "MeshBarnConfig",
    "MeshBarnFrame",
    "MeshScene",
    "StereoParams",
    "generate_mesh_barn_dataset",
    "measurable",
    "mesh_barn_frame",
    "rasterize",
    "render_parts",
    "seen_protrusion",
    "stereo_depth",
]

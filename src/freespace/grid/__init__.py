"""Collision Grid Maps: GridSpec, the single-frame map (native kernel + NumPy reference), fusion and storage.

Frame and layout: sensor frame x right, y down, z forward, metres; arrays (C, H, W) with H along y, W along x.
"""

from freespace.grid.cgm import (
    BACKENDS,
    Accumulator,
    collision_grid_map,
    collision_grid_maps,
    depth_to_cgm,
)
from freespace.grid.fusion import FusedCGM, LogOddsConfig
from freespace.grid.spec import GridSpec
from freespace.grid.storage import CGMFile, encode_cgm, load_cgm, save_cgm

__all__ = [
    "BACKENDS",
    "Accumulator",
    "CGMFile",
    "FusedCGM",
    "GridSpec",
    "LogOddsConfig",
    "collision_grid_map",
    "collision_grid_maps",
    "depth_to_cgm",
    "encode_cgm",
    "load_cgm",
    "save_cgm",
]

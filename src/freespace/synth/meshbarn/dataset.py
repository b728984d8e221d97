"""Write a mesh-barn test set in the freespace-barn layout (:mod:`freespace.io.barn` reads it).

The set is for evaluation only: every frame is in the test split, the training split is empty, and the card
says ``"generator": "mesh"`` and ``"test_only": true``. Files as :mod:`freespace.synth.barn_dataset` writes
them: ``card.json`` (removed first, written last, with the size and SHA-256 of every other file),
``{train,test}.cgm.npz`` (CGM batches with per-frame metadata), ``{train,test}.vox.npz`` (VoxNet occupancy),
and with ``save_clouds`` ``clouds/test_<index>.ply`` (binary PLY, float32 x, y, z, sensor frame, metres).

Frame ``index`` of class ``label`` has the seed :func:`~freespace.synth.barn_dataset.frame_seed` ``(seed,
"test", label, index)``; the split is shuffled with ``SeedSequence(seed, spawn_key=(1, 2, 0))`` so the classes
interleave. A frame depends on its seed only and the NPZ files have fixed zip timestamps, so the same
arguments give the same bytes whatever ``workers`` is.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import sys
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from freespace import __version__
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.core.pool import process_pool
from freespace.grid import storage
from freespace.grid.cgm import depth_to_cgm
from freespace.grid.spec import GridSpec
from freespace.grid.voxel import MAX_VOXELS_PER_AXIS, voxel_grid
from freespace.io.barn import CARD, CLASSES, FORMAT, SPLITS, VERSION
from freespace.io.depth import depth_to_points
from freespace.io.ply import write_ply
from freespace.synth.barn_dataset import BARN_SPEC, frame_seed
from freespace.synth.meshbarn.scene import MeshBarnConfig, mesh_barn_frame
from freespace.synth.meshbarn.stereo import StereoParams

GENERATOR = "mesh"
LABEL_RULE = (
    "label 1 (collision) iff at least 10 pixels of the ideal, noise-free render see a cow part (head, ears, "
    "horns, neck, body, legs) at points p with protrusion(p) >= 0.05 m, protrusion(p) = z_face(p_x, p_y) - p_z the "
    "distance in front of the fence's front-face plane along the sensor's z axis, each p inside label_region "
    "(sensor frame, default GridSpec: -0.75 <= x < 0.75, -0.5 <= y < 0.5, 0 < z <= 2 m) and each pixel measurable "
    "(in range, seen by the right imager, right of the left band). Margins: in a collision frame every cow reaching "
    "through reaches 0.15-0.50 m and at least 10 measurable pixels see a cow 0.10 m or more out; every other cow, "
    "and every cow of a no-collision frame, lies wholly at least 0.05 m behind the face plane. Feed, floor, fence, "
    "trough, tub, person and column never count. Computed from the scene geometry."
)
#: The scene configuration used when none is given.
DEFAULT_CONFIG = MeshBarnConfig()
SPLIT_RULE = (
    "test only: every frame in the test split, the training split empty. Frame seed = SeedSequence(seed, "
    "spawn_key=(1, label, index)).generate_state(1, uint64)[0] >> 11; the split shuffled with SeedSequence(seed, "
    "spawn_key=(1, 2, 0))."
)


@dataclass(frozen=True)
class _Settings:
    spec: GridSpec
    voxel_size: int
    config: MeshBarnConfig
    clouds_dir: str | None


def _make_frame(settings: _Settings, job: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """One frame's CGM (2, H, W) float32, voxels (D, D, D) uint8 and metadata; top level, so spawn can pickle it."""
    index, seed, label = job
    frame = mesh_barn_frame(seed, bool(label), settings.config)
    scale = frame.params.depth_scale
    cgm = depth_to_cgm(frame.depth, frame.intrinsics, settings.spec, scale)
    points = depth_to_points(frame.depth.astype(np.float64) * scale, frame.intrinsics)
    voxels = voxel_grid(points, settings.spec, settings.voxel_size).astype(np.uint8)
    meta = {**frame.metadata, "split": "test", "index": index}
    if settings.clouds_dir is not None:
        name = f"test_{index}.ply"
        write_ply(Path(settings.clouds_dir) / name, points.astype(np.float32))
        meta["cloud"] = f"clouds/{name}"
    return cgm, voxels, meta


def _write(path: Path, data: bytes) -> dict[str, Any]:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _int(value: object, name: str, low: int, high: int | None = None) -> int:
    bad = isinstance(value, bool) or not isinstance(value, int | np.integer)
    if bad or value < low or (high is not None and value > high):  # type: ignore[operator]
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise FreespaceInputError(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)  # type: ignore[arg-type]


def generate_mesh_barn_dataset(
    out_dir: str | os.PathLike[str],
    per_class: int,
    seed: int,
    *,
    spec: GridSpec = BARN_SPEC,
    voxel_size: int = 32,
    save_clouds: bool = False,
    workers: int = 1,
    progress: bool = True,
    config: MeshBarnConfig = DEFAULT_CONFIG,
) -> Path:
    """Generate ``per_class`` mesh-barn frames of each class into ``out_dir`` as a test-only barn data set.

    Args:
        out_dir: output folder (created); an earlier data set there is replaced file by file.
        per_class: frames per class, >= 1.
        seed: integer >= 0; every frame's seed derives from it.
        spec: the CGM grid (default the barn data set's: channel 1 the nearest depth); the voxels span its region.
        voxel_size: voxels per axis.
        save_clouds: also write each frame's cloud as ``clouds/test_<index>.ply``.
        workers: processes (spawned); the bytes do not depend on it.
        progress: a tqdm bar on stderr (only on a terminal).
        config: what the scenes draw from.

    Returns:
        ``out_dir`` as a Path. The card holds what a ``barn generate`` card holds (``format``, ``version``,
        ``seed``, ``per_class``, ``test_fraction`` 1.0, ``counts``, ``spec``, ``voxel_size``, ``camera``,
        ``scene_config``, ``classes``, ``label_rule``, ``split_rule``, ``created_with``, ``clouds``, ``files``)
        and ``generator`` "mesh", ``test_only`` true.

    Raises:
        FreespaceInputError: a bad argument, or ``out_dir`` is a file.
    """
    per_class = _int(per_class, "per_class", 1)
    seed = _int(seed, "seed", 0)
    voxel_size = _int(voxel_size, "voxel_size", 1, MAX_VOXELS_PER_AXIS)
    workers = _int(workers, "workers", 1)
    if not isinstance(spec, GridSpec):
        raise FreespaceInputError(f"spec must be a GridSpec, got {type(spec).__name__}")
    if not isinstance(config, MeshBarnConfig):
        raise FreespaceInputError(f"config must be a MeshBarnConfig, got {type(config).__name__}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FreespaceInputError("not a folder", out)
    out.mkdir(parents=True, exist_ok=True)
    (out / CARD).unlink(missing_ok=True)  # until the new card is written, the folder is no data set

    items = [(label, i) for label in (0, 1) for i in range(per_class)]
    order = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1, 2, 0))).permutation(len(items))
    jobs = [(pos, frame_seed(seed, "test", items[k][0], items[k][1]), items[k][0]) for pos, k in enumerate(order)]
    if len({job[1] for job in jobs}) != len(jobs):
        raise FreespaceInputError(f"seed {seed} gives two frames the same frame seed; choose another seed")

    clouds_dir = out / "clouds" if save_clouds else None
    if clouds_dir is not None:
        clouds_dir.mkdir(exist_ok=True)
    make = functools.partial(
        _make_frame, _Settings(spec, voxel_size, config, None if clouds_dir is None else str(clouds_dir))
    )
    n = len(jobs)
    cgm = np.empty((n, *spec.shape), dtype=np.float32)
    voxels = np.empty((n, *(voxel_size,) * 3), dtype=np.uint8)
    frames: list[dict[str, Any]] = []
    bar = tqdm(total=n, desc="mesh barn frames", unit="frame", file=sys.stderr, disable=None if progress else True)
    pool = process_pool(workers) if workers > 1 else None
    try:
        stream = pool.map(make, jobs, chunksize=2) if pool is not None else map(make, jobs)
        for i, (frame_cgm, frame_voxels, frame_meta) in enumerate(stream):
            cgm[i], voxels[i] = frame_cgm, frame_voxels
            frames.append(frame_meta)
            bar.update(1)
    except BrokenProcessPool as exc:
        raise FreespaceError(
            'a worker process died (out of memory, or a script without an `if __name__ == "__main__":` guard, '
            "which spawned workers need); try workers=1"
        ) from exc
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    files: dict[str, dict[str, Any]] = {}
    labels = np.array([job[2] for job in jobs], dtype=np.int64)
    splits = {
        "train": (np.empty((0, *spec.shape), np.float32), np.empty((0, *(voxel_size,) * 3), np.uint8), [], []),
        "test": (cgm, voxels, labels, frames),
    }
    for split in SPLITS:
        maps, vox, lab, meta_frames = splits[split]
        lab = np.asarray(lab, dtype=np.int64)
        meta = {"labels": lab.tolist(), "frames": meta_frames}
        files[f"{split}.cgm.npz"] = _write(out / f"{split}.cgm.npz", storage.encode_cgm(maps, spec, meta=meta))
        files[f"{split}.vox.npz"] = _write(out / f"{split}.vox.npz", storage.npz_bytes({"voxels": vox, "labels": lab}))

    sensor = StereoParams()
    card = {
        "format": FORMAT,
        "version": VERSION,
        "generator": GENERATOR,
        "test_only": True,
        "seed": seed,
        "per_class": per_class,
        "test_fraction": 1.0,
        "counts": {"train": {name: 0 for name in CLASSES}, "test": {name: per_class for name in CLASSES}},
        "spec": spec.to_dict(),
        "voxel_size": voxel_size,
        "camera": {
            "resolution": "848x480",
            "model": "meshbarn stereo (disparity noise, flying pixels, speckle, left band)",
            "baseline_m": sensor.baseline_m,
            "min_range_m": sensor.min_range_m,
            "max_range_m": sensor.max_range_m,
            "subpixel_steps": sensor.subpixel_steps,
            "depth_scale": sensor.depth_scale,
        },
        "scene_config": config.to_dict(),
        "classes": list(CLASSES),
        "label_rule": LABEL_RULE,
        "split_rule": SPLIT_RULE,
        "created_with": __version__,
        "clouds": bool(save_clouds),
        "files": files,
    }
    _write(out / CARD, (json.dumps(card, indent=2, sort_keys=True) + "\n").encode("utf-8"))
    return out

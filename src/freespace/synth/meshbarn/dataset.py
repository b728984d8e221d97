"""Write a mesh-barn test set in the freespace-barn layout (:mod:`freespace.io.barn` reads it).

The set is for evaluation only: every frame is in the test split, the training split is empty, and the card
says ``"generator": "mesh"`` and ``"test_only": true``. Files as :mod:`freespace.synth.barn_dataset` writes
them, whole or not at all (:func:`freespace.synth.dataset_files.dataset_folder`): ``card.json`` (written last,
with the size and SHA-256 of every other file),
``{train,test}.cgm.npz`` (CGM batches with per-frame metadata), ``{train,test}.vox.npz`` (VoxNet occupancy),
and with ``save_clouds`` ``clouds/test_<index>.ply`` (binary PLY, float32 x, y, z, sensor frame, metres).

Frame ``index`` of class ``label`` has the seed :func:`~freespace.synth.barn_dataset.frame_seed` ``(seed,
"test", label, index)``; the split is shuffled with ``SeedSequence(seed, spawn_key=(1, 2, 0))`` so the classes
interleave. A frame depends on its seed only and the NPZ files have fixed zip timestamps, so the same
arguments give the same bytes whatever ``workers`` is.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Unpack

import numpy as np

from freespace.grid.cgm import depth_to_cgm
from freespace.grid.spec import GridSpec
from freespace.synth.barn_dataset import (
    BarnSetOutputs,
    FrameFiles,
    Job,
    barn_card,
    barn_set_outputs,
    check_barn_counts,
    check_distinct_seeds,
    split_jobs,
    write_splits,
)
from freespace.synth.dataset_files import check_type, dataset_folder, progress_bar, write_card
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
    files: FrameFiles
    config: MeshBarnConfig


def _make_frame(settings: _Settings, job: Job) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """One frame's CGM (2, H, W) float32, voxels (D, D, D) uint8 and metadata; top level, so spawn can pickle it."""
    split, index, seed, label = job
    frame = mesh_barn_frame(seed, bool(label), settings.config)
    scale = frame.params.depth_scale
    cgm = depth_to_cgm(frame.depth, frame.intrinsics, settings.files.spec, scale)
    meta = {**frame.metadata, "split": split, "index": index}
    voxels, meta = settings.files.voxels_and_cloud(frame.depth.astype(np.float64) * scale, frame.intrinsics, meta)
    return cgm, voxels, meta


def _camera_card() -> dict[str, Any]:
    """The card's ``camera``: the stereo model's fixed settings."""
    sensor = StereoParams()
    return {
        "resolution": "848x480",
        "model": "meshbarn stereo (disparity noise, flying pixels, speckle, left band)",
        "baseline_m": sensor.baseline_m,
        "min_range_m": sensor.min_range_m,
        "max_range_m": sensor.max_range_m,
        "subpixel_steps": sensor.subpixel_steps,
        "depth_scale": sensor.depth_scale,
    }


def generate_mesh_barn_dataset(
    out_dir: str | os.PathLike[str],
    per_class: int,
    seed: int,
    *,
    config: MeshBarnConfig = DEFAULT_CONFIG,
    **outputs: Unpack[BarnSetOutputs],
) -> Path:
    """Generate ``per_class`` mesh-barn frames of each class into ``out_dir`` as a test-only barn data set.

    Args:
        out_dir, seed: as for every data-set writer (:mod:`freespace.synth.dataset_files`).
        per_class: frames per class, >= 1.
        config: what the scenes draw from.
        outputs: what each frame writes and how, as for every barn data set (:class:`BarnSetOutputs`:
            ``spec``, ``voxel_size``, ``save_clouds`` (as ``clouds/test_<index>.ply``), and
            :class:`~freespace.synth.dataset_files.SetWriting`'s ``workers``, ``progress``, ``overwrite``).

    Returns:
        ``out_dir`` as a Path. The card holds what a ``barn generate`` card holds (``format``, ``version``,
        ``seed``, ``per_class``, ``test_fraction`` 1.0, ``counts``, ``spec``, ``voxel_size``, ``camera``,
        ``scene_config``, ``classes``, ``label_rule``, ``split_rule``, ``created_with``, ``clouds``, ``files``)
        and ``generator`` "mesh", ``test_only`` true.

    Raises:
        FreespaceInputError: a bad argument, or ``out_dir`` is a file or holds anything without ``overwrite``.
    """
    out = barn_set_outputs(outputs, "generate_mesh_barn_dataset")
    spec, save_clouds, progress = out["spec"], out["save_clouds"], out["progress"]
    per_class, seed, voxel_size, workers = check_barn_counts(per_class, seed, out["voxel_size"], out["workers"])
    check_type(spec, GridSpec, "spec")
    check_type(config, MeshBarnConfig, "config")
    jobs = {"train": [], "test": split_jobs(seed, "test", per_class)}
    check_distinct_seeds(jobs, seed)
    with dataset_folder(out_dir, out["overwrite"]) as folder:
        frame_files = FrameFiles.create(folder, spec, voxel_size, save_clouds)
        make = functools.partial(_make_frame, _Settings(frame_files, config))
        bar = progress_bar(2 * per_class, "mesh barn frames", progress)
        files = write_splits(folder, jobs, make, frame_files, workers=workers, bar=bar, chunksize=2)

        card = barn_card(
            frame_files,
            seed,
            per_class,
            {"train": 0, "test": per_class},
            generator=GENERATOR,
            test_only=True,
            test_fraction=1.0,
            camera=_camera_card(),
            scene_config=config.to_dict(),
            label_rule=LABEL_RULE,
            split_rule=SPLIT_RULE,
            files=files,
        )
        write_card(folder, card)
    return Path(out_dir)

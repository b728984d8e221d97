"""Generate the barn collision data set: :func:`barn_frame` frames turned into CGMs and voxel grids, on disk.

Split: ``per_class`` frames of each class; of those, ``n_test = round(per_class * test_fraction)`` (at least 1
when ``test_fraction > 0`` and ``per_class >= 2``, at most ``per_class - 1``) go to the test split and the rest to
train, so the paper's per_class=2000 gives 1800 + 200 per class. Frame ``index`` of class ``label`` in ``split``
has the seed ``SeedSequence(seed, spawn_key=(split_id, label, index)).generate_state(1, uint64) >> 11`` (53
bits: exact in any JSON reader), split_id 0 train, 1 test: train and test seeds come from disjoint spawn keys
(and are checked to differ). Each split is then shuffled with ``SeedSequence(seed, spawn_key=(split_id, 2, 0))``
so the classes interleave. A frame depends on its seed only, so ``workers`` does not change any byte.

Files in ``out_dir`` (written whole or not at all: into a temporary sibling folder renamed onto ``out_dir`` once
``card.json`` is written, last, with the size and SHA-256 of every other file; an ``out_dir`` that holds anything
is refused unless ``overwrite``, which replaces it whole; :func:`freespace.synth.dataset_files.dataset_folder`):

* ``card.json``: what the set is (format ``freespace-barn`` version 1; see :func:`generate_barn_dataset`).
* ``train.cgm.npz``, ``test.cgm.npz``: CGM files (:mod:`freespace.grid.storage`) of the (B, 2, H, W) float32
  batch, ``meta = {"labels": [...], "frames": [per-frame metadata]}``.
* ``train.vox.npz``, ``test.vox.npz``: arrays ``voxels`` (B, D, D, D) uint8 occupancy laid out (z, y, x)
  (:func:`~freespace.grid.voxel.voxel_grid`) and ``labels`` (B,) int64, the same order.
* with ``save_clouds``: ``clouds/<split>_<index>.ply``, the back-projected z16 cloud of every valid pixel
  (binary PLY, float32 x, y, z, sensor frame, metres).

The NPZ files are written with fixed zip timestamps, so the same arguments give the same bytes.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Unpack

import numpy as np
from tqdm import tqdm

from freespace import __version__
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceInputError
from freespace.core.pool import map_jobs, optional_pool
from freespace.grid import storage
from freespace.grid.cgm import depth_to_cgm
from freespace.grid.spec import GridSpec
from freespace.grid.voxel import MAX_VOXELS_PER_AXIS, voxel_grid
from freespace.io.barn import FORMAT, SPLITS, VERSION
from freespace.io.depth import depth_to_points
from freespace.io.ply import write_ply
from freespace.synth.barn import CLASSES, BarnConfig, barn_frame
from freespace.synth.dataset_files import (
    SetWriting,
    check_fraction,
    check_int,
    check_type,
    dataset_folder,
    progress_bar,
    write_card,
    write_recorded,
    writer_keywords,
)

LABEL_RULE = (
    "label 1 (collision) iff at least min_pixels (10) pixels of the ideal, noise-free depth image see a cow part "
    "(skull, muzzle, ears, neck, body or legs) at points p with protrusion(p) >= threshold_m (0.05 m), where "
    "protrusion(p) = z_face(p_x, p_y) - p_z is the distance in front of the fence's front-face plane along the "
    "sensor's z axis, each p inside label_region (sensor frame, default GridSpec: -0.75 <= x < 0.75, "
    "-0.5 <= y < 0.5, 0 < z <= 2 m) and each pixel measurable by the D435 (in range, seen by both imagers). "
    "label 0 (no_collision) frames have no cow part anywhere, seen or not, protruding threshold_m or more (feed, "
    "floor and fence in front of or at the face never count). Scenes with a protrusion >= threshold_m only where "
    "the rule does not see it are in neither class. Computed from the scene geometry, not from drawn parameters."
)
SPLIT_RULE = (
    "per class: n_test = round(per_class * test_fraction), at least 1 when test_fraction > 0 and per_class >= 2, at "
    "most per_class - 1; n_train = per_class - n_test. Frame seed = SeedSequence(seed, spawn_key=(split_id, label, "
    "index)).generate_state(1, uint64)[0] >> 11, split_id 0 train / 1 test; each split shuffled with "
    "SeedSequence(seed, spawn_key=(split_id, 2, 0))."
)

#: The scene configuration used when none is given.
DEFAULT_CONFIG = BarnConfig()

#: A frame's job: (split, position in the split, frame seed, label).
Job = tuple[str, int, int, int]


def split_counts(per_class: int, test_fraction: float) -> dict[str, int]:
    """Frames per class in each split: ``{"train": n, "test": n}`` (rule in the module notes)."""
    n_test = round(per_class * test_fraction)
    if test_fraction > 0 and per_class >= 2:
        n_test = min(max(n_test, 1), per_class - 1)
    return {"train": per_class - n_test, "test": n_test}


def frame_seed(seed: int, split: str, label: int, index: int) -> int:
    """The seed of frame ``index`` of class ``label`` in ``split``: a 53-bit integer from numpy's SeedSequence."""
    key = (SPLITS.index(split), int(label), int(index))
    return int(np.random.SeedSequence(int(seed), spawn_key=key).generate_state(1, np.uint64)[0] >> np.uint64(11))


def split_jobs(seed: int, split: str, n_per_class: int) -> list[Job]:
    """The jobs of a split of ``n_per_class`` frames of each class, in the split's order: the classes interleaved
    by a shuffle seeded with ``SeedSequence(seed, spawn_key=(split_id, 2, 0))``."""
    items = [(label, i) for label in (0, 1) for i in range(n_per_class)]
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(SPLITS.index(split), 2, 0)))
    order = [items[k] for k in rng.permutation(len(items))]
    return [(split, pos, frame_seed(seed, split, label, i), label) for pos, (label, i) in enumerate(order)]


def check_distinct_seeds(jobs: dict[str, list[Job]], seed: int) -> None:
    """Refuse a ``seed`` that gives two frames the same frame seed (53-bit hashes: astronomically unlikely, but
    never silently)."""
    seeds = [job[2] for listed in jobs.values() for job in listed]
    if len(set(seeds)) != len(seeds):
        raise FreespaceInputError(f"seed {seed} gives two frames the same frame seed; choose another seed")


@dataclass(frozen=True)
class FrameFiles:
    """What every frame's files need: the CGM grid, voxels per axis, and the clouds folder (None: no clouds)."""

    spec: GridSpec
    voxel_size: int
    clouds_dir: str | None

    @classmethod
    def create(cls, out: Path, spec: GridSpec, voxel_size: int, save_clouds: bool) -> FrameFiles:
        """The frame files of a data set in ``out``; with ``save_clouds`` its ``clouds/`` folder is made."""
        if not save_clouds:
            return cls(spec, voxel_size, None)
        (out / "clouds").mkdir(exist_ok=True)
        return cls(spec, voxel_size, str(out / "clouds"))

    def voxels_and_cloud(
        self, depth_m: np.ndarray, intrinsics: PinholeIntrinsics, meta: dict[str, Any]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The voxels (D, D, D) uint8 of a depth image (H, W) metres; with a clouds folder the back-projected
        cloud of its valid pixels is written as ``<split>_<index>.ply`` and named in the returned copy of
        ``meta`` (which holds ``split`` and ``index``)."""
        points = depth_to_points(depth_m, intrinsics)
        voxels = voxel_grid(points, self.spec, self.voxel_size).astype(np.uint8)
        if self.clouds_dir is not None:
            name = f"{meta['split']}_{meta['index']}.ply"
            write_ply(Path(self.clouds_dir) / name, points.astype(np.float32))
            meta = {**meta, "cloud": f"clouds/{name}"}
        return voxels, meta


@dataclass(frozen=True)
class _Settings:
    files: FrameFiles
    config: BarnConfig
    sequence: int = 1
    step_m: float = 0.08


def _make_frame(settings: _Settings, job: Job) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """One frame's CGM (2, H, W) float32, voxels (D, D, D) uint8 and metadata; top level, so spawn can pickle it.

    With ``settings.sequence`` K > 1 the CGM is the fused map of an approach of K frames ending on the frame
    (:mod:`freespace.synth.barn_sequence`); the voxels and the cloud are the last frame's."""
    split, index, seed, label = job
    extra: dict[str, Any] = {}
    if settings.sequence > 1:
        from freespace.synth.barn_sequence import barn_approach, fuse_approach

        approach = barn_approach(seed, bool(label), settings.config, settings.sequence, settings.step_m)
        frame = approach.last
        cgm = fuse_approach(approach, settings.files.spec)
        extra["approach"] = {
            "frames": settings.sequence,
            "distances_m": list(approach.distances_m),
            "world_from_sensor": [p.tolist() for p in approach.poses],
        }
    else:
        frame = barn_frame(seed, bool(label), settings.config)
    camera = frame.camera
    if settings.sequence == 1:
        cgm = depth_to_cgm(frame.depth, camera.intrinsics, settings.files.spec, camera.depth_scale)
    meta = {**frame.metadata, **extra, "split": split, "index": index}
    voxels, meta = settings.files.voxels_and_cloud(
        frame.depth.astype(np.float64) * camera.depth_scale, camera.intrinsics, meta
    )
    return cgm, voxels, meta


def write_splits(
    out: Path,
    jobs: dict[str, list[Job]],
    make: Callable[[Job], tuple[np.ndarray, np.ndarray, dict[str, Any]]],
    files: FrameFiles,
    *,
    workers: int,
    bar: tqdm,
    chunksize: int,
) -> dict[str, dict[str, Any]]:
    """Make every split's frames (``make(job)``: CGM, voxels, metadata; in ``workers`` spawned processes) and
    write ``<split>.cgm.npz`` and ``<split>.vox.npz`` for each split of :data:`SPLITS`, an empty one too.

    Returns:
        ``{file name: {"bytes", "sha256"}}`` of the four files.

    Raises:
        FreespaceError: a worker process died.
    """
    spec, shape = files.spec, (files.voxel_size,) * 3
    records: dict[str, dict[str, Any]] = {}
    with bar, optional_pool(workers) as pool:
        for split in SPLITS:
            n = len(jobs[split])
            cgm = np.empty((n, *spec.shape), dtype=np.float32)  # filled in place: the train split is ~0.5 GB
            voxels = np.empty((n, *shape), dtype=np.uint8)
            frames = []
            for i, (frame_cgm, frame_voxels, frame_meta) in enumerate(map_jobs(pool, make, jobs[split], chunksize)):
                cgm[i], voxels[i] = frame_cgm, frame_voxels
                frames.append(frame_meta)
                bar.update(1)
            labels = np.array([job[3] for job in jobs[split]], dtype=np.int64)
            meta = {"labels": labels.tolist(), "frames": frames}
            cgm_bytes = storage.encode_cgm(cgm, spec, meta=meta)
            records[f"{split}.cgm.npz"] = write_recorded(out / f"{split}.cgm.npz", cgm_bytes)
            vox_bytes = storage.npz_bytes({"voxels": voxels, "labels": labels})
            records[f"{split}.vox.npz"] = write_recorded(out / f"{split}.vox.npz", vox_bytes)
    return records


def barn_card(
    frame_files: FrameFiles, seed: int, per_class: int, per_split: dict[str, int], **entries: Any
) -> dict[str, Any]:
    """A barn data set's card: ``format``, ``version``, ``seed``, ``per_class``, ``counts`` (``per_split``
    frames of each class in each split), ``spec``, ``voxel_size``, ``classes``, ``created_with``, ``clouds``,
    and the writer's ``entries`` (its ``camera``, ``scene_config``, rules, ``files``...)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "seed": seed,
        "per_class": per_class,
        "counts": {split: {name: per_split[split] for name in CLASSES} for split in SPLITS},
        "spec": frame_files.spec.to_dict(),
        "voxel_size": frame_files.voxel_size,
        "classes": list(CLASSES),
        "created_with": __version__,
        "clouds": frame_files.clouds_dir is not None,
        **entries,
    }


#: The grid of a barn data set when none is given: the paper's 150 x 100 cells of 0.01 m, channel 1 the nearest
#: depth of each cell's points (``cell_depth="nearest"``) instead of their mean. On the mean, a cell that holds
#: a nose tip and the rail or head behind it reads between them: the default CGMNet recipe reached 89.5 % on
#: the paper-sized set of seed 2020 made of means against 95.0 % on the same frames made of nearest depths
#: (seed 0; docs/collision-experiments.md). ``GridSpec()`` (the mean, as the paper) stays the default
#: of ``cgm build``.
BARN_SPEC: GridSpec = GridSpec(cell_depth="nearest")


def check_barn_counts(
    per_class: object, seed: object, voxel_size: object, workers: object
) -> tuple[int, int, int, int]:
    """``per_class`` (>= 1), ``seed`` (>= 0), ``voxel_size`` (1 to MAX_VOXELS_PER_AXIS) and ``workers`` (>= 1) as
    ints: the counts every barn data-set writer takes."""
    return (
        check_int(per_class, "per_class", 1),
        check_int(seed, "seed", 0),
        check_int(voxel_size, "voxel_size", 1, MAX_VOXELS_PER_AXIS),
        check_int(workers, "workers", 1),
    )


class BarnSetOutputs(SetWriting, total=False):
    """What a barn-layout data set writes for each frame, and how: the keywords every barn data-set writer takes
    (:func:`generate_barn_dataset` and :func:`freespace.synth.meshbarn.generate_mesh_barn_dataset`): these and
    :class:`~freespace.synth.dataset_files.SetWriting`'s, with the defaults :func:`barn_set_outputs` fills in."""

    spec: GridSpec
    """The CGM grid (:data:`BARN_SPEC`: channel 1 the nearest depth); the voxel grid spans its region. Default
    :data:`BARN_SPEC`."""
    voxel_size: int
    """Voxels per axis (VoxNet: 32). Default 32."""
    save_clouds: bool
    """Also write each frame's point cloud as ``clouds/<split>_<index>.ply``. Default False."""


#: The defaults of :class:`BarnSetOutputs`'s own keywords (those of
#: :class:`~freespace.synth.dataset_files.SetWriting` come from :data:`~freespace.synth.dataset_files.SET_WRITING`).
BARN_SET_OUTPUTS: BarnSetOutputs = {"spec": BARN_SPEC, "voxel_size": 32, "save_clouds": False}


def barn_set_outputs(given: Mapping[str, Any], writer: str) -> BarnSetOutputs:
    """``given`` over the defaults of :class:`BarnSetOutputs`.

    Raises:
        TypeError: a keyword that is not one of them (as Python does for a function ``writer``'s signature).
    """
    return BarnSetOutputs(**writer_keywords(given, writer, BARN_SET_OUTPUTS))  # type: ignore[typeddict-item]


def generate_barn_dataset(
    out_dir: str | os.PathLike[str],
    per_class: int,
    seed: int,
    *,
    sequence: int = 1,
    step_m: float = 0.08,
    config: BarnConfig = DEFAULT_CONFIG,
    test_fraction: float = 0.1,
    **outputs: Unpack[BarnSetOutputs],
) -> Path:
    """Generate ``per_class`` frames of each class, split into train and test, and write them to ``out_dir``.

    Args:
        out_dir, seed: as for every data-set writer (:mod:`freespace.synth.dataset_files`; frame seeds in the
            module notes).
        per_class: frames per class, >= 1 (the paper: 2000).
        sequence: 1 (single frames, CGMs of hit counts) or K > 1: each sample is the fused log-odds CGM of an
            approach of K frames ``step_m`` metres apart (:mod:`freespace.synth.barn_sequence`), labelled by
            its last frame; the card then says ``"input_kind": "log_odds"`` and ``"approach"``.
        step_m: the approach's step, metres.
        config: how scenes are drawn and the D435 model.
        test_fraction: share of each class in the test split, in [0, 1).
        outputs: what each frame writes and how (:class:`BarnSetOutputs`: ``spec``, ``voxel_size``,
            ``save_clouds``, and :class:`~freespace.synth.dataset_files.SetWriting`'s ``workers``,
            ``progress``, ``overwrite``).

    Returns:
        ``out_dir`` as a Path. ``card.json`` holds ``format``, ``version``, ``seed``, ``per_class``,
        ``test_fraction``, ``counts`` ({split: {class name: frames}}), ``spec``, ``voxel_size``, ``camera``
        (D435Config fields), ``scene_config`` (BarnConfig fields), ``classes`` (names by label),
        ``label_rule``, ``split_rule``, ``created_with`` (freespace version), ``clouds`` (bool) and ``files``
        ({name: {"bytes", "sha256"}}).
    """
    out = barn_set_outputs(outputs, "generate_barn_dataset")
    spec, save_clouds, progress = out["spec"], out["save_clouds"], out["progress"]
    per_class, seed, voxel_size, workers = check_barn_counts(per_class, seed, out["voxel_size"], out["workers"])
    sequence = check_int(sequence, "sequence", 1, 32)
    if isinstance(step_m, bool) or not isinstance(step_m, int | float) or not 0 < step_m <= 0.5:
        raise FreespaceInputError(f"step_m must be a number in (0, 0.5] metres, got {step_m!r}")
    test_fraction = check_fraction(test_fraction, "test_fraction")
    check_type(spec, GridSpec, "spec")
    check_type(config, BarnConfig, "config")
    counts = split_counts(per_class, test_fraction)
    jobs = {split: split_jobs(seed, split, counts[split]) for split in SPLITS}
    check_distinct_seeds(jobs, seed)
    with dataset_folder(out_dir, out["overwrite"]) as folder:
        frame_files = FrameFiles.create(folder, spec, voxel_size, save_clouds)
        make = functools.partial(_make_frame, _Settings(frame_files, config, sequence, float(step_m)))
        bar = progress_bar(sum(map(len, jobs.values())), "barn frames", progress)
        files = write_splits(folder, jobs, make, frame_files, workers=workers, bar=bar, chunksize=4)

        card = barn_card(
            frame_files,
            seed,
            per_class,
            counts,
            test_fraction=test_fraction,
            camera=dataclasses.asdict(config.camera),
            scene_config=config.to_dict(),
            label_rule=LABEL_RULE,
            split_rule=SPLIT_RULE,
            files=files,
        )
        if sequence > 1:  # single-frame cards read as before
            card["input_kind"] = "log_odds"
            card["approach"] = {"frames": sequence, "step_m": float(step_m)}
        write_card(folder, card)
    return Path(out_dir)

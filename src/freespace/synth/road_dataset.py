"""Write simulated road frames (:func:`~freespace.synth.road.road_frame`) as a BDD100K-layout data set.

Layout under ``out_dir`` (the 2018 BDD100K release's, which :func:`freespace.drive.datasets.load_road_dataset`
with ``format="bdd100k"`` reads), for each split ``train`` and ``val`` and each frame ``<name>`` (``sim-000123``):

* ``images/100k/{split}/<name>.jpg``: the image, JPEG (4:2:0), quality drawn per frame from
  ``RoadConfig.jpeg_quality``;
* ``drivable_maps/labels/{split}/<name>_drivable_id.png``: 8-bit grey, 0 background, 1 direct, 2 alternative;
* ``drivable_maps/color_labels/{split}/<name>_drivable_color.png``: RGB, direct red (255, 0, 0), alternative blue
  (0, 0, 255), background black;
* ``labels/bdd100k_labels_images_{split}.json``: a list of ``{"name": "<name>.jpg", "attributes": {"weather",
  "scene", "timeofday", "tags"}, "timestamp": 10000, "labels": [{"id", "category", "attributes", "poly2d"}]}``,
  frames in name order, objects in the frame's order; each object's ``poly2d`` is its exact visible outline (its
  ``box2d`` is the polygons' pixel extent and is not written: a box would make the loader cut the whole box out);
* ``depth/{split}/<name>_depth.png``: uint16 PNG, metres * 256 rounded (KITTI's depth encoding), 0 = no depth
  (sky, hood, and anything beyond 65535 / 256 = 256 m);
* ``calib/{split}/<name>.json``: the camera (:meth:`~freespace.geometry.camera.RoadCamera.to_simulator_dict`);
* ``card.json``: what the set is: format, seed, n, split rule, counts, the config, and every other file with its
  size and SHA-256. It is written last, and the whole set is written into a temporary sibling folder renamed onto
  ``out_dir`` once complete (:func:`freespace.synth.dataset_files.dataset_folder`): a folder holds a complete data
  set exactly when its card is there.

Frame ``i`` (0-based) is named ``sim-{i:06d}`` and has the seed
``SeedSequence(seed, spawn_key=(i,)).generate_state(1, uint64)[0] >> 11`` (53 bits: exact in any JSON reader).
**Split rule**: ``n_val = round(n * val_fraction)``, at least 1 when ``val_fraction > 0`` and ``n >= 2``, at most
``n - 1``; the last ``n_val`` frames (``i >= n - n_val``) form ``val``, the others ``train``. A frame depends on its
seed only and every file is written from it alone, so ``workers`` changes no byte.
"""

from __future__ import annotations

import functools
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Unpack

import numpy as np
from PIL import Image

from freespace import __version__
from freespace.core.pool import map_jobs, optional_pool
from freespace.synth import dataset_files
from freespace.synth.dataset_files import SetWriting
from freespace.synth.road import RoadFrame, road_frame
from freespace.synth.road_scene import RoadConfig

FORMAT = "freespace-road-bdd100k"
VERSION = 1
SPLITS: tuple[str, ...] = ("train", "val")
#: 2018 BDD100K drivable colours by id.
DRIVABLE_COLORS = np.array([(0, 0, 0), (255, 0, 0), (0, 0, 255)], dtype=np.uint8)
#: Depth PNG scale: stored value = round(metres * DEPTH_SCALE).
DEPTH_SCALE = 256.0
SPLIT_RULE = (
    "n_val = round(n * val_fraction), at least 1 when val_fraction > 0 and n >= 2, at most n - 1; frames "
    "i >= n - n_val form val, the others train. Frame i is sim-{i:06d}, seed "
    "SeedSequence(seed, spawn_key=(i,)).generate_state(1, uint64)[0] >> 11."
)


def frame_seed(seed: int, index: int) -> int:
    """The seed of frame ``index``: a 53-bit integer from numpy's SeedSequence."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(11))


def split_counts(n: int, val_fraction: float) -> dict[str, int]:
    """Frames per split: ``{"train": n_train, "val": n_val}`` (rule in the module notes)."""
    n_val = round(n * val_fraction)
    if val_fraction > 0 and n >= 2:
        n_val = min(max(n_val, 1), n - 1)
    return {"train": n - n_val, "val": n_val}


def frame_name(index: int) -> str:
    """``sim-000123`` for frame 123."""
    return f"sim-{index:06d}"


def encode_png(array: np.ndarray) -> bytes:
    """PNG bytes of an (H, W) uint8 or uint16 or (H, W, 3) uint8 array (zlib level 6: fixed bytes)."""
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an (H, W, 3) uint8 RGB image, 4:2:0 chroma subsampling like BDD100K's."""
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=int(quality), subsampling=2, optimize=False)
    return buf.getvalue()


def depth_png(depth: np.ndarray) -> np.ndarray:
    """Float32 metres (H, W) -> uint16 metres * 256, 0 for no depth and for depths beyond 65535 / 256 m."""
    scaled = np.rint(depth.astype(np.float64) * DEPTH_SCALE)
    ok = (depth > 0) & np.isfinite(depth) & (scaled <= 65535)
    return np.where(ok, scaled, 0).astype(np.uint16)


def bdd_labels(frame: RoadFrame) -> list[dict[str, Any]]:
    """The frame's objects as BDD100K label entries (``id``, ``category``, ``attributes``, ``poly2d``)."""
    out = []
    for i, ob in enumerate(frame.objects):
        out.append(
            {
                "id": i,
                "category": ob["category"],
                "attributes": dict(ob["attributes"]),
                "manualShape": False,
                "manualAttributes": False,
                "poly2d": ob["poly2d"],
            }
        )
    return out


@dataclass(frozen=True)
class _Job:
    out: str
    split: str
    index: int
    seed: int


def _make_frame(config: RoadConfig, job: _Job) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Render and write one frame's files; top level so that spawned workers can run it.

    Returns:
        The frame's BDD100K labels entry and ``{relative path: {"bytes", "sha256"}}`` of its files.
    """
    frame = road_frame(job.seed, config)
    name = frame_name(job.index)
    root = Path(job.out)
    s = job.split
    quality = int(frame.metadata["jpeg_quality"])
    calib = {**frame.calibration, "seed": job.seed, "name": name}
    files = {
        f"images/100k/{s}/{name}.jpg": encode_jpeg(frame.image, quality),
        f"drivable_maps/labels/{s}/{name}_drivable_id.png": encode_png(frame.drivable_id),
        f"drivable_maps/color_labels/{s}/{name}_drivable_color.png": encode_png(DRIVABLE_COLORS[frame.drivable_id]),
        f"depth/{s}/{name}_depth.png": encode_png(depth_png(frame.depth)),
        f"calib/{s}/{name}.json": (json.dumps(calib, indent=1, sort_keys=True) + "\n").encode("utf-8"),
    }
    records = {rel: dataset_files.write_recorded(root / rel, data) for rel, data in files.items()}
    entry = {
        "name": f"{name}.jpg",
        "attributes": dict(frame.attributes),
        "timestamp": 10000,
        "labels": bdd_labels(frame),
        "simulation": {**frame.metadata, "seed": job.seed},
    }
    return entry, records


#: What :func:`generate_road_dataset` draws by default: the simulator's defaults, BDD100K's convention (the drivable
#: maps hold the visible road; the loader's default ``"standing"`` policy makes each object standing on it an
#: obstacle, class 3, from the written polygons).
DATASET_CONFIG = RoadConfig()


def generate_road_dataset(
    out_dir: str | os.PathLike[str],
    n: int,
    seed: int,
    *,
    val_fraction: float = 0.1,
    config: RoadConfig = DATASET_CONFIG,
    **writing: Unpack[SetWriting],
) -> Path:
    """Simulate ``n`` road frames and write them as a BDD100K-layout data set (module notes).

    Args:
        out_dir, seed: as for every data-set writer (:mod:`freespace.synth.dataset_files`; frame seeds in the
            module notes).
        n: number of frames, >= 1.
        val_fraction: share of frames in ``val``, in [0, 1).
        config: how frames are drawn (default :data:`DATASET_CONFIG`).
        writing: how the set is written (:class:`~freespace.synth.dataset_files.SetWriting`: ``workers``,
            ``progress``, ``overwrite``).

    Returns:
        ``out_dir`` as a Path. ``card.json`` holds ``format``, ``version``, ``seed``, ``n``, ``val_fraction``,
        ``split_rule``, ``counts`` ({split: frames}), ``names`` ({split: [names]}), ``config``
        (:meth:`RoadConfig.to_dict`), ``depth_scale``, ``created_with`` and ``files`` ({path: {"bytes",
        "sha256"}}).

    Raises:
        FreespaceInputError: bad arguments, or ``out_dir`` is a file or holds anything without ``overwrite``.
        FreespaceError: a worker process died.
    """
    how = dataset_files.writer_keywords(writing, "generate_road_dataset")
    progress = how["progress"]
    n = dataset_files.check_int(n, "n", 1)
    seed = dataset_files.check_int(seed, "seed", 0)
    workers = dataset_files.check_int(how["workers"], "workers", 1)
    val_fraction = dataset_files.check_fraction(val_fraction, "val_fraction")
    dataset_files.check_type(config, RoadConfig, "config")
    counts = split_counts(n, val_fraction)
    with dataset_files.dataset_folder(out_dir, how["overwrite"]) as out:
        jobs = [_Job(str(out), "train" if i < counts["train"] else "val", i, frame_seed(seed, i)) for i in range(n)]
        for split in SPLITS:  # the loader needs every folder of a split it is asked for, even an empty one
            for folder in ("images/100k", "drivable_maps/labels", "drivable_maps/color_labels", "depth", "calib"):
                if counts[split]:
                    (out / folder / split).mkdir(parents=True, exist_ok=True)
        entries, files = _render(jobs, config, workers, progress)
        for split in SPLITS:
            if counts[split]:
                rel = f"labels/bdd100k_labels_images_{split}.json"
                text = json.dumps(entries[split], separators=(",", ":")) + "\n"
                files[rel] = dataset_files.write_recorded(out / rel, text.encode("utf-8"))
        card = {
            "format": FORMAT,
            "version": VERSION,
            "seed": seed,
            "n": n,
            "val_fraction": val_fraction,
            "split_rule": SPLIT_RULE,
            "counts": counts,
            "names": {split: [e["name"][: -len(".jpg")] for e in entries[split]] for split in SPLITS},
            "config": config.to_dict(),
            "depth_scale": DEPTH_SCALE,
            "depth_encoding": "uint16 PNG, metres * 256, 0 = no depth (sky, hood, beyond 256 m)",
            "drivable_ids": {"0": "background", "1": "direct", "2": "alternative"},
            "created_with": __version__,
            "files": dict(sorted(files.items())),
        }
        dataset_files.write_card(out, card)
    return Path(out_dir)


def _render(
    jobs: list[_Job], config: RoadConfig, workers: int, progress: bool
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, dict[str, Any]]]:
    """Render and write every job's frame (in ``workers`` processes; a progress bar on a terminal): returns
    ({split: the frames' BDD100K labels entries, in job order}, {relative path: {"bytes", "sha256"}})."""
    make = functools.partial(_make_frame, config)
    files: dict[str, dict[str, Any]] = {}
    entries: dict[str, list[dict[str, Any]]] = {split: [] for split in SPLITS}
    bar = dataset_files.progress_bar(len(jobs), "road frames", progress)
    with bar, optional_pool(workers) as pool:
        for job, (entry, records) in zip(jobs, map_jobs(pool, make, jobs, chunksize=2), strict=True):
            entries[job.split].append(entry)
            files.update(records)
            bar.update(1)
    return entries, files

"""Read the barn collision data set written by :func:`freespace.synth.barn_dataset.generate_barn_dataset`.

Labels are int64 class indices into ``card["classes"]`` = ``["no_collision", "collision"]``: 0 no collision,
1 collision. Every array of a split is in the same (shuffled) order: ``cgm[i]``, ``voxels[i]``, ``labels[i]`` and
``frames[i]`` describe one frame.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import refuse_unfinished
from freespace.grid.spec import GridSpec
from freespace.grid.storage import load_cgm
from freespace.io.jsonfile import read_settings

#: The data set's format name and version in ``card.json`` (the generator writes these).
FORMAT = "freespace-barn"
VERSION = 1
SPLITS: tuple[str, ...] = ("train", "test")
#: Class names by label: ``CLASSES[label]`` (0 no collision, 1 collision).
CLASSES: tuple[str, ...] = ("no_collision", "collision")
CARD = "card.json"
#: Voxels per edge of the largest voxel grid a card may name (VoxNet's largest input).
MAX_VOXEL_SIZE = 512
#: The data files of a set, each listed in the card with its size and SHA-256.
DATA_FILES: tuple[str, ...] = tuple(f"{split}.{kind}.npz" for split in SPLITS for kind in ("cgm", "vox"))


@dataclass(frozen=True)
class BarnSplit:
    """One split of the data set, arrays in the same order.

    Attributes:
        cgm: (B, 2, H, W) float32 Collision Grid Maps: channel 0 points per cell, channel 1 mean depth z (m).
        voxels: (B, D, D, D) uint8 occupancy (1 = hit), laid out (z, y, x) over the grid's region.
        labels: (B,) int64: 0 no_collision, 1 collision.
        frames: per-frame metadata (seed, fence kind, distance, protrusion_m, ...), as the generator wrote it.
    """

    cgm: np.ndarray
    voxels: np.ndarray
    labels: np.ndarray
    frames: list[dict[str, Any]]

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def join_splits(parts: Sequence[BarnSplit]) -> BarnSplit:
    """Several splits as one, frames in the order given (arrays concatenated; at least one split)."""
    if not parts:
        raise FreespaceInputError("no barn split to join")
    if len(parts) == 1:
        return parts[0]
    return BarnSplit(
        cgm=np.concatenate([p.cgm for p in parts]),
        voxels=np.concatenate([p.voxels for p in parts]),
        labels=np.concatenate([p.labels for p in parts]),
        frames=[f for p in parts for f in p.frames],
    )


#: What :meth:`BarnDataset.split` takes: a split, or "all" (the test frames, then the training ones).
SPLIT_CHOICES: tuple[str, ...] = ("test", "train", "all")


@dataclass(frozen=True)
class BarnDataset:
    """A loaded data set.

    Attributes:
        path: the folder.
        card: ``card.json`` as a dict (counts, spec, camera, scene config, label rule, ...).
        spec: the grid the CGMs were made on (the voxels span its region).
        train, test: the splits.
    """

    path: Path
    card: dict[str, Any]
    spec: GridSpec
    train: BarnSplit
    test: BarnSplit

    @property
    def classes(self) -> tuple[str, ...]:
        """Class names by label."""
        return tuple(self.card["classes"])

    def split(self, name: str) -> BarnSplit:
        """The split ``name``: "test", "train" or "all" (every frame of the set, the test split first).

        "all" is for a set generated only to evaluate on (a fresh seed): none of its frames was trained on, so
        both of its splits are held out.
        """
        if name not in SPLIT_CHOICES:
            raise FreespaceInputError(f"split must be one of {SPLIT_CHOICES}, got {name!r}")
        if name == "all":
            return join_splits([self.test, self.train])
        return self.test if name == "test" else self.train


def _read_card(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FreespaceInputError(
            "no such file: not a barn data set, or its generation did not finish (card.json is written last)",
            path,
        )
    card = read_settings(path, "data set card")  # no NaN, no infinity, not too deep, 64-bit integers
    if not isinstance(card, dict) or card.get("format") != FORMAT:
        raise FreespaceInputError(f"not a barn data set card (format is not {FORMAT!r})", path)
    if card.get("version") != VERSION:
        raise FreespaceInputError(
            f"barn data set version {validate.show(card.get('version'))}; this freespace reads {VERSION}", path
        )
    missing = [k for k in ("counts", "spec", "voxel_size", "classes", "files") if k not in card]
    if missing:
        raise FreespaceInputError(f"card lacks {', '.join(missing)}", path)
    if card["classes"] != list(CLASSES):
        raise FreespaceInputError(f"classes must be {list(CLASSES)}, got {validate.show(card['classes'])}", path)
    counts = card["counts"]
    if not isinstance(counts, dict) or not set(counts) <= set(SPLITS):
        raise FreespaceInputError(
            f"counts must map {list(SPLITS)} to counts per class, got {validate.show(counts)}", path
        )
    for split, per_class in counts.items():
        if not isinstance(per_class, dict) or not set(per_class) <= set(CLASSES):
            raise FreespaceInputError(
                f"counts.{split} must map {list(CLASSES)} to frames, got {validate.show(per_class)}", path
            )
        for name, n in per_class.items():
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise FreespaceInputError(
                    f"counts.{split}.{name} must be an integer >= 0, got {validate.show(n)}", path
                )
    return card


def _check_file(folder: Path, name: str, entry: object, card_path: Path) -> None:
    path = folder / name
    if not path.is_file():
        raise FreespaceInputError("no such file (listed in card.json)", path)
    if not (isinstance(entry, dict) and isinstance(entry.get("bytes"), int) and isinstance(entry.get("sha256"), str)):
        raise FreespaceInputError(
            f"files entry for {name} must be {{bytes, sha256}}, got {validate.show(entry)}", card_path
        )
    if path.stat().st_size != entry["bytes"]:
        raise FreespaceInputError(
            f"{path.stat().st_size} bytes, card.json says {entry['bytes']}: changed or half-written", path
        )
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    if digest.hexdigest() != entry["sha256"]:
        raise FreespaceInputError("SHA-256 does not match card.json: the file changed after generation", path)


def _read_voxels(path: Path, size: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile) or not {"voxels", "labels"} <= set(z.files):
                got = z.files if isinstance(z, np.lib.npyio.NpzFile) else "a bare array"
                raise FreespaceInputError(f"not a voxel file: arrays {got}, expected 'voxels' and 'labels'", path)
            voxels, labels = z["voxels"], z["labels"]
    except FreespaceInputError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise FreespaceInputError(f"unreadable voxel file ({exc})", path) from exc
    if voxels.dtype != np.uint8 or voxels.ndim != 4 or voxels.shape[1:] != (size,) * 3:
        raise FreespaceInputError(
            f"voxels must be (B, {size}, {size}, {size}) uint8, got {voxels.shape} {voxels.dtype}", path
        )
    if labels.dtype.kind not in "iu" or labels.shape != (voxels.shape[0],):
        raise FreespaceInputError(
            f"labels must be ({voxels.shape[0]},) integers, got {labels.shape} {labels.dtype}", path
        )
    return voxels, labels.astype(np.int64)


def _read_split(folder: Path, split: str, card: dict[str, Any], spec: GridSpec) -> BarnSplit:
    cgm_path, vox_path = folder / f"{split}.cgm.npz", folder / f"{split}.vox.npz"
    cgm_file = load_cgm(cgm_path)
    if cgm_file.spec != spec:
        raise FreespaceInputError(f"grid spec {cgm_file.spec} differs from card.json's {spec}", cgm_path)
    cgm = cgm_file.cgm
    if cgm.ndim != 4:
        raise FreespaceInputError(f"expected a batch (B, 2, H, W) of CGMs, got {cgm.shape}", cgm_path)
    labels_meta, frames = cgm_file.meta.get("labels"), cgm_file.meta.get("frames")
    if (
        not isinstance(labels_meta, list)
        or not isinstance(frames, list)
        or not (len(labels_meta) == len(frames) == cgm.shape[0])
    ):
        raise FreespaceInputError(
            f"meta must hold 'labels' and 'frames' lists of {cgm.shape[0]} entries (one per CGM)", cgm_path
        )
    if not all(isinstance(v, int) and not isinstance(v, bool) and v in (0, 1) for v in labels_meta):
        raise FreespaceInputError("meta labels must be 0 or 1", cgm_path)
    voxels, labels = _read_voxels(vox_path, int(card["voxel_size"]))
    if labels.tolist() != labels_meta:
        raise FreespaceInputError(f"labels differ from those in {cgm_path.name}", vox_path)
    expected = card["counts"].get(split) if isinstance(card["counts"], dict) else None
    have = {name: int(np.count_nonzero(labels == k)) for k, name in enumerate(CLASSES)}
    if expected != have:
        raise FreespaceInputError(f"{split} holds {have} frames per class, card.json says {expected}", vox_path)
    return BarnSplit(cgm=cgm, voxels=voxels, labels=labels, frames=frames)


def load_barn_dataset(path: str | os.PathLike[str]) -> BarnDataset:
    """Load a barn data set folder (``card.json``, ``{train,test}.cgm.npz``, ``{train,test}.vox.npz``).

    Every file is checked against the card (size and SHA-256) and against the others (spec, shapes, labels,
    counts) before anything is returned.

    Raises:
        FreespaceInputError: naming the file that is missing, malformed or inconsistent.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise FreespaceInputError("no such folder" if not folder.exists() else "not a folder", folder)
    refuse_unfinished(folder, "barn data set")  # a generation cut short: its temporary folder
    card_path = folder / CARD
    card = _read_card(card_path)
    try:
        spec = GridSpec.from_dict(card["spec"])
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"bad grid spec: {exc}", card_path) from exc
    size = card["voxel_size"]
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_VOXEL_SIZE:
        raise FreespaceInputError(
            f"voxel_size must be an integer in [1, {MAX_VOXEL_SIZE}] (MAX_VOXEL_SIZE), got {validate.show(size)}",
            card_path,
        )
    if not isinstance(card["files"], dict):
        raise FreespaceInputError("files must be a JSON object", card_path)
    for name in DATA_FILES:  # only these names: a card cannot point the reader elsewhere
        if name not in card["files"]:
            raise FreespaceInputError(f"files lacks {name}", card_path)
        _check_file(folder, name, card["files"][name], card_path)
    train, test = (_read_split(folder, split, card, spec) for split in SPLITS)
    return BarnDataset(path=folder, card=card, spec=spec, train=train, test=test)


def concat_barn_datasets(datasets: list[BarnDataset] | tuple[BarnDataset, ...]) -> BarnDataset:
    """Several loaded barn data sets as one: their training splits joined, and their test splits, in order.

    Every set must share the grid spec and the voxel size (the models read them as one input). Frame seeds come
    from each set's own seed, so sets of different seeds hold different frames; two sets with the same seed,
    counts and scene config hold the same frames and are refused.

    Returns:
        A :class:`BarnDataset` whose ``path`` is the first set's and whose ``card`` is the first's, with
        ``counts`` summed and ``sources`` (path, seed and counts of each set) added. One set is returned as it is.

    Raises:
        FreespaceInputError: no set, a set that differs in spec or voxel size, or the same frames twice (naming the
            set's card).
    """
    sets = list(datasets)
    if not sets:
        raise FreespaceInputError("no barn data set to join")
    if len(sets) == 1:
        return sets[0]
    first = sets[0]
    seen: dict[str, Path] = {}
    for d in sets:
        card_path = d.path / CARD
        if d.spec != first.spec:
            raise FreespaceInputError(
                f"grid spec {d.spec.to_dict()} differs from {first.path}'s {first.spec.to_dict()}", card_path
            )
        if d.card["voxel_size"] != first.card["voxel_size"]:
            raise FreespaceInputError(
                f"voxel size {d.card['voxel_size']} differs from {first.path}'s {first.card['voxel_size']}", card_path
            )
        key = json.dumps({k: d.card.get(k) for k in ("seed", "counts", "scene_config", "camera")}, sort_keys=True)
        if key in seen:
            raise FreespaceInputError(
                f"the same frames as {seen[key]} (same seed {d.card.get('seed')!r}, counts and scene): they would "
                "count double",
                card_path,
            )
        seen[key] = d.path

    def join(split: str) -> BarnSplit:
        return join_splits([getattr(d, split) for d in sets])

    counts: dict[str, dict[str, int]] = {}
    for d in sets:
        for split, per_class in d.card["counts"].items():
            into = counts.setdefault(split, {})
            for name, n in per_class.items():
                into[name] = into.get(name, 0) + int(n)
    sources = [{"path": str(d.path), "seed": d.card.get("seed"), "counts": d.card["counts"]} for d in sets]
    card = {**first.card, "counts": counts, "sources": sources}
    return BarnDataset(path=first.path, card=card, spec=first.spec, train=join("train"), test=join("test"))


__all__ = [
    "CARD",
    "CLASSES",
    "DATA_FILES",
    "FORMAT",
    "SPLITS",
    "SPLIT_CHOICES",
    "VERSION",
    "BarnDataset",
    "BarnSplit",
    "concat_barn_datasets",
    "join_splits",
    "load_barn_dataset",
]

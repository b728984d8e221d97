"""Metric depth maps as 16-bit PNGs (KITTI's encoding) and the image + depth pairs of a road data set.

KITTI's depth benchmark and the road simulator (:mod:`freespace.synth.road_dataset`) store depth the same way::

    stored = round(metres * 256)      uint16 PNG, one channel;  0 = no depth (sky, the car's hood, no lidar return)

so one reader serves both: :func:`read_depth_png` gives (H, W) float32 metres with 0 where there is no depth, and
:func:`write_depth_png` writes a prediction back in the same encoding.

A depth data set (:func:`load_depth_dataset`) pairs each image of a split with its depth map, in the simulator's
BDD100K layout by default::

    images/100k/{split}/<name>.jpg            RGB photo (.jpg, .jpeg or .png)
    depth/{split}/<name>_depth.png            uint16, metres * 256, 0 = no depth
    calib/{split}/<name>.json                 the road camera (optional; a ground-prior DepthNet needs it)

Frames are read on indexing (:class:`DepthDataset`), nothing is loaded up front.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import refuse_unfinished
from freespace.drive.datasets import LazySequence
from freespace.io.depth import read_depth_raw

if TYPE_CHECKING:
    from freespace.geometry.camera import RoadCamera

PathLike = str | os.PathLike[str]

#: KITTI / simulator depth PNG scale: stored value = round(metres * DEPTH_PNG_SCALE).
DEPTH_PNG_SCALE = 256.0
#: Suffixes tried, in order, for a depth map's image.
IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_scale(scale: object) -> float:
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not (0 < scale < float("inf")):
        raise FreespaceInputError(f"depth PNG scale must be a finite number > 0 (units per metre), got {scale!r}")
    return float(scale)


def read_depth_png(path: PathLike, scale: float = DEPTH_PNG_SCALE) -> np.ndarray:
    """Read a 16-bit depth PNG (KITTI / simulator encoding) as metres.

    Args:
        path: a single-channel 16-bit PNG; value v means ``v / scale`` metres, 0 no depth.
        scale: stored units per metre (256 for KITTI and the road simulator).

    Returns:
        (H, W) float32 metres; 0 where there is no depth.

    Raises:
        FreespaceInputError: naming the file: missing, empty, not a PNG (e.g. a PGM or a JPEG), an 8-bit or colour
            PNG, truncated or absurdly large.
    """
    scale = _check_scale(scale)
    p = Path(path)
    if not p.exists():
        raise FreespaceInputError("depth map not found", p)
    if not p.is_file():
        raise FreespaceInputError("depth map is not a regular file", p)
    with open(p, "rb") as f:
        head = f.read(len(_PNG_MAGIC))
    if head != _PNG_MAGIC:
        raise FreespaceInputError("is not a PNG; expected a 16-bit PNG depth map (metres * 256)", p)
    raw = read_depth_raw(p)  # (H, W) uint16; refuses 8-bit, colour and broken PNGs, naming the file
    return (raw.astype(np.float32) / np.float32(scale)).astype(np.float32)


def encode_depth_png(depth: np.ndarray, scale: float = DEPTH_PNG_SCALE) -> np.ndarray:
    """Metres (H, W) -> uint16 ``round(metres * scale)``; 0 for no depth (<= 0, NaN, inf) and beyond 65535 / scale.

    Raises:
        FreespaceInputError: ``depth`` is not a 2-D real array.
    """
    scale = _check_scale(scale)
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind not in "fiu" or depth.size == 0:
        got = f"{depth.shape} {depth.dtype}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise FreespaceInputError(f"depth must be a non-empty (H, W) real array of metres, got {got}")
    d = depth.astype(np.float64)
    with np.errstate(invalid="ignore"):
        scaled = np.rint(d * scale)
        ok = np.isfinite(d) & (d > 0) & (scaled <= 65535)
    return np.where(ok, scaled, 0).astype(np.uint16)


def write_depth_png(path: PathLike, depth: np.ndarray, scale: float = DEPTH_PNG_SCALE) -> Path:
    """Write (H, W) metres as a 16-bit PNG in :func:`encode_depth_png`'s encoding, atomically; returns the path."""
    from PIL import Image

    raw = encode_depth_png(depth, scale)
    final = Path(path)
    with atomic_write(final, suffix=".png") as tmp:
        Image.fromarray(raw).save(tmp, format="PNG")  # uint16 (H, W) -> mode I;16, a 16-bit grey PNG
    return final


# --------------------------------------------------------------------------------------------------- data sets


@dataclass(frozen=True)
class DepthFrame:
    """One image and its metric depth map.

    Attributes:
        image: (H, W, 3) uint8 RGB.
        depth: (H, W) float32 metres, 0 = no depth; the image's size.
        name: the frame's name (image file stem).
        image_path, depth_path: the files.
        calib_path: the frame's camera calibration (freespace / simulator JSON, or a KITTI calib .txt), or None.
    """

    image: np.ndarray
    depth: np.ndarray
    name: str
    image_path: Path
    depth_path: Path
    calib_path: Path | None = None

    def camera(self) -> RoadCamera:
        """The frame's road camera, read from ``calib_path``, at the image's size.

        Raises:
            FreespaceInputError: naming the frame's depth map when it has no calibration, or the calibration file
                when it cannot be read or does not describe an image of this size.
        """
        from freespace.geometry.camera import RoadCamera

        if self.calib_path is None:
            raise FreespaceInputError(
                f"frame {self.name} has no camera calibration (expected calib/<split>/{self.name}.json beside the "
                "depth maps); a ground-prior depth model needs one per frame",
                self.depth_path,
            )
        path = Path(self.calib_path)
        h, w = self.image.shape[:2]
        if path.suffix.lower() == ".txt":  # KITTI: the file holds no image size
            camera = RoadCamera.from_kitti(path, image_size=(w, h))
        else:
            camera = RoadCamera.from_json(path)
        if camera.shape != self.image.shape[:2]:
            raise FreespaceInputError(
                f"the calibration is for {camera.shape[1]} x {camera.shape[0]} images, frame {self.name} is "
                f"{self.image.shape[1]} x {self.image.shape[0]}",
                path,
            )
        return camera


class DepthDataset(LazySequence[DepthFrame]):
    """A split's (image, depth map) file pairs, read into :class:`DepthFrame` on indexing.

    Args:
        pairs: (name, image file, depth file) or (name, image file, depth file, calibration file or None) per
            frame, in order.
        scale: depth PNG units per metre.
        root: the data set folder (recorded in checkpoints and reports), or None.
        split: the split name, or None.
    """

    _item = "frame"

    def __init__(
        self,
        pairs: Sequence[tuple[str, Path, Path]],
        *,
        scale: float = DEPTH_PNG_SCALE,
        root: Path | None = None,
        split: str | None = None,
    ) -> None:
        self.pairs: tuple[tuple[str, Path, Path], ...] = tuple((str(p[0]), Path(p[1]), Path(p[2])) for p in pairs)
        self.calibs: tuple[Path | None, ...] = tuple(None if len(p) < 4 or p[3] is None else Path(p[3]) for p in pairs)
        self.scale = _check_scale(scale)
        self.root = root
        self.split = split

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> DepthFrame:  # type: ignore[override]
        from freespace.io.images import read_rgb

        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise TypeError(f"DepthDataset indices must be integers, got {type(index).__name__}")
        position = self._position(index)
        name, image_path, depth_path = self.pairs[position]
        image = read_rgb(image_path)
        depth = read_depth_png(depth_path, self.scale)
        if depth.shape != image.shape[:2]:
            raise FreespaceInputError(
                f"depth map is {depth.shape[1]} x {depth.shape[0]} pixels, its image {image_path.name} is "
                f"{image.shape[1]} x {image.shape[0]}",
                depth_path,
            )
        return DepthFrame(
            image=image,
            depth=depth,
            name=name,
            image_path=image_path,
            depth_path=depth_path,
            calib_path=self.calibs[position],
        )

    def __repr__(self) -> str:
        return f"DepthDataset({len(self)} frames, split {self.split!r}, root {str(self.root)!r})"

    @property
    def names(self) -> tuple[str, ...]:
        """The frames' names, in order."""
        return tuple(p[0] for p in self.pairs)

    def subset(self, indices: Sequence[int]) -> DepthDataset:
        """The frames at ``indices``, as a data set."""
        return DepthDataset(
            [(*self.pairs[i], self.calibs[i]) for i in indices], scale=self.scale, root=self.root, split=self.split
        )


def load_depth_dataset(
    root: PathLike,
    split: str = "train",
    *,
    images: str = "images/100k/{split}",
    depth: str = "depth/{split}",
    depth_suffix: str = "_depth.png",
    scale: float = DEPTH_PNG_SCALE,
    calib: str = "calib/{split}",
) -> DepthDataset:
    """The (image, depth map) pairs of a split: every ``<name><depth_suffix>`` in the depth folder with its image.

    Args:
        root: the data set folder (the road simulator's output, or anything laid out alike).
        split: the split name, substituted for ``{split}`` in the two folder patterns.
        images, depth: folders of the images and depth maps, relative to ``root``.
        depth_suffix: what follows the frame name in a depth map's file name.
        scale: depth PNG units per metre (256: KITTI and the simulator).
        calib: folder of per-frame camera calibrations ``<name>.json`` (or ``<name>.txt``, KITTI), relative to
            ``root``; frames without one (or without the folder) get ``calib_path`` None.

    Returns:
        The pairs, sorted by name.

    Raises:
        FreespaceInputError: naming the folder or file: ``root`` or a split folder missing, no depth map in the
            split, or a depth map without its image.
    """
    base = Path(root)
    if not base.is_dir():
        raise FreespaceInputError("depth data set folder not found", base)
    refuse_unfinished(base, "depth data set")  # a generation cut short
    if not isinstance(split, str) or not split or "/" in split or split.startswith("."):
        raise FreespaceInputError(f"split must be a plain folder name such as 'train', got {split!r}", base)
    image_dir = base / images.format(split=split)
    depth_dir = base / depth.format(split=split)
    calib_dir = base / calib.format(split=split)
    for folder, what in ((depth_dir, "depth maps"), (image_dir, "images")):
        if not folder.is_dir():
            raise FreespaceInputError(f"no folder of {what} for split {split!r}", folder)
    pairs = []
    for depth_path in sorted(depth_dir.glob(f"*{depth_suffix}")):
        name = depth_path.name[: -len(depth_suffix)]
        image_path = next(
            (image_dir / f"{name}{s}" for s in IMAGE_SUFFIXES if (image_dir / f"{name}{s}").is_file()), None
        )
        if image_path is None:
            raise FreespaceInputError(
                f"depth map without an image: expected {name}{'|'.join(IMAGE_SUFFIXES)} in {image_dir}", depth_path
            )
        calib_path = next(
            (calib_dir / f"{name}{s}" for s in (".json", ".txt") if (calib_dir / f"{name}{s}").is_file()), None
        )
        pairs.append((name, image_path, depth_path, calib_path))
    if not pairs:
        raise FreespaceInputError(f"no depth maps (*{depth_suffix}) for split {split!r}", depth_dir)
    return DepthDataset(pairs, scale=scale, root=base, split=split)


def concat_depth_datasets(datasets: Sequence[DepthDataset]) -> DepthDataset:
    """The frames of several data sets, one after another, as one data set (training on several folders).

    Frames keep their files; names may repeat across folders (training indexes frames, it does not key them by
    name). The result's ``root`` is the common one, or None when they differ; its ``split`` likewise.

    Args:
        datasets: one or more data sets with the same depth PNG scale.

    Returns:
        One data set of ``sum(len(d) for d in datasets)`` frames, in the given order.

    Raises:
        ValueError: no data set given.
        FreespaceInputError: the data sets store depth at different scales (naming the second one's root).
    """
    if not datasets:
        raise ValueError("concat_depth_datasets needs at least one data set")
    first = datasets[0]
    for d in datasets[1:]:
        if d.scale != first.scale:
            raise FreespaceInputError(
                f"depth PNG scale {d.scale} differs from the first data set's {first.scale}: one training run "
                "reads one encoding",
                d.root,
            )
    if len(datasets) == 1:
        return first
    pairs = [(*d.pairs[i], d.calibs[i]) for d in datasets for i in range(len(d))]
    roots = {d.root for d in datasets}
    splits = {d.split for d in datasets}
    return DepthDataset(
        pairs,
        scale=first.scale,
        root=roots.pop() if len(roots) == 1 else None,
        split=splits.pop() if len(splits) == 1 else None,
    )


__all__ = [
    "DEPTH_PNG_SCALE",
    "DepthDataset",
    "DepthFrame",
    "concat_depth_datasets",
    "encode_depth_png",
    "load_depth_dataset",
    "read_depth_png",
    "write_depth_png",
]

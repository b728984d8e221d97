"""Road layouts: statistics of drivable-area maps, and the per-pixel prior they make.

A *layout* is a BDD100K 2018 drivable map, (H, W) uint8: 0 background, 1 direct (the ego lane), 2 alternative
(the other lanes one may move into). What a car sees differs between data sets (where the horizon sits, how
wide the ego lane is at the bonnet, how often other lanes show), so a simulator is compared with real data
through these figures, computed on every map resized to one grid (nearest neighbour, ``size`` (h, w)):

    stats = layout_statistics(read_layouts("bdd100k-layouts", "train"))   # 2000 real maps
    sim = layout_statistics(read_layouts("segtest", "val"))
    compare_layouts(stats, sim)                                           # the differences, by name

and the *layout prior*, each pixel's most frequent class over a set (:func:`layout_prior`), is the baseline a
segmenter that looks at the image has to beat: it answers the same map for every frame.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from freespace.core.errors import FreespaceInputError

#: BDD100K 2018 drivable ids.
BACKGROUND, DIRECT, ALTERNATIVE = 0, 1, 2
#: The grid layouts are compared on: (h, w) = 90 x 160 cells (an 8 x 8 pixel block of a 1280 x 720 frame).
LAYOUT_GRID: tuple[int, int] = (90, 160)
#: Horizontal bands of the image the row profiles are summed over (top to bottom).
BANDS = 9


def _check_map(layout: object, what: str) -> np.ndarray:
    if not isinstance(layout, np.ndarray) or layout.ndim != 2 or layout.dtype != np.uint8 or 0 in layout.shape:
        got = f"{layout.shape} {layout.dtype}" if isinstance(layout, np.ndarray) else type(layout).__name__
        raise FreespaceInputError(f"{what} must be an (H, W) uint8 drivable map, got {got}")
    if layout.max(initial=0) > ALTERNATIVE:
        raise FreespaceInputError(f"{what} holds id {int(layout.max())}; drivable maps use 0, 1 and 2 only")
    return layout


def _resize(m: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    h, w = size
    if m.shape == (h, w):
        return m
    return np.asarray(Image.fromarray(m).resize((w, h), Image.Resampling.NEAREST), dtype=np.uint8)


def resize_layout(layout: np.ndarray, size: tuple[int, int] = LAYOUT_GRID) -> np.ndarray:
    """(H, W) uint8 drivable ids -> (h, w), nearest neighbour (no new ids); ``size`` (h, w)."""
    return _resize(_check_map(layout, "layout"), size)


def read_layouts(root: str | os.PathLike[str], split: str = "train") -> Iterator[tuple[Path, np.ndarray]]:
    """(path, (H, W) uint8 map) of every ``<root>/drivable_maps/labels/<split>/*_drivable_id.png``, sorted.

    Raises:
        FreespaceInputError: the folder is missing or holds no map; a map that is not 8-bit ids 0-2.
    """
    folder = Path(root) / "drivable_maps" / "labels" / split
    if not folder.is_dir():
        raise FreespaceInputError("missing folder: expected BDD100K drivable maps (*_drivable_id.png) here", folder)
    files = sorted(folder.glob("*_drivable_id.png"))
    if not files:
        raise FreespaceInputError("no *_drivable_id.png maps in this folder", folder)
    for path in files:
        try:
            with Image.open(path) as image:
                if image.mode not in ("L", "P"):
                    raise FreespaceInputError(f"a drivable map must be 8-bit ids, got PNG mode {image.mode}", path)
                layout = np.asarray(image, dtype=np.uint8)
        except FreespaceInputError:
            raise
        except (OSError, ValueError) as exc:
            raise FreespaceInputError(f"cannot read this drivable map: {exc}", path) from None
        try:
            yield path, _check_map(layout, "the map")
        except FreespaceInputError as exc:
            raise FreespaceInputError(exc.reason, path) from None


@dataclass(frozen=True)
class LayoutStats:
    """What a set of drivable maps looks like, on one grid.

    Attributes:
        frames: maps counted.
        frequency: (3, h, w) float64, the share of maps holding each id at each cell (sums to 1 over ids).
        with_direct, with_alternative, background_only: shares of maps with any ego-lane cell, any other-lane
            cell, none of either.
        top_rows: (frames,) float64, the highest drivable cell's row of each map as a fraction of the height
            from the top (0 the top row, 1 below the bottom; NaN for a map without drivable area): where the
            road meets the horizon or the first obstacle.
        bottom_direct_width: (frames,) float64, the ego lane's width in the row 85 % down the image, a fraction of
            the width (0 where that row holds none: the bonnet, or no ego lane).
        bottom_direct_centre: (frames,) float64, the centre of those cells minus the image's centre, a fraction of
            the width (NaN where there are none): how far off-centre the ego lane sits in front of the car.
    """

    frames: int
    frequency: np.ndarray
    with_direct: float
    with_alternative: float
    background_only: float
    top_rows: np.ndarray
    bottom_direct_width: np.ndarray
    bottom_direct_centre: np.ndarray

    @property
    def shares(self) -> np.ndarray:
        """(3,) the share of all cells of each id: background, direct, alternative."""
        return self.frequency.mean(axis=(1, 2))

    def band_profile(self, ids: tuple[int, ...] = (DIRECT, ALTERNATIVE)) -> np.ndarray:
        """(BANDS,) the share of cells holding any of ``ids`` in each horizontal band, top to bottom."""
        rows = self.frequency[list(ids)].sum(axis=0).mean(axis=1)  # (h,)
        return np.array([band.mean() for band in np.array_split(rows, BANDS)])

    def to_dict(self) -> dict[str, object]:
        """The scalar figures and the band profiles (JSON-ready; NaN as None)."""

        def median(a: np.ndarray) -> float | None:
            a = a[np.isfinite(a)]
            return float(np.median(a)) if a.size else None

        present = self.bottom_direct_width[self.bottom_direct_width > 0]
        return {
            "frames": self.frames,
            "grid": list(self.frequency.shape[1:]),
            "share_background": float(self.shares[BACKGROUND]),
            "share_direct": float(self.shares[DIRECT]),
            "share_alternative": float(self.shares[ALTERNATIVE]),
            "with_direct": self.with_direct,
            "with_alternative": self.with_alternative,
            "background_only": self.background_only,
            "top_row_median": median(self.top_rows),
            "bottom_direct_width_median": median(present) if present.size else None,
            "bottom_direct_offset_median": median(np.abs(self.bottom_direct_centre)),
            "bands_drivable": self.band_profile().tolist(),
            "bands_direct": self.band_profile((DIRECT,)).tolist(),
            "bands_alternative": self.band_profile((ALTERNATIVE,)).tolist(),
        }


def layout_statistics(layouts: Iterable[np.ndarray], size: tuple[int, int] = LAYOUT_GRID) -> LayoutStats:
    """:class:`LayoutStats` of drivable maps ((H, W) uint8 ids 0-2, any sizes), each resized to ``size`` (h, w).

    Raises:
        FreespaceInputError: no maps, or one that is not an (H, W) uint8 map of ids 0-2.
    """
    h, w = size
    counts = np.zeros((3, h, w), np.int64)
    top, width, centre = [], [], []
    with_direct = with_alternative = 0
    row = min(h - 1, int(0.85 * h))
    cols = (np.arange(w) + 0.5) / w - 0.5  # cell centres, fractions of the width from the image's centre
    for i, layout in enumerate(layouts):
        m = _resize(_check_map(layout, f"layout {i}"), size)
        for c in range(3):
            counts[c] += m == c
        drivable_rows = np.flatnonzero((m > 0).any(axis=1))
        top.append(drivable_rows[0] / h if drivable_rows.size else np.nan)
        direct = m[row] == DIRECT
        width.append(direct.mean())
        centre.append(cols[direct].mean() if direct.any() else np.nan)
        with_direct += bool((m == DIRECT).any())
        with_alternative += bool((m == ALTERNATIVE).any())
    n = len(top)
    if n == 0:
        raise FreespaceInputError("no drivable maps to take statistics of")
    return LayoutStats(
        frames=n,
        frequency=counts / n,
        with_direct=with_direct / n,
        with_alternative=with_alternative / n,
        background_only=float(np.mean(np.isnan(top))),
        top_rows=np.asarray(top, np.float64),
        bottom_direct_width=np.asarray(width, np.float64),
        bottom_direct_centre=np.asarray(centre, np.float64),
    )


def layout_prior(stats: LayoutStats) -> np.ndarray:
    """(h, w) uint8: each cell's most frequent id over the set (ties to the lower id); the same map for any frame."""
    return stats.frequency.argmax(axis=0).astype(np.uint8)


def compare_layouts(a: LayoutStats, b: LayoutStats) -> dict[str, float]:
    """How far set ``b`` lies from set ``a`` (b minus a, or a distance), per figure of :meth:`LayoutStats.to_dict`.

    ``frequency_l1``: the mean over cells of the L1 distance between the two per-cell id distributions (0 the
    same, 2 disjoint); ``bands_*``: the largest difference of a band's share. The two must share a grid.
    """
    if a.frequency.shape != b.frequency.shape:
        raise FreespaceInputError(f"layout grids differ: {a.frequency.shape[1:]} and {b.frequency.shape[1:]}")
    da, db = a.to_dict(), b.to_dict()
    out: dict[str, float] = {"frequency_l1": float(np.abs(a.frequency - b.frequency).sum(axis=0).mean())}
    for key, va in da.items():
        vb = db[key]
        if key.startswith("bands_"):
            out[key] = float(np.max(np.abs(np.subtract(vb, va))))
        elif key not in ("frames", "grid") and va is not None and vb is not None:
            out[key] = float(vb) - float(va)
    return out

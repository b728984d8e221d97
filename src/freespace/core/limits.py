"""Resource limits of the file readers: the largest input each accepts, checked before anything is allocated.

A file's header says how much it holds (a PLY's vertex count, a PNG's width and height, an .npz member's size in
its zip directory) long before its payload is decoded; a small file can claim gigabytes. Each reader compares the
claim with a limit below and refuses past it, with a :class:`~freespace.core.errors.FreespaceInputError` that
names the file, the limit, its value and the environment variable that raises it::

    scan.ply: 150,000,000 points is over the limit of 100,000,000 points per cloud; raise it with
    FREESPACE_MAX_POINTS=<points> if the file is genuine

The defaults are generous for real data and keep the worst case a reader accepts to a few hundred megabytes of
memory above the claim's own size (docs/reliability.md gives each default's reason and its worst case). The
environment is read at every check, so a limit changed by the caller applies to the next file read.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike

from freespace.core.errors import FreespaceInputError


@dataclass(frozen=True)
class Limit:
    """One resource limit.

    Attributes:
        env: the environment variable that sets it (a positive integer; ``_`` between digits is allowed).
        default: its value when the variable is unset or empty.
        unit: what it counts, plural ("points", "pixels", "bytes", "cells"); for a ratio, "x".
        what: what it bounds, after the number and unit in the messages ("per cloud").
    """

    env: str
    default: int
    unit: str
    what: str

    def value(self, environ: Mapping[str, str] | None = None) -> int:
        """The limit in effect: the environment variable's value, else the default.

        Raises:
            FreespaceInputError: the variable is set to something other than a positive integer.
        """
        raw = (os.environ if environ is None else environ).get(self.env, "").strip()
        if not raw:
            return self.default
        try:
            value = int(raw)
        except ValueError:
            value = 0
        if value < 1:
            raise FreespaceInputError(
                f"environment variable {self.env}={raw[:40]!r} must be a positive integer: the most "
                f"{'times' if self.unit == 'x' else self.unit} {self.what}"
            )
        return value

    def check(self, amount: int, path: str | PathLike[str] | None, subject: str = "") -> None:
        """Refuse ``amount`` when it is over the limit.

        Args:
            amount: what the file claims, in this limit's unit.
            path: the file, named in the message.
            subject: what holds the amount, before the number ("PLY vertex element"); default nothing.

        Raises:
            FreespaceInputError: naming the file, the amount, the limit, its value and its variable.
        """
        limit = self.value()
        if amount > limit:
            raise FreespaceInputError(self.message(amount, limit, subject), path)

    def message(self, amount: int, limit: int, subject: str = "") -> str:
        """The refusal's text (without the file name): ``<subject> of <amount> is over the limit ...``."""
        head = f"{subject} of {self.amount(amount)}" if subject else self.amount(amount)
        return f"{head} is over the limit {self.advice(limit)}"

    def amount(self, value: int) -> str:
        """``value`` with its unit: ``"1,000 points"``, ``"250x"``."""
        return f"{value:,}x" if self.unit == "x" else f"{value:,} {self.unit}"

    def advice(self, limit: int) -> str:
        """``"of <limit> <what>; raise it with <ENV>=<unit> if the file is genuine"``."""
        unit = "ratio" if self.unit == "x" else self.unit
        return f"of {self.amount(limit)} {self.what}; raise it with {self.env}=<{unit}> if the file is genuine"


#: Points per cloud, from the header's count (PLY, PCD, LAS/LAZ), the array's rows (NPY/NPZ) or the file's size
#: (KITTI .bin). 100 M: the largest clouds users bring (terrestrial scans, aerial LAS tiles) hold tens of
#: millions; 100 M float32 points are 1.2 GB.
MAX_POINTS = Limit("FREESPACE_MAX_POINTS", 100_000_000, "points", "per cloud")
#: Pixels per photo or label image (JPEG, PNG, ...), from its header. 2^24 = 16.8 M (4096 x 4096): a 12 MP
#: phone photo, a 4K frame (8.3 MP) and every road data set here (BDD100K 1280 x 720) fit; decoding one costs
#: about 11 bytes a pixel.
MAX_PIXELS = Limit("FREESPACE_MAX_PIXELS", 1 << 24, "pixels", "per image")
#: Pixels per depth image (16-bit PNG, PGM, RealSense CSV), from its header. 3 x 2^21 = 6.3 M (3072 x 2048):
#: 6.8x a D435 frame at its largest (1280 x 720), a 5 MP structured-light frame (2448 x 2048). A depth image
#: becomes up to one point a pixel (about 40 bytes a pixel while reading), so this is lower than
#: :data:`MAX_PIXELS`, and a depth image at the limit stays within 300 MB.
MAX_DEPTH_PIXELS = Limit("FREESPACE_MAX_DEPTH_PIXELS", 3 << 21, "pixels", "per depth image")
#: Bytes of the arrays read from one .npz archive (a point cloud's or a CGM file's), decompressed, from the
#: sizes in its zip directory. 4 GiB: 100 M float64 points with a few fields.
MAX_NPZ_BYTES = Limit("FREESPACE_MAX_NPZ_BYTES", 1 << 32, "bytes", "decompressed from one .npz archive")
#: An .npz archive may expand to this many times its size on disk plus :data:`INFLATE_GRACE_BYTES`: 3, so that
#: reading it stays within 3x its size plus a fixed allowance. Deflate reaches 1032x on constant data, real arrays
#: 1-7x (point clouds about 1.1x; the CGM data sets here 5-7x, whose largest, 64 MB on disk, expands to 432 MB of
#: the 460 MB it may).
MAX_INFLATE_RATIO = Limit(
    "FREESPACE_MAX_INFLATE_RATIO", 3, "x", "expansion of an .npz archive (times its size, past 256 MiB)"
)
#: An .npz archive may expand to this many bytes more than :data:`MAX_INFLATE_RATIO` times its size on disk (a
#: single CGM, mostly empty cells, compresses 100x and more).
INFLATE_GRACE_BYTES = 256 << 20
#: Grid cells of a CGM file, all frames together (frames x H x W; each cell holds 2 float32). 2^28 = 268 M:
#: 5x the largest data set here (3,600 frames of 150 x 100 cells), 2 GiB in memory.
MAX_CGM_CELLS = Limit("FREESPACE_MAX_CGM_CELLS", 1 << 28, "cells", "in a CGM file, all frames together")

#: Every limit, for the documentation and its test.
LIMITS: tuple[Limit, ...] = (MAX_POINTS, MAX_PIXELS, MAX_DEPTH_PIXELS, MAX_NPZ_BYTES, MAX_INFLATE_RATIO, MAX_CGM_CELLS)


_POINT_SUFFIXES = (".ply", ".pcd", ".npy", ".las", ".laz", ".bin", ".xyz")
_PHOTO_SUFFIXES = (".jpg", ".jpeg", ".bmp", ".webp")


def limits_for(path: str | PathLike[str] | None) -> tuple[Limit, ...]:
    """The limits that bound what a reader takes from a file named ``path`` (by its suffix; every limit when
    the name says nothing, or there is no file)."""
    name = os.fspath(path).lower() if path is not None else ""
    if name.endswith(".cgm.npz"):
        return (MAX_CGM_CELLS, MAX_NPZ_BYTES)
    if name.endswith(".npz"):
        return (MAX_NPZ_BYTES, MAX_POINTS)
    if name.endswith(_POINT_SUFFIXES):
        return (MAX_POINTS,)
    if name.endswith(_PHOTO_SUFFIXES):
        return (MAX_PIXELS,)
    if name.endswith((".png", ".pgm", ".tif", ".tiff", ".csv")):
        return (MAX_DEPTH_PIXELS, MAX_PIXELS)
    return (MAX_POINTS, MAX_DEPTH_PIXELS, MAX_PIXELS, MAX_NPZ_BYTES, MAX_CGM_CELLS)


def memory_advice(path: str | PathLike[str] | None = None) -> str:
    """What to do when memory ran out reading ``path`` (or anything): lower the limit that would have refused
    the file before it was read (each with its value now), or free memory."""
    try:
        named = ", ".join(f"{limit.env} (now {limit.value():,})" for limit in limits_for(path))
    except FreespaceInputError:  # a variable set to nonsense: name them without values
        named = ", ".join(limit.env for limit in limits_for(path))
    return f"lower {named} to refuse such inputs before they are read, or free memory"


def check_inflation(expanded: int, on_disk: int, path: str | PathLike[str] | None, what: str) -> None:
    """Refuse an archive that would expand past :data:`MAX_NPZ_BYTES`, or past :data:`MAX_INFLATE_RATIO` times its
    size on disk plus :data:`INFLATE_GRACE_BYTES`.

    Args:
        expanded: bytes it claims to expand to (the sum of the members to be read).
        on_disk: its size on disk, bytes.
        path: the file, named in the message.
        what: what is expanded ("npz archive").
    """
    limit = MAX_NPZ_BYTES.value()
    if expanded > limit:
        raise FreespaceInputError(
            f"{what} expands to {expanded:,} bytes, over the limit {MAX_NPZ_BYTES.advice(limit)}", path
        )
    ratio = MAX_INFLATE_RATIO.value()
    if expanded > ratio * on_disk + INFLATE_GRACE_BYTES:
        factor = expanded // max(on_disk, 1)
        raise FreespaceInputError(
            f"{what} of {on_disk:,} bytes expands to {expanded:,} bytes ({factor:,}x), over the limit "
            f"{MAX_INFLATE_RATIO.advice(ratio)}",
            path,
        )


__all__ = [
    "INFLATE_GRACE_BYTES",
    "LIMITS",
    "MAX_CGM_CELLS",
    "MAX_DEPTH_PIXELS",
    "MAX_INFLATE_RATIO",
    "MAX_NPZ_BYTES",
    "MAX_PIXELS",
    "MAX_POINTS",
    "Limit",
    "check_inflation",
    "limits_for",
    "memory_advice",
]

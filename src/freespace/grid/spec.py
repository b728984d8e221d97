"""GridSpec: the region and resolution of a Collision Grid Map.

Conventions (sensor frame, metres): x right, y down, z forward. A CGM is laid out (C, H, W) with H along y and
W along x. A point (x, y, z) counts when ``x_min <= x < x_max``, ``y_min <= y < y_max`` and
``z_min < z <= z_max``; its cell is ``ix = floor((x - x_min) / res)``, ``iy = floor((y - y_min) / res)``
(computed in float64; a point just below ``x_max`` whose quotient rounds up to W is put in the last cell).

Channel 0 of a CGM is the number of points per cell; channel 1 their depth, by ``cell_depth``: ``"mean"`` (the
paper's: the mean z of the cell's points) or ``"nearest"`` (their smallest z, the point nearest the sensor: a nose
tip keeps its depth where the mean would blend it with the rail or the head behind it in the same cell). Both are
0 where the cell is empty.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from freespace.core import validate
from freespace.core.errors import FreespaceInputError

#: Cells per axis above which a spec is refused (a 1e5 x 1e5 map would be 80 GB).
MAX_CELLS_PER_AXIS = 20_000
#: Cells of a whole map above which a spec is refused: 2**26, a CGM of 512 MiB in float32 (the paper's: 15,000).
MAX_CELLS = 2**26

#: What channel 1 of a CGM holds per cell (module docstring).
CELL_DEPTHS: tuple[str, ...] = ("mean", "nearest")


@dataclass(frozen=True)
class GridSpec:
    """Region and resolution of a CGM; the default is the paper's 150 x 100 cells of 0.01 m.

    Attributes:
        x_min, x_max: extent along x (right), metres; half-open ``[x_min, x_max)``.
        y_min, y_max: extent along y (down), metres; half-open ``[y_min, y_max)``.
        z_min, z_max: depth range (forward), metres; ``(z_min, z_max]``.
        resolution: cell edge, metres; the x and y extents must be whole multiples of it.
        cell_depth: channel 1 per cell, ``"mean"`` z (the paper's) or ``"nearest"`` (smallest) z of its points.
    """

    x_min: float = -0.75
    x_max: float = 0.75
    y_min: float = -0.5
    y_max: float = 0.5
    z_min: float = 0.0
    z_max: float = 2.0
    resolution: float = 0.01
    cell_depth: str = "mean"

    def __post_init__(self) -> None:
        if self.cell_depth not in CELL_DEPTHS:
            raise FreespaceInputError(f"GridSpec.cell_depth must be one of {CELL_DEPTHS}, got {self.cell_depth!r}")
        for f in fields(self):
            if f.name == "cell_depth":
                continue
            object.__setattr__(self, f.name, validate.finite("GridSpec", f.name, getattr(self, f.name)))
        if self.resolution <= 0:
            raise FreespaceInputError(f"GridSpec.resolution must be > 0 m, got {self.resolution}")
        for lo, hi in (("x_min", "x_max"), ("y_min", "y_max"), ("z_min", "z_max")):
            if not getattr(self, lo) < getattr(self, hi):
                raise FreespaceInputError(
                    f"GridSpec needs {lo} < {hi}, got {getattr(self, lo)} and {getattr(self, hi)}"
                )
        for axis in ("x", "y"):
            span = (getattr(self, f"{axis}_max") - getattr(self, f"{axis}_min")) / self.resolution
            if not span <= 2 * MAX_CELLS_PER_AXIS:  # also inf, before round() would overflow
                raise FreespaceInputError(
                    f"GridSpec has {span:.3g} cells along {axis}; at most {MAX_CELLS_PER_AXIS} are allowed"
                )
            cells = round(span)
            if cells < 1 or abs(span - cells) > 1e-6 * max(1.0, span):
                raise FreespaceInputError(
                    f"GridSpec {axis} extent must be a whole number of {self.resolution} m cells, got {span:.6g}"
                )
            if cells > MAX_CELLS_PER_AXIS:
                raise FreespaceInputError(
                    f"GridSpec has {cells} cells along {axis}; at most {MAX_CELLS_PER_AXIS} are allowed"
                )
        if self.width * self.height > MAX_CELLS:
            raise FreespaceInputError(
                f"GridSpec has {self.width * self.height:,} cells ({self.height} x {self.width} of "
                f"{self.resolution} m); at most {MAX_CELLS:,} are allowed (MAX_CELLS)"
            )

    @property
    def width(self) -> int:
        """W: number of cells along x."""
        return round((self.x_max - self.x_min) / self.resolution)

    @property
    def height(self) -> int:
        """H: number of cells along y."""
        return round((self.y_max - self.y_min) / self.resolution)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, H, W) of a CGM made with this spec."""
        return (2, self.height, self.width)

    @property
    def nearest(self) -> bool:
        """Whether channel 1 is each cell's nearest (smallest) z rather than the mean."""
        return self.cell_depth == "nearest"

    def to_dict(self) -> dict[str, float | str]:
        """The fields as a JSON-ready dict; ``cell_depth`` only where it is not the paper's ``"mean"`` (so the
        specs of earlier files and checkpoints read and write the same bytes)."""
        out = asdict(self)
        if self.cell_depth == "mean":
            del out["cell_depth"]
        return out

    @classmethod
    def from_dict(cls, data: Any) -> GridSpec:
        """Build from a dict of the fields above (unknown keys are an error, missing ones take defaults)."""
        if not isinstance(data, dict):
            raise FreespaceInputError(f"a grid spec must be a JSON object, got {type(data).__name__}")
        unknown, known = validate.unknown_keys(cls, data)
        if unknown:
            raise FreespaceInputError(f"unknown grid spec keys {unknown}; known: {known}")
        return cls(**data)

    def contains(self, points: Any) -> Any:
        """(N,) bool: which of the (N, 3) points (metres) lie in the region, by the contract's float64 compares.

        NaN compares False everywhere, so rows with NaN are never inside.
        """
        import numpy as np

        p = np.asarray(points, dtype=np.float64)
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        with np.errstate(invalid="ignore"):
            return (
                (x >= self.x_min)
                & (x < self.x_max)
                & (y >= self.y_min)
                & (y < self.y_max)
                & (z > self.z_min)
                & (z <= self.z_max)
            )

    def cell_centers(self) -> tuple[Any, Any]:
        """x centres (W,) and y centres (H,) of the cells, metres."""
        import numpy as np

        res = self.resolution
        xs = self.x_min + (np.arange(self.width) + 0.5) * res
        ys = self.y_min + (np.arange(self.height) + 0.5) * res
        return xs, ys

"""A geometric collision rule with no learning: does anything stand in front of the fence plane?

It tells whether the networks earn their keep. From a CGM alone:

1. Fence plane: the feed fence is the one large surface across the view; in the sensor frame it is a plane
   ``z = a + b x + c y`` (yaw tilts it along x, pitch along y). :func:`freespace.grid.plane.fit_fence_plane`
   finds it: a Hough vote over the occupied cells whose local slope could be a fence's (the floor's cannot),
   each cell one vote, then the candidate whose cells span the most rows and columns with the least in front.
2. Score: the number of occupied cells whose mean depth lies between ``margin`` and ``max_front`` in front of the
   plane (``max_front`` keeps out the floor near the sensor, which lies far in front of the fence).
3. Collision when the score reaches ``min_cells``. ``margin``, ``max_front`` and ``min_cells`` are tuned on the
   training split only (:meth:`FenceRule.fit`), by grid search for the best training accuracy.

The rule is saved as one JSON file (``rule.json``, no weights). Its parameters are checked when it is made or read,
since a NaN ``margin`` would compare false with every depth and quietly call every frame "no collision":
``0 <= margin < max_front <= MAX_FRONT_M`` metres, ``1 <= min_cells <=`` the grid's cells.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from os import PathLike
from pathlib import Path

import numpy as np

from freespace.core import validate
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.grid.plane import FencePlane, fit_fence_plane
from freespace.grid.spec import GridSpec
from freespace.io.jsonfile import read_settings

MARGINS: tuple[float, ...] = (0.02, 0.03, 0.04, 0.05, 0.06, 0.08)
MAX_FRONTS: tuple[float, ...] = (0.15, 0.25, 0.35, 0.5, 2.0)
#: Largest ``max_front``, metres: farther in front of the fence than any depth camera on a feed fence sees.
MAX_FRONT_M = 100.0
FORMAT = "freespace-rule"
VERSION = 1


@dataclass(frozen=True)
class FenceRule:
    """The rule's parameters.

    Attributes:
        spec: grid of the CGMs it reads.
        margin: metres in front of the fence plane from which a cell counts as intruding.
        min_cells: intruding cells needed to call a collision.
        max_front: metres in front of the fence plane beyond which a cell does not count (floor, sensor side).
    """

    spec: GridSpec = GridSpec()
    margin: float = 0.04
    min_cells: int = 5
    max_front: float = 2.0

    def __post_init__(self) -> None:
        owner = "FenceRule"
        spec = GridSpec.from_dict(self.spec) if isinstance(self.spec, dict) else self.spec
        if not isinstance(spec, GridSpec):
            raise FreespaceInputError(f"{owner}.spec must be a GridSpec or its dict, got {type(spec).__name__}")
        object.__setattr__(self, "spec", spec)
        max_front = validate.number(owner, "max_front", self.max_front, 0.0, MAX_FRONT_M, lo_open=True)
        object.__setattr__(self, "max_front", max_front)
        object.__setattr__(self, "margin", validate.number(owner, "margin", self.margin, 0.0, max_front, hi_open=True))
        cells = spec.height * spec.width
        object.__setattr__(self, "min_cells", validate.integer(owner, "min_cells", self.min_cells, 1, cells + 1))

    def fence_plane(self, cgm: np.ndarray) -> FencePlane | None:
        """The fence plane of ``cgm`` (metres, sensor frame), or None when the map is empty."""
        self._check(cgm)
        return fit_fence_plane(cgm, self.spec)

    def relative_depth(self, cgm: np.ndarray) -> np.ndarray | None:
        """(H, W) mean depth minus the fence plane's depth, metres (NaN where empty); None for an empty map."""
        plane = self.fence_plane(cgm)
        if plane is None:
            return None
        return np.where(cgm[0] > 0, cgm[1].astype(np.float64) - plane.grid_depth(self.spec), np.nan)

    def _score(self, rel: np.ndarray | None, margin: float, max_front: float) -> int:
        if rel is None:
            return 0
        with np.errstate(invalid="ignore"):
            return int(((rel < -margin) & (rel > -max_front)).sum())

    def score(self, cgm: np.ndarray) -> int:
        """Occupied cells between ``margin`` and ``max_front`` in front of the fence plane."""
        return self._score(self.relative_depth(cgm), self.margin, self.max_front)

    def predict(self, cgms: np.ndarray) -> np.ndarray:
        """(B,) class indices (1 = collision) of a batch (B, 2, H, W)."""
        return np.array([int(self.score(c) >= self.min_cells) for c in cgms], dtype=np.int64)

    def fit(
        self,
        cgms: np.ndarray,
        labels: np.ndarray,
        margins: tuple[float, ...] = MARGINS,
        max_fronts: tuple[float, ...] = MAX_FRONTS,
    ) -> FenceRule:
        """A copy with ``margin``, ``max_front`` and ``min_cells`` that maximise accuracy on (cgms, labels).

        Give it training data only. The fence plane is fitted once per map and reused for every candidate.
        """
        labels = np.asarray(labels)
        rels = [self.relative_depth(c) for c in cgms]
        best = (-1.0, self)
        for margin in margins:
            for max_front in max_fronts:
                if max_front <= margin:
                    continue
                scores = np.array([self._score(r, margin, max_front) for r in rels])
                for k in np.unique(np.concatenate([scores, scores + 1])):
                    acc = float(((scores >= k).astype(np.int64) == labels).mean())
                    if acc > best[0]:
                        best = (acc, replace(self, margin=margin, max_front=max_front, min_cells=int(max(k, 1))))
        return best[1]

    def _check(self, cgm: np.ndarray) -> None:
        if not isinstance(cgm, np.ndarray) or cgm.shape != self.spec.shape:
            got = cgm.shape if isinstance(cgm, np.ndarray) else type(cgm).__name__
            raise FreespaceInputError(f"the rule reads CGMs of shape {self.spec.shape}, got {got}")

    def save(self, path: str | PathLike[str]) -> Path:
        """Write the rule as JSON (it has no weights)."""
        data = {
            "format": FORMAT,
            "version": VERSION,
            "architecture": "fence_rule",
            "config": {**asdict(self), "spec": self.spec.to_dict()},
        }
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(data, indent=2, allow_nan=False), encoding="utf-8")
        return Path(path)

    @classmethod
    def load(cls, path: str | PathLike[str]) -> FenceRule:
        """Read a rule that :meth:`save` wrote.

        Raises:
            FreespaceInputError: naming the file and the field: not a rule file (format, version, keys), NaN or
                infinity anywhere, a parameter out of range (class docstring, module docstring).
        """
        p = Path(path)
        data = read_settings(p, "rule file")
        try:
            if not isinstance(data, dict) or data.get("format") != FORMAT:
                got = data.get("format") if isinstance(data, dict) else type(data).__name__
                raise FreespaceInputError(f"not a freespace rule file (format {validate.show(got)}, not {FORMAT!r})")
            if isinstance(data.get("version"), bool) or data.get("version") != VERSION:
                raise FreespaceInputError(f"unsupported rule version {validate.show(data.get('version'))}; reads 1")
            unknown = sorted(set(data) - {"format", "version", "architecture", "config"})
            if unknown or data.get("architecture", "fence_rule") != "fence_rule":
                raise FreespaceInputError(
                    f"a rule file has format, version, architecture 'fence_rule' and config; got keys {sorted(data)} "
                    f"and architecture {validate.show(data.get('architecture'))}"
                )
            cfg = data.get("config")
            if not isinstance(cfg, dict):
                raise FreespaceInputError(f"config must be a JSON object, got {type(cfg).__name__}")
            known = {"spec", "margin", "min_cells", "max_front"}
            if sorted(set(cfg) - known) or not {"spec", "margin", "min_cells"} <= set(cfg):
                raise FreespaceInputError(
                    f"config has keys {validate.show(sorted(cfg))}; a rule's are spec, margin, min_cells[, max_front]"
                )
            return cls(**cfg)
        except FreespaceInputError as exc:
            raise FreespaceInputError(exc.reason, p) from None

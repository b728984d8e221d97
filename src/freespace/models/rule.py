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
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from os import PathLike
from pathlib import Path

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.grid.plane import FencePlane, fit_fence_plane
from freespace.grid.spec import GridSpec

MARGINS: tuple[float, ...] = (0.02, 0.03, 0.04, 0.05, 0.06, 0.08)
MAX_FRONTS: tuple[float, ...] = (0.15, 0.25, 0.35, 0.5, 2.0)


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
            "format": "freespace-rule",
            "version": 1,
            "architecture": "fence_rule",
            "config": {**asdict(self), "spec": self.spec.to_dict()},
        }
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(data, indent=2), encoding="utf-8")
        return Path(path)

    @classmethod
    def load(cls, path: str | PathLike[str]) -> FenceRule:
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
            cfg = data["config"]
            if data.get("format") != "freespace-rule":
                raise KeyError("format")
            return cls(
                spec=GridSpec.from_dict(cfg["spec"]),
                margin=float(cfg["margin"]),
                min_cells=int(cfg["min_cells"]),
                max_front=float(cfg.get("max_front", 2.0)),
            )
        except OSError as exc:
            raise FreespaceInputError(f"cannot read rule ({exc.strerror})", p) from exc
        except (ValueError, KeyError, TypeError) as exc:
            raise FreespaceInputError(f"not a freespace rule file ({exc})", p) from exc

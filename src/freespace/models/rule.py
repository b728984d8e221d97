"""A geometric collision rule with no learning: does anything stand nearer than the fence line?

It tells whether the networks earn their keep. From a CGM alone:

1. Fence line: the feed fence is the one long surface across the view, so in the (x, z) plane of the occupied
   cells it is a line ``z = a + b * x``. A Hough vote finds it: for each slope b in a small range, a histogram of
   ``z - b * x`` over occupied cells (each cell one vote, so that near objects, which get more points per cell,
   do not outvote the fence); the strongest peak over all slopes gives (a, b).
2. Score: the number of occupied cells whose mean depth lies more than ``margin`` in front of the line.
3. Collision when the score reaches ``min_cells``. ``margin`` and ``min_cells`` are tuned on the training
   split only (:meth:`FenceRule.fit`), by grid search for the best training accuracy.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from os import PathLike
from pathlib import Path

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.grid.spec import GridSpec

SLOPES = np.linspace(-0.25, 0.25, 21)  # dz/dx of the fence line: yaw up to about 14 degrees
BIN_M = 0.02  # histogram bin of the Hough vote, metres


@dataclass(frozen=True)
class FenceRule:
    """The rule's parameters.

    Attributes:
        spec: grid of the CGMs it reads.
        margin: metres in front of the fence line from which a cell counts as intruding.
        min_cells: intruding cells needed to call a collision.
    """

    spec: GridSpec = GridSpec()
    margin: float = 0.04
    min_cells: int = 5

    def fence_line(self, cgm: np.ndarray) -> tuple[float, float] | None:
        """(a, b) of the fence line z = a + b x (metres), or None when the map is empty."""
        count, mean_z = cgm[0], cgm[1]
        occupied = count > 0
        if not occupied.any():
            return None
        xs, _ = self.spec.cell_centers()
        x = np.broadcast_to(xs[None, :], count.shape)[occupied]
        z = mean_z[occupied].astype(np.float64)
        best = (-1, 0.0, 0.0)
        for b in SLOPES:
            r = z - b * x
            lo = r.min()
            idx = np.floor((r - lo) / BIN_M).astype(np.int64)
            hist = np.bincount(idx)
            k = int(hist.argmax())
            votes = int(hist[k]) + int(hist[k + 1]) if k + 1 < len(hist) else int(hist[k])
            if votes > best[0]:
                sel = (idx == k) | (idx == k + 1)
                best = (votes, float(np.median(r[sel])), float(b))
        return best[1], best[2]

    def score(self, cgm: np.ndarray) -> int:
        """Occupied cells more than ``margin`` in front of the fence line."""
        self._check(cgm)
        line = self.fence_line(cgm)
        if line is None:
            return 0
        a, b = line
        xs, _ = self.spec.cell_centers()
        fence_z = a + b * xs[None, :]
        return int(((cgm[0] > 0) & (cgm[1] < fence_z - self.margin)).sum())

    def predict(self, cgms: np.ndarray) -> np.ndarray:
        """(B,) class indices (1 = collision) of a batch (B, 2, H, W)."""
        return np.array([int(self.score(c) >= self.min_cells) for c in cgms], dtype=np.int64)

    def fit(
        self, cgms: np.ndarray, labels: np.ndarray, margins: tuple[float, ...] = (0.02, 0.03, 0.04, 0.05, 0.06, 0.08)
    ) -> FenceRule:
        """A copy with ``margin`` and ``min_cells`` that maximise accuracy on (cgms, labels): training data only."""
        labels = np.asarray(labels)
        best = (-1.0, self)
        for margin in margins:
            trial = replace(self, margin=margin)
            scores = np.array([trial.score(c) for c in cgms])
            for k in np.unique(np.concatenate([scores, scores + 1])):
                acc = float(((scores >= k).astype(np.int64) == labels).mean())
                if acc > best[0]:
                    best = (acc, replace(trial, min_cells=int(max(k, 1))))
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
                spec=GridSpec.from_dict(cfg["spec"]), margin=float(cfg["margin"]), min_cells=int(cfg["min_cells"])
            )
        except OSError as exc:
            raise FreespaceInputError(f"cannot read rule ({exc.strerror})", p) from exc
        except (ValueError, KeyError, TypeError) as exc:
            raise FreespaceInputError(f"not a freespace rule file ({exc})", p) from exc

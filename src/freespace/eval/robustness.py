"""Robustness sweeps: accuracy of collision models on fresh barn frames generated at fixed sensor settings.

The test split of a data set mixes every setting; a sweep fixes one (the D435's subpixel error, which sets the
depth noise sigma = subpixel * z^2 / (f * baseline); or the fence distance) at each of a few levels, generates
``per_class`` frames per class at each level from a seed of its own, and evaluates every model on them. Fence
distance and protrusion depth are also binned on a data set's test split in the report
(:func:`freespace.eval.report_collision.robustness`).
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from freespace.core.errors import FreespaceInputError
from freespace.eval.collision import Evaluation, evaluate
from freespace.predict.collision import CollisionModel
from freespace.synth.barn import BarnConfig

#: Settings a sweep can fix: name -> (BarnConfig field, unit).
SWEEPS: dict[str, tuple[str, str]] = {
    "subpixel": ("subpixel", "px"),
    "distance": ("distance_m", "m"),
    "dropout": ("dropout_fraction", ""),
}


@dataclass(frozen=True)
class SweepRow:
    """One level of a sweep: the setting's value and each model's evaluation on the frames made at it."""

    level: float
    evaluations: dict[str, Evaluation]

    def to_dict(self) -> dict[str, Any]:
        return {"level": self.level, "models": {k: v.to_dict() for k, v in self.evaluations.items()}}


def sweep(
    models: Mapping[str, CollisionModel],
    setting: str,
    levels: Sequence[float],
    per_class: int,
    seed: int,
    *,
    config: BarnConfig = BarnConfig(),
    workers: int = 1,
    log: Callable[[str], None] | None = None,
) -> list[SweepRow]:
    """Evaluate ``models`` on ``per_class`` fresh frames per class at each level of ``setting``.

    Args:
        models: name -> loaded collision model; they must share one GridSpec (the frames' CGM grid).
        setting: a key of :data:`SWEEPS` ("subpixel", "distance" or "dropout").
        levels: values the setting is fixed to, one data set each (its unit: :data:`SWEEPS`).
        per_class: frames per class at each level (>= 1).
        seed: seed of the sweep's frames; level k uses seed + k. Choose seeds no training set used.
        config: every other scene range.
        workers: processes for generating frames.
        log: one line per level (None: silent).

    Returns:
        One :class:`SweepRow` per level, in order.
    """
    from freespace.io.barn import load_barn_dataset
    from freespace.synth.barn_dataset import generate_barn_dataset

    if setting not in SWEEPS:
        raise FreespaceInputError(f"sweep setting must be one of {tuple(SWEEPS)}, got {setting!r}")
    if not models:
        raise FreespaceInputError("a sweep needs at least one model")
    if not levels:
        raise FreespaceInputError("a sweep needs at least one level")
    specs = {m.spec for m in models.values()}
    if len(specs) != 1:
        raise FreespaceInputError("the models of one sweep must read the same grid (GridSpec)")
    spec = specs.pop()
    voxel_sizes = {m.voxel_size for m in models.values() if m.kind == "voxnet"}
    if len(voxel_sizes) > 1:
        raise FreespaceInputError("the VoxNets of one sweep must have the same voxel grid size")
    voxel_size = voxel_sizes.pop() if voxel_sizes else 32
    field_name = SWEEPS[setting][0]
    rows = []
    for k, level in enumerate(levels):
        level = float(level)
        cfg = dataclasses.replace(config, **{field_name: (level, level)})
        with tempfile.TemporaryDirectory(prefix="freespace-sweep-") as tmp:
            generate_barn_dataset(
                tmp,
                per_class,
                seed + k,
                test_fraction=0.0,
                spec=spec,
                voxel_size=voxel_size,
                workers=workers,
                progress=False,
                config=cfg,
            )
            split = load_barn_dataset(tmp).train
            evals = {name: evaluate(model, split, name=name) for name, model in models.items()}
        rows.append(SweepRow(level, evals))
        if log is not None:
            log(f"{setting} = {level:g}: " + ", ".join(f"{n} {100 * e.accuracy.value:.1f} %" for n, e in evals.items()))
    return rows


def markdown_sweep(setting: str, rows: Sequence[SweepRow]) -> str:
    """The sweep as a Markdown table: one row per level, accuracy (95 % interval) per model."""
    if not rows:
        return ""
    unit = SWEEPS.get(setting, ("", ""))[1]
    names = list(rows[0].evaluations)
    head = f"| {setting}{f' ({unit})' if unit else ''} | frames | " + " | ".join(names) + " |"
    lines = [head, "|---:|---:|" + "---:|" * len(names)]
    for row in rows:
        n = next(iter(row.evaluations.values())).accuracy.total
        cells = []
        for name in names:
            acc = row.evaluations[name].accuracy
            lo, hi = acc.interval
            cells.append(f"{100 * acc.value:.1f} % ({100 * lo:.0f}-{100 * hi:.0f})")
        lines.append(f"| {row.level:g} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)

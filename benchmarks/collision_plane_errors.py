"""How often the fence plane is wrong, and what that costs the collision models.

For each frame of a barn data set split, :func:`freespace.grid.plane.fit_fence_plane` is fitted to its CGM and
its depth on the optical axis (``a``, metres) is compared with the simulator's true front face there
(``fence_distance_m`` in the frame's metadata). Frames whose plane is more than ``--tolerance`` off are "bad
plane" frames; the script prints how many there are (split by where the wrong plane lies and by fence kind),
and each checkpoint's accuracy on the good-plane and bad-plane frames, hard cases apart. As a baseline in the
same run it also counts the bad planes of the plain vote: every occupied cell votes and the largest vote wins
(``max_slope_x = max_slope_y = inf``, ``candidates = 1``; the fit before the surface filter and the
selection). Never asserts.

Usage: ``python benchmarks/collision_plane_errors.py --data paper/data --checkpoint paper/cgmnet_fpc [more...]``
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np

from freespace.core.errors import FreespaceError
from freespace.eval.collision import load_collision_model
from freespace.grid.plane import fit_fence_plane
from freespace.io.barn import load_barn_dataset

#: fit_fence_plane options of the plain vote (the baseline).
PLAIN_VOTE: dict[str, float] = {"max_slope_x": float("inf"), "max_slope_y": float("inf"), "candidates": 1}


def plane_errors(split: object, spec: object, **options: float) -> np.ndarray:
    """(N,) fitted minus true depth of the fence face on the optical axis, metres (NaN: no plane, no truth).

    ``options`` go to :func:`fit_fence_plane`.
    """
    out = np.full(len(split.labels), np.nan)
    for i, (cgm, frame) in enumerate(zip(split.cgm, split.frames, strict=True)):
        plane = fit_fence_plane(cgm, spec, **options)
        truth = frame.get("fence_distance_m")
        if plane is not None and truth is not None:
            out[i] = plane.a - float(truth)
    return out


def face_cells(split: object, spec: object, band_m: float = 0.015) -> np.ndarray:
    """(N,) occupied cells within ``band_m`` of the true face, approximated as ``z = d + tan(yaw) x + tan(pitch) y``
    from the frame's metadata (exact for yaw or pitch alone; -1 where the metadata lacks them)."""
    xs, ys = spec.cell_centers()
    out = np.full(len(split.labels), -1, dtype=np.int64)
    for i, (cgm, frame) in enumerate(zip(split.cgm, split.frames, strict=True)):
        d, yaw, pitch = (frame.get(k) for k in ("fence_distance_m", "yaw_deg", "pitch_deg"))
        if d is None or yaw is None or pitch is None:
            continue
        face = float(d) + np.tan(np.radians(float(yaw))) * xs[None, :] + np.tan(np.radians(float(pitch))) * ys[:, None]
        out[i] = int(((cgm[0] > 0) & (np.abs(cgm[1] - face) <= band_m)).sum())
    return out


def _pct(ok: np.ndarray) -> str:
    return f"{100 * ok.mean():.1f} %" if len(ok) else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="a data set from `freespace barn generate`")
    parser.add_argument("--checkpoint", nargs="*", default=[], help="collision models to split the accuracy of")
    parser.add_argument("--split", default="test", choices=("test", "train"))
    parser.add_argument("--tolerance", type=float, default=0.02, help="metres (default 0.02)")
    args = parser.parse_args(argv)
    try:
        data = load_barn_dataset(args.data)
        split = data.test if args.split == "test" else data.train
        err = plane_errors(split, data.spec)
        err_plain = plane_errors(split, data.spec, **PLAIN_VOTE)
        seen = face_cells(split, data.spec)
        models = [load_collision_model(p) for p in args.checkpoint]
    except FreespaceError as exc:
        print(f"collision_plane_errors: error: {exc}", file=sys.stderr)
        return 2
    bad = ~(np.abs(err) <= args.tolerance)  # NaN counts as bad
    kinds = [str(f.get("fence_kind")) for f in split.frames]
    hard = np.array([bool(f.get("hard_case")) for f in split.frames])
    n = len(err)
    print(f"{args.split} split: {n} frames; fitted plane more than {100 * args.tolerance:.0f} cm off the true face")
    print(f"on the optical axis: {int(bad.sum())} ({100 * bad.mean():.1f} %)")
    print(f"- behind the face (back wall, cows): {int((err > args.tolerance).sum())}")
    print(f"- in front of it (feed, heads, floor): {int((err < -args.tolerance).sum())}")
    print(f"- no plane: {int(np.isnan(err).sum())}")
    print(f"median |error| of the good ones: {1000 * np.median(np.abs(err[~bad])):.1f} mm")
    bad_plain = ~(np.abs(err_plain) <= args.tolerance)
    print(
        f"baseline, the plain vote (all cells, largest vote): {int(bad_plain.sum())} ({100 * bad_plain.mean():.1f} %)"
    )
    print(f"median |error| of its good ones: {1000 * np.median(np.abs(err_plain[~bad_plain])):.1f} mm")
    print(f"bad planes, this fit / the plain vote: {bad.sum() / max(int(bad_plain.sum()), 1):.2f}\n")
    all_kinds, bad_kinds = Counter(kinds), Counter(k for k, b in zip(kinds, bad, strict=True) if b)
    plain_kinds = Counter(k for k, b in zip(kinds, bad_plain, strict=True) if b)
    print("| fence kind | frames | bad plane | bad plane, plain vote |")
    print("|---|---:|---:|---:|")
    for k in sorted(all_kinds):
        share, share_plain = bad_kinds[k] / all_kinds[k], plain_kinds[k] / all_kinds[k]
        cells = (f"{bad_kinds[k]} ({100 * share:.0f} %)", f"{plain_kinds[k]} ({100 * share_plain:.0f} %)")
        print(f"| {k} | {all_kinds[k]} | {cells[0]} | {cells[1]} |")
    print("\n| cells of the true face in the map (within 1.5 cm) | frames | bad plane | bad plane, plain vote |")
    print("|---|---:|---:|---:|")
    for lo, hi in ((0, 100), (100, 300), (300, 1000), (1000, None)):
        sel = (seen >= lo) & ((seen < hi) if hi is not None else True)
        name = f"{lo}-{hi - 1}" if hi is not None else f"{lo} or more"
        print(f"| {name} | {int(sel.sum())} | {int(bad[sel].sum())} | {int(bad_plain[sel].sum())} |")
    if not models:
        return 0
    print("\n| model | all | good plane | good, not hard | good, hard | bad plane | bad, not hard | bad, hard |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    labels = np.asarray(split.labels)
    for path, model in zip(args.checkpoint, models, strict=True):
        ok = (model.predict_proba(model.inputs_from_split(split)) >= 0.5).astype(int) == labels
        cells = [ok, ok[~bad], ok[~bad & ~hard], ok[~bad & hard], ok[bad], ok[bad & ~hard], ok[bad & hard]]
        print(f"| {model.kind} ({path}) | " + " | ".join(f"{_pct(c)} ({len(c)})" for c in cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

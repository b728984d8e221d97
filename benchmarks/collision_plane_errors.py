"""How often the fence plane is wrong, and what that costs the collision models.

For each frame of a barn data set split, :func:`freespace.grid.plane.fit_fence_plane` is fitted to its CGM and
its depth on the optical axis (``a``, metres) is compared with the simulator's true front face there
(``fence_distance_m`` in the frame's metadata). Frames whose plane is more than ``--tolerance`` off are "bad
plane" frames; the script prints how many there are (split by where the wrong plane lies and by fence kind),
and each checkpoint's accuracy on the good-plane and bad-plane frames, hard cases apart; for a fence-plane
CGMNet also its accuracy when given the true face instead of its fit (what a perfect fit would be worth without
retraining). As a baseline in the same run it also counts the bad planes of the plain vote: every occupied cell
votes and the largest vote wins (``max_slope_x = max_slope_y = inf``, ``candidates = 1``; the fit before the
surface filter and the selection). ``--candidates`` and ``--max-votes`` add the bad-plane count of the fit with
that setting changed (a sweep of the defaults). Never asserts.

Usage: ``python benchmarks/collision_plane_errors.py --data paper/data --checkpoint paper/cgmnet_fpc [more...]``
(sweep: ``--split train --candidates 1 2 3 4 8 --max-votes 512 2048``)
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np

from freespace.core.errors import FreespaceError
from freespace.eval.collision_errors import true_face_depth
from freespace.grid.plane import FLOOR_BEHIND_M, fit_fence_plane, floor_cells
from freespace.io.barn import load_barn_dataset
from freespace.predict.collision import load_collision_model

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
    """(N,) occupied cells within ``band_m`` of the true face (:func:`true_face_depth`; -1 where the metadata
    lacks it)."""
    face, known = true_face_depth(split.frames, spec)
    out = np.full(len(split.labels), -1, dtype=np.int64)
    for i, cgm in enumerate(split.cgm):
        if known[i]:
            out[i] = int(((cgm[0] > 0) & (np.abs(cgm[1] - face[i, 0]) <= band_m)).sum())
    return out


def with_floor(depth: np.ndarray, cgms: np.ndarray, spec: object, floor_slope: float | None) -> np.ndarray:
    """(N, 1, H, W) plane depths ``depth`` with each map's floor-like cells referred behind the fence, as a
    fence-plane CGMNet with ``floor_slope`` reads them (:func:`freespace.grid.plane.reference_depth`)."""
    out = np.array(depth, dtype=np.float32)
    if floor_slope is None:
        return out
    for i, cgm in enumerate(cgms):
        floor = floor_cells(cgm, spec, floor_slope)
        out[i, 0][floor] = (np.asarray(cgm[1], dtype=np.float64)[floor] - FLOOR_BEHIND_M).astype(np.float32)
    return out


def proba_with_plane(model: object, cgms: np.ndarray, plane_depth: np.ndarray, batch_size: int = 128) -> np.ndarray:
    """(N,) P(collision) of a fence-plane CGMNet given the planes' depth (N, 1, H, W) instead of its own fit."""
    import torch

    x = torch.from_numpy(np.ascontiguousarray(cgms, dtype=np.float32))
    side = torch.from_numpy(np.ascontiguousarray(plane_depth, dtype=np.float32))
    model.net.eval()
    with torch.no_grad():
        parts = [
            torch.softmax(model.net(x[i : i + batch_size], side[i : i + batch_size]), dim=1)[:, 1].double().numpy()
            for i in range(0, len(x), batch_size)
        ]
    return np.concatenate(parts) if parts else np.zeros(0)


def fit_times(split: object, spec: object, frames: int = 100) -> dict[str, float]:
    """Median milliseconds a frame of :func:`fit_fence_plane` per backend over the first ``frames`` maps, one
    after the other on the calling thread ("native": all in C++; "reference": NumPy)."""
    out = {}
    for backend in ("native", "reference"):
        times = []
        for cgm in split.cgm[:frames]:
            t0 = time.perf_counter()
            fit_fence_plane(cgm, spec, backend=backend)
            times.append(time.perf_counter() - t0)
        out[backend] = 1000 * float(np.median(times)) if times else float("nan")
    return out


def _pct(ok: np.ndarray) -> str:
    return f"{100 * ok.mean():.1f} %" if len(ok) else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="a data set from `freespace barn generate`")
    parser.add_argument("--checkpoint", nargs="*", default=[], help="collision models to split the accuracy of")
    parser.add_argument("--split", default="test", choices=("test", "train"))
    parser.add_argument("--tolerance", type=float, default=0.02, help="metres (default 0.02)")
    parser.add_argument(
        "--candidates",
        type=int,
        nargs="*",
        default=[],
        metavar="N",
        help="also count the bad planes with each of these candidate counts",
    )
    parser.add_argument(
        "--max-votes",
        type=int,
        nargs="*",
        default=[],
        metavar="N",
        help="also count the bad planes with each of these voting-cell limits",
    )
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
    print(f"bad planes, this fit / the plain vote: {bad.sum() / max(int(bad_plain.sum()), 1):.2f}")
    for option, values in (("candidates", args.candidates), ("max_votes", args.max_votes)):
        for v in values:  # the fit with one setting changed, the rest at their defaults
            e = plane_errors(split, data.spec, **{option: v})
            print(f"with {option} = {v}: {int((~(np.abs(e) <= args.tolerance)).sum())} bad planes of {n}")
    ms = fit_times(split, data.spec)
    print(
        f"fit per frame (median of {min(100, n)}): C++ {ms['native']:.2f} ms, NumPy reference {ms['reference']:.2f} ms,"
        f" reference / C++ {ms['reference'] / ms['native']:.1f}x\n"
    )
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
    plane_models = [
        (path, m)
        for path, m in zip(args.checkpoint, models, strict=True)
        if m.kind == "cgmnet" and getattr(m.net.config, "depth_reference", None) == "fence_plane"
    ]
    if not plane_models:
        return 0
    # What a perfect fit would give, without retraining: the true face in place of the fitted plane where the
    # fit is bad (and everywhere, for comparison). The face is approximated from the metadata (exact for yaw or
    # pitch alone), so "everywhere" also moves the good planes by up to a few millimetres.
    true_depth, known = true_face_depth(split.frames, data.spec)
    import torch

    from freespace.models.cgmnet import fence_plane_depth

    maps = torch.from_numpy(np.asarray(split.cgm, dtype=np.float32))
    print("\n| model, plane given to it | all | bad-plane frames |")
    print("|---|---:|---:|")
    for path, model in plane_models:
        floor_slope = model.net.config.floor_slope  # the model's floor-like cells, whichever plane it is given
        fitted_depth = fence_plane_depth(maps, data.spec, floor_slope).numpy()
        face = with_floor(true_depth, split.cgm, data.spec, floor_slope)
        where_bad = np.where((bad & known)[:, None, None, None], face, fitted_depth)
        for name, depth in (
            ("its own fit", fitted_depth),
            ("the true face where the fit is bad", where_bad),
            ("the true face everywhere", np.where(known[:, None, None, None], face, fitted_depth)),
        ):
            ok = (proba_with_plane(model, split.cgm, depth) >= 0.5).astype(int) == labels
            print(f"| {model.kind} ({path}), {name} | {_pct(ok)} | {_pct(ok[bad])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

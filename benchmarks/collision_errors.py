"""Why a collision model gets the frames it gets wrong: each misclassified frame of a barn data set split, and
what its map shows of the deciding head.

For every frame with a seen head point in the simulator's metadata, :func:`freespace.eval.collision_errors.
head_reading` reads the head's protrusion off the CGM (the largest depth in front of a reference over the occupied
cells within ``--window`` of the head point, floor-like cells left out), against the true fence face and against
the plane fitted to the map (:func:`freespace.grid.plane.fit_fence_plane`, what a fence-plane CGMNet is given),
and the script first prints how far those readings are from the metadata's ``protrusion_m`` by fence distance:
how precisely the map itself resolves a protrusion, the information every model has (frames whose plane is off
left out of the second). The **head-point oracle** is told where the deciding head is (the metadata's point) and
calls a collision when the map reads at least a threshold in front of the fitted plane there (the training
split's best): what these maps allow a model that finds the head. Then, for each checkpoint, its misclassified frames,
each sorted into the first that holds of:

- **plane off**: the fitted plane is more than ``--tolerance`` off the true face on the optical axis;
- **head at the edge**: the head point lies within ``--edge`` of the map's border (part of the head is outside);
- **at the line**: the map's reading against the fitted plane is within ``--band`` of the head-point oracle's
  threshold (below; the map barely tells);
- **map misleads**: that reading lies beyond ``--band`` on the wrong side of the oracle's threshold (the cells'
  noise and the nearest-depth bias move the head across the line);
- **no head**: a false alarm on a frame with no head seen in the label region (feed, floor, cows behind);
- **other**: the map shows the head clearly on the other side of the line, the model still got it wrong.

For a fence-plane CGMNet the script also prints what the bad planes cost it: its accuracy when each frame whose
plane is off gets the simulator's true face as its reference instead (floor-like cells still read as behind; the
other frames keep their fitted planes, which the network learned: the fitted planes sit a few millimetres nearer
than the true face, so the face on every frame is no oracle).

One row per error with the frame's index, truth, P(collision), protrusion (metadata), the map's reading against
the true face and against the fitted plane, the plane's error, fence kind, distance
and hard-case flag. Prints figures, never asserts. Usage:
``python benchmarks/collision_errors.py --data paper/data_nearest --checkpoint paper/cgmnet_floor``
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np
import torch

from freespace.core.errors import FreespaceError
from freespace.eval.collision_errors import head_reading, true_face_depth
from freespace.grid.plane import FLOOR_CELLS_SLOPE, FencePlane, fit_fence_plane, reference_depth
from freespace.io.barn import load_barn_dataset
from freespace.predict.collision import load_collision_model

CATEGORIES: tuple[str, ...] = ("plane off", "head at the edge", "at the line", "map misleads", "no head", "other")


def fitted_planes(cgms: np.ndarray, frames: list, spec: object) -> tuple[np.ndarray, np.ndarray, list]:
    """(N, 1, H, W) float32 depth of the plane fitted to each map (0 for an empty map), metres, (N,) its error
    on the optical axis against the true face (NaN: no plane or no truth), and the N planes (None: empty map)."""
    depth = np.zeros((len(cgms), 1, *spec.shape[1:]), dtype=np.float32)
    err = np.full(len(cgms), np.nan)
    planes = []
    for i, (cgm, frame) in enumerate(zip(cgms, frames, strict=True)):
        plane = fit_fence_plane(cgm, spec)
        planes.append(plane)
        if plane is None:
            continue
        depth[i, 0] = plane.grid_depth(spec)
        if frame.get("fence_distance_m") is not None:
            err[i] = plane.a - float(frame["fence_distance_m"])
    return depth, err, planes


def true_face_plane(frame: dict) -> FencePlane:
    """The simulator's fence face as a plane, ``z = d + tan(yaw) x + tan(pitch) y`` (as :func:`true_face_depth`)."""
    return FencePlane(
        float(frame["fence_distance_m"]),
        float(np.tan(np.radians(float(frame["yaw_deg"])))),
        float(np.tan(np.radians(float(frame["pitch_deg"])))),
        0,
        0,
    )


def reference_if_true_face(
    cgms: np.ndarray, planes: list, frames: list, bad: np.ndarray, spec: object, floor_slope: float | None
) -> np.ndarray:
    """(N, 1, H, W) float32 reference depths, metres, as a fence-plane CGMNet is given them
    (:func:`freespace.grid.plane.reference_depth`): of the fitted ``planes``, and of the true face on the frames
    where ``bad`` (N,) bool (their metadata must hold the face)."""
    out = np.empty((len(cgms), 1, *spec.shape[1:]), dtype=np.float32)
    for i, (cgm, plane, frame) in enumerate(zip(cgms, planes, frames, strict=True)):
        out[i, 0] = reference_depth(np.asarray(cgm), spec, true_face_plane(frame) if bad[i] else plane, floor_slope)
    return out


def proba_with_reference(net: torch.nn.Module, cgms: np.ndarray, reference: np.ndarray, batch: int = 100) -> np.ndarray:
    """(N,) P(collision) of a fence-plane CGMNet given (N, 1, H, W) reference depths instead of its own fit."""
    net.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(cgms), batch):
            x = torch.from_numpy(np.asarray(cgms[i : i + batch], dtype=np.float32))
            out.append(torch.softmax(net(x, torch.from_numpy(reference[i : i + batch])), dim=1)[:, 1].numpy())
    return np.concatenate(out)


def at_edge(frames: list, spec: object, edge_m: float) -> np.ndarray:
    """(N,) bool: the head point lies within ``edge_m`` of the grid's border."""
    out = np.zeros(len(frames), dtype=bool)
    for i, f in enumerate(frames):
        x, y = f.get("head_x_m"), f.get("head_y_m")
        if x is not None and y is not None:
            out[i] = min(x - spec.x_min, spec.x_max - x, y - spec.y_min, spec.y_max - y) < edge_m
    return out


def _cm(v: float) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{100 * v:+.1f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="a data set from `freespace barn generate`")
    parser.add_argument("--checkpoint", nargs="*", default=[], help="collision models whose errors to sort")
    parser.add_argument(
        "--split",
        default="test",
        choices=("test", "train", "all"),
        help="frames to sort (default test; the oracle's threshold always comes from the training split)",
    )
    parser.add_argument("--window", type=float, default=0.05, help="head window half-width, metres (0.05)")
    parser.add_argument("--tolerance", type=float, default=0.02, help="plane off beyond this, metres (0.02)")
    parser.add_argument("--edge", type=float, default=0.03, help="head point this near the border, metres (0.03)")
    parser.add_argument(
        "--band", type=float, default=0.005, help="reading this near the oracle's threshold, metres (0.005)"
    )
    args = parser.parse_args(argv)
    try:
        data = load_barn_dataset(args.data)
        split = data.split(args.split)
        models = [load_collision_model(p) for p in args.checkpoint]
        frames = list(split.frames)
        face, known = true_face_depth(frames, data.spec)
        reading = head_reading(split.cgm, face, frames, data.spec, args.window, FLOOR_CELLS_SLOPE)
        plane_depth, plane_err, planes = fitted_planes(split.cgm, frames, data.spec)
        seen = head_reading(split.cgm, plane_depth, frames, data.spec, args.window, FLOOR_CELLS_SLOPE)
        train_frames = list(data.train.frames)
        train_planes, _, _ = fitted_planes(data.train.cgm, train_frames, data.spec)
        train_seen = head_reading(data.train.cgm, train_planes, train_frames, data.spec, args.window, FLOOR_CELLS_SLOPE)
    except FreespaceError as exc:
        print(f"collision_errors: error: {exc}", file=sys.stderr)
        return 2
    threshold = float(data.card.get("scene_config", {}).get("threshold_m", 0.05))
    spec = data.spec
    prot = np.array([np.nan if f.get("protrusion_m") is None else float(f["protrusion_m"]) for f in frames])
    dist = np.array([np.nan if f.get("fence_distance_m") is None else float(f["fence_distance_m"]) for f in frames])
    print(f"the map's reading of the head (window +-{100 * args.window:.0f} cm) minus its protrusion, cm:\n")
    print("| fence distance | against | frames | median | 10th pct | 90th pct | within 1 cm |")
    print("|---|---|---:|---:|---:|---:|---:|")
    good_plane = np.abs(plane_err) <= args.tolerance
    for lo, hi in ((0.0, 0.7), (0.7, 1.1), (1.1, 9.9)):
        for name, r, keep in (("true face", reading, known), ("fitted plane", seen, good_plane)):
            e = r - prot
            sel = np.isfinite(e) & keep & (dist >= lo) & (dist < hi)
            if not sel.any():
                continue
            band = f"{lo:.1f}-{hi:.1f} m" if hi < 9 else f"{lo:.1f} m and beyond"
            p10, p50, p90 = np.percentile(e[sel], [10, 50, 90])
            share = 100 * np.mean(np.abs(e[sel]) <= 0.01)
            print(f"| {band} | {name} | {int(sel.sum())} | {_cm(p50)} | {_cm(p10)} | {_cm(p90)} | {share:.0f} % |")
    labels = np.asarray(split.labels)
    # The head-point oracle: told where the deciding head is, it thresholds the map's reading against the fitted
    # plane (no head point, or no cell there: no collision); the threshold is the training split's best.
    train_labels = np.asarray(data.train.labels)
    candidates = np.round(np.arange(0.0, 0.1001, 0.0005), 4)
    train_acc = [float(np.mean((np.nan_to_num(train_seen, nan=-1.0) >= t) == (train_labels == 1))) for t in candidates]
    t_best = float(candidates[int(np.argmax(train_acc))])
    ok = (np.nan_to_num(seen, nan=-1.0) >= t_best) == (labels == 1)
    print(
        f"\nhead-point oracle (the metadata's head point; collision when the map reads >= {100 * t_best:.2f} cm in "
        f"front of the fitted plane there, the training split's best threshold; the label's is "
        f"{100 * threshold:.0f} cm): {100 * ok.mean():.1f} % of {len(ok)}; good plane "
        f"{100 * ok[good_plane].mean():.1f} % ({int(good_plane.sum())}), plane off "
        f"{100 * ok[~good_plane].mean():.1f} % ({int((~good_plane).sum())})"
    )
    if not models:
        return 0
    edge = at_edge(frames, spec, args.edge)
    for path, model in zip(args.checkpoint, models, strict=True):
        inputs = model.inputs_from_split(split)
        p = model.predict_proba(inputs)
        right = (p >= 0.5).astype(int) == labels
        wrong = np.flatnonzero(~right)
        cats = []
        for i in wrong:
            if not abs(plane_err[i]) <= args.tolerance:
                cats.append("plane off")
            elif edge[i]:
                cats.append("head at the edge")
            elif np.isfinite(seen[i]) and abs(seen[i] - t_best) <= args.band:
                cats.append("at the line")
            elif np.isfinite(seen[i]) and (seen[i] >= t_best) != (labels[i] == 1):
                cats.append("map misleads")
            elif labels[i] == 0 and not np.isfinite(prot[i]):
                cats.append("no head")
            else:
                cats.append("other")
        print(
            f"\n{model.kind} ({path}): {100 * right.mean():.1f} %, {len(wrong)} errors; good plane "
            f"{100 * right[good_plane].mean():.1f} %, plane off {100 * right[~good_plane].mean():.1f} %"
        )
        config = getattr(model.net, "config", None)
        if model.kind == "cgmnet" and getattr(config, "depth_reference", None) == "fence_plane":
            bad = ~good_plane & known
            ref = reference_if_true_face(split.cgm, planes, frames, bad, spec, config.floor_slope)
            right_face = (proba_with_reference(model.net, split.cgm, ref) >= 0.5).astype(int) == labels
            print(
                f"with the true face as the reference of the {int(bad.sum())} frames whose plane is off (the rest as "
                f"fitted): {100 * right_face.mean():.1f} % ({int(right_face.sum())} against {int(right.sum())} of "
                f"{len(right)}); plane off {100 * right_face[bad].mean():.1f} %"
            )
        count = Counter(cats)
        print(" · ".join(f"{c}: {count[c]}" for c in CATEGORIES))
        print(
            "\n| frame | truth | P(collision) | protrusion cm | map vs face cm | map vs fitted plane cm | plane off cm "
            "| fence | distance m | hard | why |"
        )
        print("|---:|---|---:|---:|---:|---:|---:|---|---:|---|---|")
        for i, cat in zip(wrong, cats, strict=True):
            f = frames[i]
            truth = "collision" if labels[i] == 1 else "no collision"
            print(
                f"| {i} | {truth} | {p[i]:.2f} | {_cm(prot[i])} | {_cm(reading[i])} | {_cm(seen[i])} "
                f"| {_cm(plane_err[i])} | {f.get('fence_kind')} | {dist[i]:.2f} | {bool(f.get('hard_case'))} | {cat} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

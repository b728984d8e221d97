"""The collision report: the paper's Tables 1 and 2, Figures 6/7, 9, 10/11, 12 and 13, calibration and
robustness, written to a folder as PNGs plus ``report.md``."""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from freespace.core.atomic import atomic_write
from freespace.eval.collision import CLEAR_MARGIN_M, Evaluation, markdown_families
from freespace.eval.figures import cgm_input_kind, plot_cgm
from freespace.eval.figures_training import plot_confusion, plot_feature_maps, plot_filters, plot_learning_curves
from freespace.eval.metrics import accuracy, markdown_confusion
from freespace.predict.collision import CollisionModel

PAPER_ACCURACY = {"cgmnet": 0.931, "voxnet": 0.739}
PAPER_BYTES = {"raw cloud": 4508.9e3, "CGM": 5.7e3}


def _kb(n: float) -> str:
    return f"{n / 1000:,.1f}"


def table1(data: Any) -> list[tuple[str, float, str]]:
    """Bytes per frame: (representation, bytes, how it was measured)."""
    from freespace.grid import encode_cgm

    test = data.test
    n = max(len(test.labels), 1)
    h, w = 480, 848
    rows = [("raw cloud, float32 x y z of every D435 pixel (848 x 480)", 12.0 * h * w, "12 bytes x 407,040 points")]
    valid = [f.get("valid_pixels") for f in test.frames if isinstance(f, dict) and f.get("valid_pixels")]
    if valid:
        rows.append(("raw cloud, valid pixels only", 12.0 * float(np.mean(valid)), "mean over the test split"))
    vox = test.voxels
    rows.append((f"voxel grid {vox.shape[1]}^3, uint8", float(np.prod(vox.shape[1:])), "uncompressed"))
    packed = [len(np.packbits(v)) for v in vox[: min(len(vox), 64)]]
    rows.append(
        (f"voxel grid {vox.shape[1]}^3, 1 bit per voxel", float(np.mean(packed)) if packed else 0.0, "packed bits")
    )
    for f16 in (False, True):
        sizes = [len(encode_cgm(c, data.spec, float16=f16)) for c in test.cgm[: min(n, 64)]]
        rows.append(
            (
                f"CGM {data.spec.shape}, compressed {'float16' if f16 else 'float32'}",
                float(np.mean(sizes)) if sizes else 0.0,
                "one .cgm.npz per frame, mean",
            )
        )
    return rows


def _bins(values: np.ndarray, edges: Sequence[float]) -> list[tuple[str, np.ndarray]]:
    out = []
    for lo, hi in itertools.pairwise(edges):
        out.append((f"{lo:g} to {hi:g}", (values >= lo) & (values < hi)))
    return out


def _number(value: object) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else float("nan")


def _accuracy_table(evaluations: Sequence[Evaluation], title: str, groups: Sequence[tuple[str, np.ndarray]]) -> str:
    """A Markdown table: one row per (label, frame mask) group with at least one frame, one column per model."""
    lines = [
        f"| {title} | frames | " + " | ".join(e.name for e in evaluations) + " |",
        "|---|---:|" + "---:|" * len(evaluations),
    ]
    for label, sel in groups:
        if not sel.any():
            continue
        cells = []
        for e in evaluations:
            acc = accuracy(e.labels[sel], (e.probabilities[sel] >= 0.5).astype(np.int64))
            cells.append(f"{100 * acc.value:.1f} %")
        lines.append(f"| {label} | {int(sel.sum())} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def robustness(
    evaluations: Sequence[Evaluation], frames: Sequence[dict], key: str, edges: Sequence[float], unit: str
) -> str:
    """A Markdown table of accuracy per bin of a per-frame metadata value (fence distance, protrusion...)."""
    values = np.array([_number(f.get(key)) if isinstance(f, dict) else np.nan for f in frames])
    return _accuracy_table(evaluations, f"{key} [{unit}]", _bins(values, edges))


def robustness_by_kind(evaluations: Sequence[Evaluation], frames: Sequence[dict], key: str) -> str:
    """A Markdown table of accuracy per value of a categorical per-frame metadata entry (fence kind, feed...)."""
    values = np.array([str(f.get(key)) if isinstance(f, dict) else "None" for f in frames])
    return _accuracy_table(evaluations, key, [(v, values == v) for v in sorted(set(values))])


def _cgmnet_maps(model: CollisionModel, cgm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    net = model.net
    assert net is not None
    with torch.no_grad():
        x = net.normalize(torch.from_numpy(cgm[None]))
        a1 = torch.relu(net.conv1(x))
        a2 = torch.relu(net.conv2(net.pool(a1)))
    return a1[0].numpy(), a2[0].numpy()


def write_report(
    out_dir: str | Path,
    data: Any,
    models: dict[str, CollisionModel],
    evaluations: dict[str, Evaluation],
    extra_sections: Sequence[str] = (),
    split_name: str = "test split",
) -> Path:
    """Write every figure and ``report.md`` into ``out_dir``; returns the Markdown file's path.

    ``data.test`` is what the evaluations ran on and what the figures and robustness tables show; ``split_name``
    names it in the page ("test split"; ``freespace collision eval --split`` passes the one it evaluated).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    card = data.card
    md: list[str] = [
        "# Collision prediction report",
        "",
        f"Data set: `{card.get('format', '?')}` seed {card.get('seed')}, per class {card.get('per_class')}; "
        f"counts {json.dumps(card.get('counts', {}))}. Test frames come from seeds never used for training.",
        "",
    ]
    md += _table1_section(data)
    md += _table2_section(models, evaluations, split_name)
    md += _confusion_section(out, evaluations, split_name)
    md += _learning_curves_section(out, models)
    labels = np.asarray(data.test.labels)
    examples = {"collision": int(np.argmax(labels == 1)), "no_collision": int(np.argmax(labels == 0))}
    md += _cgm_section(out, data, examples, split_name)
    md += _cgmnet_section(out, data, models, examples)
    md += _robustness_section(list(evaluations.values()), data.test.frames)
    md += list(extra_sections)
    path = out / "report.md"
    with atomic_write(path) as tmp:
        tmp.write_text("\n".join(md) + "\n", encoding="utf-8")
    return path


def _table1_section(data: Any) -> list[str]:
    """Table 1 (bytes per frame, :func:`table1`) beside the paper's."""
    md = ["## Table 1: bytes per frame", "", "| representation | KB per frame | measured as |", "|---|---:|---|"]
    for name, nbytes, how in table1(data):
        md.append(f"| {name} | {_kb(nbytes)} | {how} |")
    md += [
        f"| paper: raw cloud / CGM | {_kb(PAPER_BYTES['raw cloud'])} / {_kb(PAPER_BYTES['CGM'])} | Jo & Moon, "
        "Table 1 |",
        "",
        "KB = 1000 bytes.",
        "",
    ]
    return md


def _table2_section(
    models: dict[str, CollisionModel], evaluations: dict[str, Evaluation], split_name: str
) -> list[str]:
    """Table 2: each model's accuracy with its interval, calibration, speed and the paper's figure, then its
    false alarms on the clear frames."""
    md = [
        f"## Table 2: accuracy on the {split_name}",
        "",
        "| model | accuracy | 95 % interval | ECE | ms per frame | paper |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, e in evaluations.items():
        lo, hi = e.accuracy.interval
        paper = PAPER_ACCURACY.get(models[name].kind if name in models else "", None)
        md.append(
            f"| {name} | {100 * e.accuracy.value:.1f} % | {100 * lo:.1f}-{100 * hi:.1f} % | {e.ece:.3f} | "
            f"{1000 * e.seconds_per_frame:.2f} | {'' if paper is None else f'{100 * paper:.1f} %'} |"
        )
    for name, e in evaluations.items():
        alarms, clear = e.false_alarms
        if clear:
            md.append(
                f"| {name}: false alarms on {clear} frames with no head within {100 * CLEAR_MARGIN_M:.0f} cm | "
                f"{100 * alarms / clear:.1f} % | | | | |"
            )
    md += [
        "",
        "ECE: expected calibration error of the predicted class's probability (10 bins). "
        f"ms per frame: batched inference on the stored inputs of the {split_name}.",
        "",
    ]
    return md


def _confusion_section(out: Path, evaluations: dict[str, Evaluation], split_name: str) -> list[str]:
    """Figure 13: each model's confusion matrix as a table and a picture."""
    md = ["## Figure 13: confusion matrices (rows: detected; columns: true situation)", ""]
    for name, e in evaluations.items():
        png = plot_confusion(e.confusion, out / f"confusion_{name}.png", title=f"{name}: {split_name}")
        md += [f"### {name}", "", markdown_confusion(e.confusion), "", f"![{name}]({png.name})", ""]
    return md


def _learning_curves_section(out: Path, models: dict[str, CollisionModel]) -> list[str]:
    """Figure 12: the learning curves of the trained models that kept their history (none: no section)."""
    histories = {
        n: m.info["metadata"]["history"]
        for n, m in models.items()
        if m.net is not None and "history" in (m.info.get("metadata") or {})
    }
    if not histories:
        return []
    png = plot_learning_curves(histories, out / "learning_curves.png", title="Figure 12: learning curves")
    return ["## Figure 12: learning curves", "", f"![learning curves]({png.name})", ""]


def _cgm_section(out: Path, data: Any, examples: dict[str, int], split_name: str) -> list[str]:
    """Figures 6 and 7: the CGM channels of the ``examples`` frame of each class the split holds, labelled by
    what the data set's maps hold (its card's ``input_kind``: counts or fused log-odds; its spec's
    ``cell_depth``: mean or nearest depth)."""
    labels = np.asarray(data.test.labels)
    card = data.card if isinstance(getattr(data, "card", None), dict) else {}
    md = [f"## Figures 6 and 7: CGM channels of a frame of each class ({split_name})", ""]
    for cls, i in examples.items():
        if not (labels == (1 if cls == "collision" else 0)).any():
            continue
        cgm = data.test.cgm[i]
        kind = cgm_input_kind(cgm, card)  # the card's input_kind; older cards (counts) have none
        png = plot_cgm(cgm, data.spec, out / f"cgm_{cls}.png", title=f"frame {i}: {cls}", input_kind=kind)
        md += [f"![{cls}]({png.name})", ""]
    return md


def _cgmnet_section(out: Path, data: Any, models: dict[str, CollisionModel], examples: dict[str, int]) -> list[str]:
    """Figures 9, 10 and 11 of the first trained CGMNet: its first-layer filters and the maps after its first two
    convolutions for the ``examples`` frames (no CGMNet: no section)."""
    cgmnet = next((m for m in models.values() if m.kind == "cgmnet"), None)
    if cgmnet is None or cgmnet.net is None:
        return []
    w = cgmnet.net.conv1.weight.detach().numpy()
    png = plot_filters(w, out / "filters_conv1.png", title="Figure 9: CGMNet's 20 first-layer filters")
    md = ["## Figure 9: learned filters", "", f"![filters]({png.name})", ""]
    md += ["## Figures 10 and 11: filtered maps", ""]
    for cls, i in examples.items():
        a1, a2 = _cgmnet_maps(cgmnet, data.test.cgm[i])
        p1 = plot_feature_maps(a1, out / f"maps_conv1_{cls}.png", title=f"{cls}: after conv 1 (20 maps)")
        p2 = plot_feature_maps(a2, out / f"maps_conv2_{cls}.png", title=f"{cls}: after conv 2 (40 maps)")
        md += [f"![{cls} conv1]({p1.name})", "", f"![{cls} conv2]({p2.name})", ""]
    return md


def _robustness_section(evs: list[Evaluation], frames: Sequence[dict]) -> list[str]:
    """Accuracy per bin of fence distance and protrusion, per fence kind, feed and hard case (where the frames
    say), and per scene family."""
    md = ["## Robustness", ""]
    for key, edges, unit in (
        ("fence_distance_m", (0.4, 0.6, 0.8, 1.0, 1.2, 1.5001), "m"),
        ("protrusion_m", (-1.0, 0.0, 0.05, 0.1, 0.2, 1.0), "m"),
    ):
        if any(isinstance(f, dict) and key in f for f in frames):
            md += [robustness(evs, frames, key, edges, unit), ""]
    for key in ("fence_kind", "feed", "hard_case"):
        if any(isinstance(f, dict) and key in f for f in frames):
            md += [robustness_by_kind(evs, frames, key), ""]
    families = markdown_families(evs)
    if families:
        md += [
            "### Scene families",
            "",
            "False alarms: frames called collisions among the no-collision frames with no cow part within "
            f"{100 * CLEAR_MARGIN_M:.0f} cm of the fence's face.",
            "",
            families,
            "",
        ]
    return md

"""Pictures of training and of what a CNN learned: learning curves (the paper's Figure 12), convolution filters
(Figure 9), feature maps (Figures 10 and 11) and the confusion matrix (Figure 13), as PNG files.

Same drawing rules as :mod:`freespace.eval.figures`: a plain :class:`~matplotlib.figure.Figure` on the Agg
canvas, written atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from freespace.core.errors import FreespaceInputError
from freespace.eval.figures import _save


def plot_learning_curves(
    histories: Mapping[str, Mapping[str, Sequence[float]]], path: str | os.PathLike[str], title: str = ""
) -> Path:
    """Loss and accuracy per epoch, training and test, one line pair per model.

    Args:
        histories: model name -> dict with ``epoch``, ``train_loss``, ``test_loss``, ``train_accuracy``,
            ``test_accuracy`` lists (``freespace.train.classifier.History.to_dict()``).
        path: PNG to write.
    """
    if not histories:
        raise FreespaceInputError("plot_learning_curves needs at least one history")
    fig = Figure(figsize=(11, 4.2))
    ax_loss, ax_acc = fig.subplots(1, 2)
    for (name, h), color in zip(histories.items(), ("C0", "C1", "C2", "C3", "C4"), strict=False):
        ep = h["epoch"]
        ax_loss.plot(ep, h["train_loss"], color=color, label=f"{name} train")
        ax_loss.plot(ep, h["test_loss"], color=color, linestyle="--", label=f"{name} test")
        ax_acc.plot(ep, [100 * a for a in h["train_accuracy"]], color=color, label=f"{name} train")
        ax_acc.plot(ep, [100 * a for a in h["test_accuracy"]], color=color, linestyle="--", label=f"{name} test")
    ax_loss.set(xlabel="epoch", ylabel="cross-entropy loss", title="loss")
    ax_acc.set(xlabel="epoch", ylabel="accuracy [%]", title="accuracy")
    for ax in (ax_loss, ax_acc):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_filters(weight: np.ndarray, path: str | os.PathLike[str], title: str = "") -> Path:
    """First-layer convolution filters, (F, C, k, k): a grid of F columns by C rows, each on its own scale."""
    w = np.asarray(weight, dtype=np.float64)
    if w.ndim != 4:
        raise FreespaceInputError(f"filters must be (F, C, k, k), got {w.shape}")
    f, c = w.shape[:2]
    fig = Figure(figsize=(max(4.0, 0.6 * f) + 1.2, 0.8 * c + 0.8))
    axes = np.atleast_2d(fig.subplots(c, f, squeeze=False))
    lim = np.abs(w).max() or 1.0
    image = None
    for j in range(c):
        for i in range(f):
            ax = axes[j, i]
            image = ax.imshow(w[i, j], cmap="RdBu_r", vmin=-lim, vmax=lim)
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_title(str(i + 1), fontsize=7)
        axes[j, 0].set_ylabel(f"ch {j}", fontsize=8)
    if image is not None:
        bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.9, fraction=0.04, pad=0.02)
        bar.set_label("weight, linear", fontsize=7)
        bar.ax.tick_params(labelsize=7)
    note = "red > 0 > blue, one colour scale for all"
    fig.suptitle(f"{title or f'{f} filters x {c} input channels'} ({note})", fontsize=10)
    return _save(fig, path)


def plot_feature_maps(maps: np.ndarray, path: str | os.PathLike[str], title: str = "", limit: int = 40) -> Path:
    """Feature maps (F, H, W) of one input, at most ``limit`` of them, each on its own colour scale (dark: its
    lowest activation, bright: its highest; the figure's note says so)."""
    m = np.asarray(maps, dtype=np.float64)
    if m.ndim != 3:
        raise FreespaceInputError(f"feature maps must be (F, H, W), got {m.shape}")
    m = m[:limit]
    n = len(m)
    cols = min(10, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(1.6 * cols, 1.2 * rows + 0.6))
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False))
    for k, ax in enumerate(axes.flat):
        ax.set_xticks([])
        ax.set_yticks([])
        if k < n:
            ax.imshow(m[k], cmap="viridis")
            ax.set_title(str(k + 1), fontsize=7)
        else:
            ax.set_axis_off()
    note = "each map on its own colour scale: dark = its lowest activation, yellow = its highest"
    fig.suptitle(f"{title}\n{note}" if title else note, fontsize=10)
    return _save(fig, path)


def plot_confusion(matrix: np.ndarray, path: str | os.PathLike[str], title: str = "") -> Path:
    """The Figure 13 confusion matrix: rows detected collision / no collision, columns the true situation."""
    m = np.asarray(matrix)
    if m.shape != (2, 2):
        raise FreespaceInputError(f"confusion matrix must be (2, 2), got {m.shape}")
    fig = Figure(figsize=(5.0, 3.8))
    ax = fig.subplots()
    image = ax.imshow(m, cmap="Blues", vmin=0)
    fig.colorbar(image, ax=ax, label="frames, linear scale", shrink=0.9)
    total = max(int(m.sum()), 1)
    for r in range(2):
        for c in range(2):
            ax.text(
                c,
                r,
                f"{int(m[r, c])}\n{100 * m[r, c] / total:.1f} %",
                ha="center",
                va="center",
                color="white" if m[r, c] > m.max() / 2 else "black",
            )
    ax.set_xticks([0, 1], ["collision", "no collision"])
    ax.set_yticks([0, 1], ["collision", "no collision"])
    ax.set_xlabel("true situation")
    ax.set_ylabel("detected")
    ax.set_title(title or "confusion matrix (test set)")
    fig.tight_layout()
    return _save(fig, path)

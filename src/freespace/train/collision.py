"""Train the paper's collision models (CGMNet, VoxNet) or tune the geometric rule on a barn data set."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from freespace.core.errors import FreespaceInputError
from freespace.train.classifier import History, TrainConfig, train_classifier

if TYPE_CHECKING:
    from freespace.models.cgmnet import DepthReference

KINDS = ("cgmnet", "voxnet", "rule")


def split_tensors(kind: str, split: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """(inputs, labels) of a data set split as the model reads them: CGMs (N, 2, H, W) or voxels (N, 1, D, D, D)."""
    x = torch.from_numpy(split.voxels.astype(np.float32))[:, None] if kind == "voxnet" else torch.from_numpy(split.cgm)
    return x, torch.from_numpy(np.asarray(split.labels, dtype=np.int64))


def train_collision_model(
    kind: str,
    data: Any,
    run_dir: str | Path,
    config: TrainConfig = TrainConfig(),
    *,
    resume: bool = False,
    log: Callable[[str], None] | None = print,
    depth_reference: DepthReference = "sensor",
    depth_clip: tuple[float, float] | None = None,
) -> History | None:
    """Train ``kind`` on ``data.train`` (a loaded barn data set) and write it to ``run_dir``.

    CGMNet's input normalisation comes from the training split's channel statistics and is stored with its
    weights; VoxNet's grid region is stored in the checkpoint's metadata. The rule is tuned on the training split
    and saved as ``rule.json`` (returns None: it has no learning curve). ``depth_reference`` is CGMNet's
    (:class:`~freespace.models.cgmnet.CGMNetConfig`): "sensor" (the paper's), "frame_mean" or "fence_plane";
    ``depth_clip`` (lo, hi), metres, its clamp of channel 1 after the reference (None: none).
    """
    from freespace.models import channel_statistics, create_model
    from freespace.models.rule import FenceRule

    if kind not in KINDS:
        raise FreespaceInputError(f"model must be one of {KINDS}, got {kind!r}")
    run_dir = Path(run_dir)
    if kind == "rule":
        rule = FenceRule(spec=data.spec).fit(data.train.cgm, data.train.labels)
        rule.save(run_dir / "rule.json")
        if log is not None:
            acc = float((rule.predict(data.train.cgm) == data.train.labels).mean())
            log(
                f"rule: margin {rule.margin} m, max_front {rule.max_front} m, min_cells {rule.min_cells}, "
                f"training accuracy {100 * acc:.1f} %"
            )
        return None
    x_train, y_train = split_tensors(kind, data.train)
    x_test, y_test = split_tensors(kind, data.test)
    side = None
    if kind == "cgmnet":
        if depth_reference == "fence_plane":
            # the model's side input (CGMNet.side_input), once per frame: for the statistics and every epoch
            from freespace.models.cgmnet import fence_plane_depth

            t0 = time.perf_counter()
            side = (fence_plane_depth(x_train, data.spec), fence_plane_depth(x_test, data.spec))
            if log is not None:
                log(f"fence planes of {len(x_train) + len(x_test)} frames: {time.perf_counter() - t0:.1f} s")
        mean, std = channel_statistics(
            x_train,
            depth_reference=depth_reference,
            grid=data.spec,
            depth_clip=depth_clip,
            reference=None if side is None else side[0],
        )
        torch.manual_seed(config.seed)  # initial weights
        model = create_model(
            "cgmnet", grid=data.spec, mean=mean, std=std, depth_reference=depth_reference, depth_clip=depth_clip
        )
    else:
        torch.manual_seed(config.seed)  # initial weights
        model = create_model("voxnet", grid_size=int(data.train.voxels.shape[1]))
    metadata = {"grid_spec": data.spec.to_dict(), "data": str(data.path), "data_card": data.card}
    return train_classifier(
        model,
        (x_train, y_train),
        (x_test, y_test),
        config,
        run_dir,
        resume=resume,
        metadata=metadata,
        log=log,
        side=side,
    )

"""Train the paper's collision models (CGMNet, VoxNet) or tune the geometric rule on a barn data set."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.grid.plane import FLOOR_CELLS_SLOPE
from freespace.models.cgmnet import check_floor_slope
from freespace.models.variants import get_variant
from freespace.train.classifier import History, TrainConfig, train_classifier
from freespace.train.engine import check_run_folder

if TYPE_CHECKING:
    from freespace.models.cgmnet import DepthReference

KINDS = ("cgmnet", "voxnet", "rule")

#: What ``freespace collision train`` and the demo use for a setting that is not given, per model. CGMNet
#: measures its depth channel from each map's fitted fence plane, clamped to [-0.3, 0.1] m, with Adam weight decay
#: 1e-4 over 16 epochs: 89.5 % on the paper-sized test split, against 89.8-90.2 % with 20 epochs (two runs; one
#: frame of 400 apart from the first, at four fifths of the time) and 78.5 % for the paper's depth from the sensor
#: with 5e-4 and 12 epochs (docs/collision-experiments.md, the records of 2026-12-18).
#: ``depth_reference="sensor"`` gives the paper's CGM. VoxNet keeps 12 epochs and 5e-4. The fence-plane channel
#: also reads floor-like cells as behind the fence (``floor_slope``, :data:`FLOOR_CELLS_SLOPE`):
#: 95.0 % against 94.0 % on the nearest-depth data set with seed 0, 93.2 % for both with seed 1
#: (docs/collision-experiments.md).
RECIPES: dict[str, dict[str, Any]] = {
    "cgmnet": dict(get_variant("cgmnet").recipe),
    "voxnet": dict(get_variant("voxnet").recipe),
    "rule": {},
}
#: CGMNet's clamp of channel 1 (metres, after its reference) when none is given, per depth reference: a head
#: protrudes at most 30 cm, and everything more than 10 cm behind the fence face then reads alike.
DEFAULT_DEPTH_CLIP: dict[str, tuple[float, float] | None] = {
    "sensor": None,
    "frame_mean": None,
    "fence_plane": (-0.3, 0.1),
}
#: ``depth_clip`` of :func:`resolve_recipe`: the depth reference's default clamp.
AUTO = "auto"

#: Keys of a collision training config beside :class:`TrainConfig`'s: CGMNet's depth input.
RECIPE_KEYS: tuple[str, ...] = ("depth_reference", "depth_clip", "floor_slope")


def read_collision_config(
    data: dict[str, Any], path: str | Path | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a collision training config (a parsed ``--config`` file) into (:class:`TrainConfig` fields, recipe).

    The recipe holds what :func:`resolve_recipe` takes: ``depth_reference`` ("sensor", "frame_mean",
    "fence_plane"), ``depth_clip`` ([lo, hi] metres, or false: no clamp) and ``floor_slope`` (a slope, or false:
    none); a key left out takes the model's default. TOML has no null, hence false.

    Raises:
        FreespaceInputError: naming ``path``: unknown keys or bad values.
    """
    train = {k: v for k, v in data.items() if k not in RECIPE_KEYS}
    TrainConfig.from_dict(train, path)  # checks the keys and values now, naming the file
    recipe: dict[str, Any] = {}
    try:
        if "depth_reference" in data:
            ref = data["depth_reference"]
            if ref not in ("sensor", "frame_mean", "fence_plane"):
                raise FreespaceInputError(f"depth_reference must be sensor, frame_mean or fence_plane, got {ref!r}")
            recipe["depth_reference"] = ref
        if "depth_clip" in data:
            clip = data["depth_clip"]
            if clip is False or clip is None:
                recipe["depth_clip"] = None
            elif (
                isinstance(clip, list | tuple)
                and len(clip) == 2
                and all(validate.is_finite_number(v) for v in clip)
                and clip[0] < clip[1]
            ):
                recipe["depth_clip"] = (float(clip[0]), float(clip[1]))
            else:
                raise FreespaceInputError(f"depth_clip must be [lo, hi] metres, lo < hi, or false; got {clip!r}")
        if "floor_slope" in data:
            slope = data["floor_slope"]
            if slope is False or slope is None:
                recipe["floor_slope"] = None
            elif not validate.is_finite_number(slope) or slope <= 0:
                raise FreespaceInputError(f"floor_slope must be a slope > 0, or false; got {slope!r}")
            else:
                recipe["floor_slope"] = float(slope)
    except FreespaceInputError as exc:
        if path is None or exc.path is not None:
            raise
        raise FreespaceInputError(exc.reason, path) from None
    return train, recipe


def _saved_run(run_dir: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model config, training config) of the run in ``run_dir``, from its JSON files (no weights read; each file
    read by :func:`freespace.io.jsonfile.read_settings`: no NaN, nothing nested deep, 64-bit integers)."""
    from freespace.io.jsonfile import read_settings

    found = []
    for name, key in (("model.json", "config"), ("optimizer.json", "meta")):
        path = run_dir / name
        if not path.is_file():
            raise FreespaceInputError(
                f"nothing to resume: no {name} (a run folder holds model.* and optimizer.*)", path
            )
        try:
            doc = read_settings(path, "run file", allow_nonfinite=("metadata", "meta"))
        except FreespaceInputError as exc:
            raise FreespaceInputError(f"not a readable run file: {exc.reason}", path) from None
        try:
            part = doc[key] if key == "config" else doc[key].get("train_config") or {}
        except (KeyError, TypeError, AttributeError) as exc:
            raise FreespaceInputError(f"not a readable run file ({exc.__class__.__name__})", path) from None
        if not isinstance(part, dict):
            raise FreespaceInputError(f"'{key}' must be a JSON object", path)
        found.append(part)
    return found[0], found[1]


def _as_clip(clip: Any) -> Any:
    """A clamp as a tuple of floats for comparison (None and anything unusual as they are)."""
    try:
        return None if clip is None or clip == AUTO else tuple(float(v) for v in clip)
    except (TypeError, ValueError):
        return clip


def _resumed_recipe(
    kind: str, run_dir: Path, depth_reference: str | None, depth_clip: Any, floor_slope: Any
) -> dict[str, Any]:
    """The recipe of the run in ``run_dir``; a depth input other than its own is refused."""
    model_cfg, train_cfg = _saved_run(run_dir)
    base: dict[str, Any] = {
        "epochs": train_cfg.get("epochs", RECIPES[kind]["epochs"]),
        "weight_decay": train_cfg.get("weight_decay", RECIPES[kind]["weight_decay"]),
    }
    if kind != "cgmnet":
        return base
    saved_ref = model_cfg.get("depth_reference", "sensor")
    saved_clip, given_clip = _as_clip(model_cfg.get("depth_clip")), _as_clip(depth_clip)
    if (depth_reference is not None and depth_reference != saved_ref) or (
        depth_clip != AUTO and given_clip != saved_clip
    ):
        raise FreespaceInputError(
            f"resume needs the run's own depth input: depth reference {saved_ref!r}, depth clip "
            f"{saved_clip} (its weights were trained on it)",
            run_dir / "model.json",
        )
    saved_floor = model_cfg.get("floor_slope")
    if floor_slope != AUTO and floor_slope != saved_floor:
        raise FreespaceInputError(
            f"resume needs the run's own depth input: floor slope {saved_floor} (its weights were trained on it)",
            run_dir / "model.json",
        )
    base.update(depth_reference=saved_ref, depth_clip=saved_clip, floor_slope=saved_floor)
    return base


def _fresh_recipe(kind: str, depth_reference: str | None, depth_clip: Any, floor_slope: Any) -> dict[str, Any]:
    """:data:`RECIPES`' settings of ``kind`` with the depth input given (AUTO: the reference's default)."""
    plain = TrainConfig()
    base: dict[str, Any] = {"epochs": plain.epochs, "weight_decay": plain.weight_decay}
    base.update({k: v for k, v in RECIPES[kind].items() if k in base})
    if kind == "cgmnet":
        ref = depth_reference if depth_reference is not None else RECIPES["cgmnet"]["depth_reference"]
        if ref not in DEFAULT_DEPTH_CLIP:
            raise FreespaceInputError(f"depth reference must be one of {tuple(DEFAULT_DEPTH_CLIP)}, got {ref!r}")
        base.update(depth_reference=ref, depth_clip=DEFAULT_DEPTH_CLIP[ref] if depth_clip == AUTO else depth_clip)
        if floor_slope == AUTO:
            floor_slope = FLOOR_CELLS_SLOPE if ref == "fence_plane" else None
        base["floor_slope"] = check_floor_slope("resolve_recipe", floor_slope, ref)
    return base


def resolve_recipe(
    kind: str,
    run_dir: str | Path | None = None,
    *,
    resume: bool = False,
    epochs: int | None = None,
    weight_decay: float | None = None,
    depth_reference: DepthReference | None = None,
    depth_clip: tuple[float, float] | str | None = AUTO,
    floor_slope: float | str | None = AUTO,
) -> dict[str, Any]:
    """The settings a training run of ``kind`` uses: those given, the rest from :data:`RECIPES` (a fresh run) or
    from the run being resumed in ``run_dir`` (its model config and training config).

    Args:
        kind: "cgmnet", "voxnet" or "rule".
        run_dir: the run folder; read when ``resume``.
        resume: continue the run in ``run_dir``: what is not given comes from it, and a depth reference or clamp
            other than its own is refused (its weights were trained on that input).
        epochs, weight_decay: None: the default.
        depth_reference: CGMNet's; None: the default (``fence_plane``, or the resumed run's).
        depth_clip: (lo, hi) metres, None for no clamp, or :data:`AUTO`: the depth reference's default
            (:data:`DEFAULT_DEPTH_CLIP`), or the resumed run's.
        floor_slope: CGMNet's :attr:`~freespace.models.cgmnet.CGMNetConfig.floor_slope`: a slope, None for none,
            or :data:`AUTO`: :data:`~freespace.grid.plane.FLOOR_CELLS_SLOPE` with the fence plane (none with the
            other references), or the resumed run's.

    Returns:
        {"epochs", "weight_decay"} and, for CGMNet, {"depth_reference", "depth_clip"} (a tuple or None) and
        {"floor_slope"} (a float or None).

    Raises:
        FreespaceInputError: an unknown kind, a depth option for a model without a depth channel, a resumed run
            that cannot be read or whose depth input differs.
    """
    if kind not in KINDS:
        raise FreespaceInputError(f"model must be one of {KINDS}, got {kind!r}")
    if kind != "cgmnet" and (depth_reference is not None or depth_clip != AUTO or floor_slope != AUTO):
        raise FreespaceInputError(
            f"depth reference, depth clip and floor slope are CGMNet's settings; {kind} has no depth channel"
        )
    if resume and kind != "rule":
        if run_dir is None:
            raise FreespaceInputError("resume needs the run folder")
        base = _resumed_recipe(kind, Path(run_dir), depth_reference, depth_clip, floor_slope)
    else:
        base = _fresh_recipe(kind, depth_reference, depth_clip, floor_slope)
    if epochs is not None:
        base["epochs"] = epochs
    if weight_decay is not None:
        base["weight_decay"] = weight_decay
    return base


def split_tensors(kind: str, split: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """(inputs, labels) of a data set split as the model reads them: CGMs (N, 2, H, W) or voxels (N, 1, D, D, D)."""
    x = torch.from_numpy(split.voxels.astype(np.float32))[:, None] if kind == "voxnet" else torch.from_numpy(split.cgm)
    return x, torch.from_numpy(np.asarray(split.labels, dtype=np.int64))


def _tune_rule(data: Any, run_dir: Path, log: Callable[[str], None] | None, overwrite: bool) -> None:
    """Tune the fence rule on the training split and save it as ``rule.json``, alone in ``run_dir`` (absent or
    empty, or replaced whole with ``overwrite``: never beside a network's checkpoint)."""
    from freespace.core.outputs import staged_folder
    from freespace.models.rule import FenceRule

    check_run_folder(run_dir, False, overwrite)
    rule = FenceRule(spec=data.spec).fit(data.train.cgm, data.train.labels)
    with staged_folder(run_dir, overwrite=overwrite) as tmp:
        rule.save(tmp / "rule.json")
    if log is not None:
        acc = float((rule.predict(data.train.cgm) == data.train.labels).mean())
        log(
            f"rule: margin {rule.margin} m, max_front {rule.max_front} m, min_cells {rule.min_cells}, "
            f"training accuracy {100 * acc:.1f} %"
        )


def _saved_train_candidates(run_dir: Path) -> int | None:
    """The candidate planes of the training references of the run in ``run_dir`` (its metadata), or None (a run
    made before they were recorded: its model's own)."""
    from freespace.io.jsonfile import read_settings

    doc = read_settings(run_dir / "model.json", "run file", allow_nonfinite=("metadata", "meta"))
    value = (doc.get("metadata") or {}).get("train_plane_candidates")
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _fence_planes(
    x_train: torch.Tensor,
    x_test: torch.Tensor,
    spec: Any,
    floor_slope: float | None,
    log: Callable[[str], None] | None,
    candidates: int,
    train_candidates: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The model's side input (CGMNet.side_input) of both splits, once per frame: for the statistics and every
    epoch, (N, 1, H, W) metres each. The test split's planes are fitted as the model fits them (``candidates``),
    the training split's with ``train_candidates``."""
    from freespace.models.cgmnet import fence_plane_depth

    t0 = time.perf_counter()
    side = (
        fence_plane_depth(x_train, spec, floor_slope, train_candidates),
        fence_plane_depth(x_test, spec, floor_slope, candidates),
    )
    if log is not None:
        log(f"fence planes of {len(x_train) + len(x_test)} frames: {time.perf_counter() - t0:.1f} s")
    return side


def _cgmnet_input(
    data: Any,
    run_dir: Path,
    resume: bool,
    hidden: int | None,
    count_transform: str | None,
    plane_candidates: int | None = None,
    head: str | None = None,
) -> tuple[int | None, str, int, str]:
    """(hidden, count transform, plane candidates, head) of a CGMNet run: those given, or the resumed run's
    (another count transform, number of candidate planes or head than its own is refused); the transform resolved
    and checked against the data's input kind by :class:`~freespace.models.cgmnet.CGMNetConfig` (None: log1p for
    counts, none for log-odds), the candidates None: :data:`~freespace.models.cgmnet.PLANE_CANDIDATES`, the head
    None: "fc"."""
    from freespace.models.cgmnet import PLANE_CANDIDATES, CGMNetConfig

    if resume:
        saved = _saved_run(run_dir)[0]
        hidden = saved.get("hidden") if hidden is None else hidden
        if count_transform is not None and count_transform != saved.get("count_transform"):
            raise FreespaceInputError(
                f"resume needs the run's own count transform, {saved.get('count_transform')!r} (its weights were "
                "trained on it)",
                run_dir / "model.json",
            )
        count_transform = saved.get("count_transform")
        own = saved.get("plane_candidates", PLANE_CANDIDATES)
        if plane_candidates is not None and plane_candidates != own:
            raise FreespaceInputError(
                f"resume needs the run's own fence-plane fit, {own} candidate planes (its weights were trained on "
                "its references)",
                run_dir / "model.json",
            )
        plane_candidates = own
        own_head = saved.get("head", "fc")
        if head is not None and head != own_head:
            raise FreespaceInputError(
                f"resume needs the run's own head, {own_head!r} (its weights are that network's)",
                run_dir / "model.json",
            )
        head = own_head
    input_kind = data.card.get("input_kind", "counts")
    config = CGMNetConfig(
        grid=data.spec,
        input_kind=input_kind,
        count_transform=count_transform,
        plane_candidates=PLANE_CANDIDATES if plane_candidates is None else plane_candidates,
        head="fc" if head is None else head,
    )
    return hidden, str(config.count_transform), config.plane_candidates, config.head


def _new_cgmnet(
    data: Any,
    x_train: torch.Tensor,
    reference: torch.Tensor | None,
    recipe: dict[str, Any],
    seed: int,
    hidden: int | None,
    count_transform: str,
    plane_candidates: int,
    head: str = "fc",
) -> torch.nn.Module:
    """A fresh CGMNet for ``data``: its input kind (a fused set's log-odds or counts), the training split's
    channel statistics under the recipe's depth input and ``count_transform`` (resolved by :func:`_cgmnet_input`),
    seeded initial weights."""
    from freespace.models import channel_statistics, create_model

    depth_reference, depth_clip = recipe.get("depth_reference", "sensor"), recipe.get("depth_clip")
    floor_slope = recipe.get("floor_slope")
    input_kind = data.card.get("input_kind", "counts")  # fused sets: log-odds in channel 0
    mean, std = channel_statistics(
        x_train,
        count_transform=count_transform,
        depth_reference=depth_reference,
        grid=data.spec,
        depth_clip=depth_clip,
        reference=reference,
    )
    torch.manual_seed(seed)  # initial weights
    return create_model(
        "cgmnet",
        **({} if hidden is None else {"hidden": hidden}),
        grid=data.spec,
        input_kind=input_kind,
        count_transform=count_transform,
        mean=mean,
        std=std,
        depth_reference=depth_reference,
        depth_clip=depth_clip,
        floor_slope=floor_slope,
        plane_candidates=plane_candidates,
        head=head,
    )


def train_collision_model(
    kind: str,
    data: Any,
    run_dir: str | Path,
    config: TrainConfig | None = None,
    *,
    resume: bool = False,
    log: Callable[[str], None] | None = print,
    depth_reference: DepthReference | None = None,
    depth_clip: tuple[float, float] | str | None = AUTO,
    floor_slope: float | str | None = AUTO,
    hidden: int | None = None,
    count_transform: str | None = None,
    overwrite: bool = False,
    plane_candidates: int | None = None,
    train_plane_candidates: int | None = None,
    head: str | None = None,
) -> History | None:
    """Train ``kind`` on ``data.train`` (a loaded barn data set) and write it to ``run_dir``.

    CGMNet's input normalisation comes from the training split's channel statistics and is stored with its
    weights; VoxNet's grid region is stored in the checkpoint's metadata. The rule is tuned on the training split
    and saved as ``rule.json`` (returns None: it has no learning curve). ``depth_reference`` is CGMNet's
    (:class:`~freespace.models.cgmnet.CGMNetConfig`): "sensor" (the paper's), "frame_mean" or "fence_plane";
    ``depth_clip`` (lo, hi), metres, its clamp of channel 1 after the reference (None: none). What is not given
    comes from :func:`resolve_recipe`: :data:`RECIPES` for a fresh run (``config`` None: its epochs and weight
    decay), the run's own settings when resuming. ``hidden``: CGMNet's fully connected width (None: the paper's
    1024, or the resumed run's); 32 makes a 4 MB network instead of 135 MB. ``count_transform``: what CGMNet's
    channel 0 reads (:class:`~freespace.models.cgmnet.CGMNetConfig`; None: log1p of the hit counts, or the resumed
    run's). ``plane_candidates``: the fence-plane fit's candidate planes
    (:attr:`~freespace.models.cgmnet.CGMNetConfig.plane_candidates`; None: 2, or the resumed run's), what the
    model fits at inference and on the test split; ``train_plane_candidates`` those of the training split's
    references (None: the same). The shipped model trains on references of 2 candidates and runs with 8: its
    network learns from planes that are wrong more often, and it is then given better ones
    (docs/collision-families-2026-12-24.md). ``head``: what reads CGMNet's second pool
    (:attr:`~freespace.models.cgmnet.CGMNetConfig.head`; None: "fc", the paper's, or the resumed run's).
    ``run_dir`` must be absent or empty
    for a fresh run, unless ``overwrite`` (it is then replaced whole); a rule is tuned in one go (no ``resume``).
    """
    from freespace.models import create_model

    if kind not in KINDS:
        raise FreespaceInputError(f"model must be one of {KINDS}, got {kind!r}")
    run_dir = Path(run_dir)
    if kind != "rule":
        check_run_folder(run_dir, resume, overwrite)  # before minutes of fence planes
    recipe = resolve_recipe(
        kind, run_dir, resume=resume, depth_reference=depth_reference, depth_clip=depth_clip, floor_slope=floor_slope
    )
    if config is None:
        config = TrainConfig(epochs=recipe["epochs"], weight_decay=recipe["weight_decay"])
    depth_reference, floor_slope = recipe.get("depth_reference", "sensor"), recipe.get("floor_slope")
    if kind == "rule":
        if resume:
            raise FreespaceInputError(
                "nothing to resume: a rule is tuned in one go; use --overwrite to tune it again", run_dir
            )
        _tune_rule(data, run_dir, log, overwrite)
        return None
    x_train, y_train = split_tensors(kind, data.train)
    x_test, y_test = split_tensors(kind, data.test)
    side = None
    if kind == "cgmnet":
        hidden, count_transform, candidates, head = _cgmnet_input(  # before the planes
            data, run_dir, resume, hidden, count_transform, plane_candidates, head
        )
        if depth_reference == "fence_plane":
            if train_plane_candidates is None:  # the run's own when resuming, else the model's
                train_plane_candidates = (_saved_train_candidates(run_dir) if resume else None) or candidates
            side = _fence_planes(x_train, x_test, data.spec, floor_slope, log, candidates, train_plane_candidates)
        model = _new_cgmnet(
            data,
            x_train,
            None if side is None else side[0],
            recipe,
            config.seed,
            hidden,
            count_transform,
            candidates,
            head,
        )
    else:
        torch.manual_seed(config.seed)  # initial weights
        model = create_model("voxnet", grid_size=int(data.train.voxels.shape[1]))
    sources = data.card.get("sources")
    where = [s["path"] for s in sources] if sources else str(data.path)  # several sets (concat_barn_datasets)
    metadata = {"grid_spec": data.spec.to_dict(), "data": where, "data_card": data.card}
    if side is not None:
        metadata["train_plane_candidates"] = train_plane_candidates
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
        overwrite=overwrite,
    )

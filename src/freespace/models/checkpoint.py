"""Weights are data: checkpoints as safetensors + a JSON card, never pickles.

A checkpoint is two files in one folder:

* ``<name>.safetensors``: the state dict (parameters and buffers, the input normalisation included);
* ``<name>.json``: ``{"format": "freespace-checkpoint", "version": 1, "architecture": registry name, "task",
  "config": the model config as a dict (GridSpec as a dict), "classes": logit order, "metadata": {metrics,
  training info...}, "weights": "<name>.safetensors", "sha256": hex digest of that file, "freespace_version",
  "torch_version"}``.

Each file is written atomically (temporary name, then rename), the weights first. The JSON names the weights'
SHA-256, so a crash between the two renames, which leaves a new ``.safetensors`` beside the old ``.json``, is
detected on load instead of pairing a config with weights it does not describe.

The same layout (``save_tensors`` / ``load_tensors``) holds any dict of tensors with JSON metadata, e.g. an
optimizer's state for resumable training (``optimizer_state_to_tensors`` / ``load_optimizer_state``).

Metadata is JSON as Python writes it: NaN and infinities are allowed (written ``NaN``, ``Infinity``).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors_bytes
from safetensors.torch import save as save_safetensors_bytes
from torch import nn

import freespace
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.models.registry import MODELS, config_to_dict, create_model, entry_of

FORMAT = "freespace-checkpoint"
TENSORS_FORMAT = "freespace-tensors"
OPTIMIZER_FORMAT = "freespace-optimizer-state"
VERSION = 1
WEIGHTS_SUFFIX = ".safetensors"
PathLike = str | os.PathLike[str]


# --------------------------------------------------------------------------------------------------- file pairs


def _check_stem(name: str) -> None:
    if not isinstance(name, str) or not name or name.startswith(".") or "/" in name or os.sep in name:
        raise FreespaceInputError(f"a checkpoint name is a plain file stem such as 'model', got {name!r}")


def _dump_json(doc: dict[str, Any], what: str) -> str:
    try:
        return json.dumps(doc, indent=2, allow_nan=True) + "\n"
    except (TypeError, ValueError) as exc:
        raise FreespaceInputError(
            f"{what} must be JSON-serialisable (dicts, lists, str, numbers, bool, None): {exc}"
        ) from exc


def _plain_tensors(tensors: Mapping[str, Any], what: str) -> dict[str, torch.Tensor]:
    """CPU, contiguous, unshared copies-where-needed of ``tensors``, checked to be plain (not quantized) tensors."""
    if not isinstance(tensors, Mapping):
        raise FreespaceInputError(f"{what} must be a dict of name -> tensor, got {type(tensors).__name__}")
    out: dict[str, torch.Tensor] = {}
    seen: set[int] = set()
    for key, t in tensors.items():
        if not isinstance(key, str) or not key:
            raise FreespaceInputError(f"{what}: tensor names must be non-empty strings, got {key!r}")
        if not isinstance(t, torch.Tensor) or t.is_quantized or t.is_sparse:
            kind = "a quantized tensor" if isinstance(t, torch.Tensor) else type(t).__name__
            raise FreespaceInputError(
                f"{what}: {key!r} is {kind}; only plain dense tensors are saved (save the float model, quantize "
                "after loading)"
            )
        t = t.detach().to("cpu").contiguous()
        ptr = t.untyped_storage().data_ptr()
        if ptr in seen and t.numel():  # safetensors refuses tensors sharing memory
            t = t.clone()
        seen.add(t.untyped_storage().data_ptr())
        out[key] = t
    return out


def _all_finite(t: torch.Tensor) -> bool:
    """No NaN or infinity in ``t`` (non-float tensors always pass); aminmax propagates NaN and is 10x faster than
    ``isfinite(t).all()`` on FC 1024's 34 M weights."""
    if not t.is_floating_point() or t.numel() == 0:
        return True
    lo, hi = torch.aminmax(t.float() if t.dtype in (torch.float16, torch.bfloat16) else t)
    return bool(torch.isfinite(lo) & torch.isfinite(hi))


def _write_pair(weights_path: Path, tensors: dict[str, torch.Tensor], doc: dict[str, Any], what: str) -> Path:
    """Write ``tensors`` to ``weights_path`` then ``doc`` (+ weights name and SHA-256) beside it, each atomically."""
    _dump_json(doc, what)  # refuse bad metadata before anything is written
    json_path = weights_path.with_suffix(".json")
    try:
        # Serialised in memory so that the bytes hashed are the bytes written (and the file gets atomic_write's
        # permissions; safetensors' own writer makes a 0600 file).
        data = save_safetensors_bytes(tensors, metadata={"format": str(doc["format"])})
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise FreespaceInputError(f"cannot serialise the tensors: {exc}", weights_path) from exc
    digest = hashlib.sha256(data).hexdigest()
    with atomic_write(weights_path) as tmp:
        tmp.write_bytes(data)
    del data
    text = _dump_json({**doc, "weights": weights_path.name, "sha256": digest}, what)
    with atomic_write(json_path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return json_path


def _pair_paths(path: PathLike, name: str) -> tuple[Path, Path]:
    """(json, safetensors) of a directory (``<name>.json`` inside), a ``.json`` or a ``.safetensors`` path."""
    p = Path(path)
    if p.is_dir():
        _check_stem(name)
        p = p / f"{name}.json"
    elif p.suffix == WEIGHTS_SUFFIX:
        p = p.with_suffix(".json")
    elif p.suffix != ".json":
        if not p.exists():
            raise FreespaceInputError(
                f"checkpoint not found (expected a folder, a .json or a {WEIGHTS_SUFFIX} file)", p
            )
        raise FreespaceInputError(f"expected a folder, a .json or a {WEIGHTS_SUFFIX} file, got {p.name!r}", p)
    return p, p.with_suffix(WEIGHTS_SUFFIX)


def _read_pair(path: PathLike, name: str, fmt: str) -> tuple[dict, dict, Path, Path]:
    """Read and verify a JSON card and its weights: (doc, CPU tensors, json_path, weights_path)."""
    json_path, _ = _pair_paths(path, name)
    if not json_path.is_file():
        raise FreespaceInputError("file not found (a checkpoint is <name>.json + <name>.safetensors)", json_path)
    try:
        doc = json.loads(json_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FreespaceInputError(f"not valid JSON: {exc}", json_path) from exc
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FreespaceInputError(f"expected a JSON object with format {fmt!r}, got {got!r}", json_path)
    if doc.get("version") != VERSION:
        raise FreespaceInputError(f"unsupported {fmt} version {doc.get('version')!r}; this reads {VERSION}", json_path)
    weights = doc.get("weights")
    if not isinstance(weights, str) or Path(weights).name != weights or not weights.endswith(WEIGHTS_SUFFIX):
        raise FreespaceInputError(f"'weights' must name a {WEIGHTS_SUFFIX} file beside it, got {weights!r}", json_path)
    weights_path = json_path.parent / weights
    if not weights_path.is_file():
        raise FreespaceInputError(f"weights file missing (named by {json_path.name})", weights_path)
    data = weights_path.read_bytes()  # hash and parse the same bytes: no window for a concurrent rewrite
    if hashlib.sha256(data).hexdigest() != doc.get("sha256"):
        raise FreespaceInputError(
            f"SHA-256 differs from the one in {json_path.name}: the weights were changed or the save was cut short",
            weights_path,
        )
    try:
        tensors = load_safetensors_bytes(data)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise FreespaceInputError(f"not a readable safetensors file: {exc}", weights_path) from exc
    return doc, tensors, json_path, weights_path


# --------------------------------------------------------------------------------------------------- checkpoints


def save_checkpoint(
    directory: PathLike, model: nn.Module, *, metadata: dict[str, Any] | None = None, name: str = "model"
) -> Path:
    """Save a registered model as ``directory/<name>.safetensors`` + ``directory/<name>.json``.

    Args:
        directory: folder of the checkpoint (created if missing).
        model: a float model built by ``create_model`` (or its class); its ``config`` is what the JSON records.
        metadata: JSON-serialisable provenance and results (metrics, data set, training config, history...).
        name: file stem of both files.

    Returns:
        The path of the JSON card (``load_checkpoint`` takes it, the folder or the ``.safetensors``).

    Raises:
        FreespaceInputError: unregistered or quantized model, non-finite weights, metadata that is not JSON.
    """
    _check_stem(name)
    entry = entry_of(model)
    if metadata is not None and not isinstance(metadata, dict):
        raise FreespaceInputError(f"metadata must be a dict, got {type(metadata).__name__}")
    tensors = _plain_tensors(model.state_dict(), f"{entry.name} state dict")
    for key, t in tensors.items():
        if not _all_finite(t):
            raise FreespaceInputError(f"{entry.name} weight {key!r} holds NaN or infinity; refusing to save it")
    config = model.config
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": entry.name,
        "task": entry.task,
        "config": config_to_dict(config),
        "classes": list(getattr(config, "classes", ())),
        "metadata": metadata or {},
        "freespace_version": freespace.__version__,
        "torch_version": torch.__version__,
    }
    return _write_pair(Path(directory) / f"{name}{WEIGHTS_SUFFIX}", tensors, doc, "checkpoint metadata")


def load_checkpoint(
    path: PathLike, *, name: str = "model", device: str | torch.device = "cpu"
) -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild a model from its JSON card through the factory and load its weights (safetensors only).

    Args:
        path: the checkpoint folder (then ``<name>.json`` in it), its ``.json`` or its ``.safetensors``.
        name: file stem used when ``path`` is a folder.
        device: where the model's tensors go.

    Returns:
        (model in eval mode, the JSON card as a dict: "architecture", "task", "config", "classes", "metadata"...).

    Raises:
        FreespaceInputError, naming the file: missing files, bad JSON, wrong format or version, unknown
        architecture, invalid config, checksum mismatch, unreadable safetensors, missing or unexpected tensors,
        wrong shape or dtype, non-finite values, normalisation buffers that differ from the config.
    """
    doc, tensors, json_path, weights_path = _read_pair(path, name, FORMAT)
    arch = doc.get("architecture")
    if not isinstance(arch, str) or arch not in MODELS:
        raise FreespaceInputError(f"unknown architecture {arch!r}; known: {sorted(MODELS)}", json_path)
    entry = MODELS[arch]
    if doc.get("task", entry.task) != entry.task:
        raise FreespaceInputError(f"task {doc.get('task')!r} does not match {arch!r}'s task {entry.task!r}", json_path)
    config = doc.get("config")
    if not isinstance(config, dict):
        raise FreespaceInputError(f"'config' must be a JSON object, got {type(config).__name__}", json_path)
    try:
        model = create_model(arch, **config)
    except FreespaceInputError as exc:
        raise FreespaceInputError(exc.reason, json_path) from exc
    classes = list(getattr(model.config, "classes", ()))
    if "classes" in doc and doc["classes"] != classes:
        raise FreespaceInputError(f"'classes' {doc['classes']!r} differ from the config's {classes!r}", json_path)

    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise FreespaceInputError(
            f"tensors do not match {arch!r} with this config: missing {missing[:8]}, unexpected {unexpected[:8]}",
            weights_path,
        )
    for key, want in expected.items():
        got = tensors[key]
        if got.shape != want.shape:
            raise FreespaceInputError(
                f"{key!r} has shape {tuple(got.shape)}, the config needs {tuple(want.shape)}", weights_path
            )
        if got.dtype != want.dtype:
            raise FreespaceInputError(f"{key!r} is {got.dtype}, the model needs {want.dtype}", weights_path)
        if not _all_finite(got):
            raise FreespaceInputError(f"{key!r} holds NaN or infinity", weights_path)
    try:
        model.load_state_dict(tensors, strict=True)
    except FreespaceInputError as exc:  # e.g. normalisation buffers that disagree with the config in the JSON
        raise FreespaceInputError(exc.reason, weights_path) from exc
    model.to(device)
    model.eval()
    return model, doc


# --------------------------------------------------------------------------------------------------- tensor dicts


def load_task_checkpoint(
    path: PathLike, task: str, *, device: str | torch.device = "cpu"
) -> tuple[nn.Module, dict[str, Any], Path]:
    """:func:`load_checkpoint` of a run folder, its ``model.json`` or ``model.safetensors``, for a model of ``task``.

    Returns:
        (model, its JSON card, the card's path: what errors about the checkpoint name).

    Raises:
        FreespaceInputError: the path is missing, the checkpoint is malformed, or its model is for another task.
    """
    p = Path(path)
    if not p.exists():
        raise FreespaceInputError("checkpoint not found (a run folder, or its model.json / model.safetensors)", p)
    model, info = load_checkpoint(p, device=device)
    json_path = p / "model.json" if p.is_dir() else p.with_suffix(".json")
    if info.get("task") != task:
        raise FreespaceInputError(
            f"expected a {task} checkpoint, got a {info.get('architecture')!r} for task {info.get('task')!r}",
            json_path,
        )
    return model, info, json_path


def save_tensors(path: PathLike, tensors: Mapping[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    """Save a flat dict of tensors as ``path`` (``.safetensors``) with ``meta`` in the JSON beside it.

    Args:
        path: the ``.safetensors`` file; the JSON card goes to the same stem with ``.json``.
        tensors: name -> dense tensor (any dtype and device; saved from the CPU).
        meta: JSON-serialisable metadata (e.g. ``{"optimizer": meta from optimizer_state_to_tensors, "epoch": 3}``).

    Returns:
        The path of the JSON card.
    """
    p = Path(path)
    if p.suffix != WEIGHTS_SUFFIX:
        raise FreespaceInputError(f"tensors are saved to a {WEIGHTS_SUFFIX} file, got {p.name!r}", p)
    _check_stem(p.stem)
    if not isinstance(meta, dict):
        raise FreespaceInputError(f"meta must be a dict, got {type(meta).__name__}")
    doc = {"format": TENSORS_FORMAT, "version": VERSION, "meta": meta}
    return _write_pair(p, _plain_tensors(tensors, "tensors"), doc, "tensor metadata")


def load_tensors(path: PathLike, *, device: str | torch.device = "cpu") -> tuple[dict[str, torch.Tensor], dict]:
    """Load what ``save_tensors`` wrote: (tensors, meta); ``path`` is the ``.safetensors`` or its ``.json``.

    Raises:
        FreespaceInputError, naming the file: missing files, bad JSON, wrong format, checksum mismatch, bad file.
    """
    p = Path(path)
    if p.is_dir():
        raise FreespaceInputError(f"expected a {WEIGHTS_SUFFIX} or .json file, got a folder", p)
    doc, tensors, json_path, _ = _read_pair(p, "", TENSORS_FORMAT)
    meta = doc.get("meta")
    if not isinstance(meta, dict):
        raise FreespaceInputError(f"'meta' must be a JSON object, got {type(meta).__name__}", json_path)
    if torch.device(device).type != "cpu":
        tensors = {k: v.to(device) for k, v in tensors.items()}
    return tensors, meta


# --------------------------------------------------------------------------------------------------- optimizers
#
# An optimizer's state_dict nests dicts with int keys, tuples (Adam's betas), lists, scalars and tensors. It is
# encoded as JSON with tagged nodes, so that decoding gives back the same types: {"__dict__": [[key, value], ...]}
# (keys keep their type and order), {"__tuple__": [...]}, {"__tensor__": name in the tensor dict}. Plain JSON
# values (str, int, float, bool, None, lists) stand for themselves; Python's float repr round-trips exactly.


def _encode(obj: Any, path: str, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(obj, torch.Tensor):
        key = path or "tensor"
        while key in tensors:
            key += "_"
        tensors[key] = obj
        return {"__tensor__": key}
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    if isinstance(obj, dict):
        items = []
        for k, v in obj.items():
            if not (k is None or isinstance(k, bool | int | float | str)):
                raise FreespaceInputError(f"optimizer state key {k!r} at {path!r} is not a JSON scalar")
            items.append([k, _encode(v, f"{path}.{k}" if path else str(k), tensors)])
        return {"__dict__": items}
    if isinstance(obj, tuple | list):
        enc = [_encode(v, f"{path}.{i}", tensors) for i, v in enumerate(obj)]
        return {"__tuple__": enc} if isinstance(obj, tuple) else enc
    raise FreespaceInputError(f"optimizer state holds a {type(obj).__name__} at {path!r}, which cannot be saved")


def _decode(obj: Any, tensors: Mapping[str, torch.Tensor], used: set[str]) -> Any:
    if isinstance(obj, list):
        return [_decode(v, tensors, used) for v in obj]
    if not isinstance(obj, dict):
        return obj
    if set(obj) == {"__tensor__"}:
        key = obj["__tensor__"]
        if key not in tensors:
            raise FreespaceInputError(f"optimizer state names tensor {key!r}, which is not in the tensor file")
        used.add(key)
        return tensors[key]
    if set(obj) == {"__tuple__"} and isinstance(obj["__tuple__"], list):
        return tuple(_decode(v, tensors, used) for v in obj["__tuple__"])
    if set(obj) == {"__dict__"} and isinstance(obj["__dict__"], list):
        out = {}
        for item in obj["__dict__"]:
            if not (isinstance(item, list) and len(item) == 2):
                raise FreespaceInputError(f"malformed optimizer state entry {item!r}")
            out[item[0]] = _decode(item[1], tensors, used)
        return out
    raise FreespaceInputError(f"malformed optimizer state node with keys {sorted(obj)}")


def optimizer_state_to_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimizer's ``state_dict()`` as (flat tensor dict for ``save_tensors``, JSON-ready meta).

    Tensor names follow the state dict's path, e.g. ``state.0.exp_avg``; the meta records the optimizer's class
    and the rest of the structure (param groups, hyper-parameters).
    """
    if not isinstance(optimizer, torch.optim.Optimizer):
        raise FreespaceInputError(f"expected a torch.optim.Optimizer, got {type(optimizer).__name__}")
    tensors: dict[str, torch.Tensor] = {}
    encoded = _encode(optimizer.state_dict(), "", tensors)
    meta = {
        "format": OPTIMIZER_FORMAT,
        "version": VERSION,
        "optimizer": type(optimizer).__qualname__,
        "state_dict": encoded,
    }
    return tensors, meta


def load_optimizer_state(
    optimizer: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: dict[str, Any]
) -> None:
    """Restore ``optimizer`` (same class, same parameter groups) from ``optimizer_state_to_tensors``'s output.

    Raises:
        FreespaceInputError: meta of another format or optimizer class, missing or extra tensors, or a state that
            does not fit the optimizer's parameters.
    """
    if not isinstance(meta, dict) or meta.get("format") != OPTIMIZER_FORMAT or meta.get("version") != VERSION:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise FreespaceInputError(f"expected optimizer meta of format {OPTIMIZER_FORMAT!r} v{VERSION}, got {got!r}")
    if meta.get("optimizer") != type(optimizer).__qualname__:
        raise FreespaceInputError(
            f"the saved state is of a {meta.get('optimizer')}, the optimizer is a {type(optimizer).__qualname__}"
        )
    used: set[str] = set()
    state = _decode(meta.get("state_dict"), tensors, used)
    extra = sorted(set(tensors) - used)
    if extra:
        raise FreespaceInputError(f"tensors {extra[:8]} are not part of the saved optimizer state")
    if not isinstance(state, dict) or set(state) != {"state", "param_groups"}:
        raise FreespaceInputError("the saved optimizer state is not a state dict (state, param_groups)")
    try:
        optimizer.load_state_dict(state)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise FreespaceInputError(f"the saved optimizer state does not fit this optimizer: {exc}") from exc

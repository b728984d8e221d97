"""Weights are data: checkpoints as safetensors + a JSON card, never pickles, and checked before they are believed.

A checkpoint is two files in one folder:

* ``<name>.safetensors``: the state dict (parameters and buffers, the input normalisation included); its header's
  metadata entry ``freespace`` holds ``{"card_sha256": the SHA-256 of the card's content (:func:`card_digest`),
  "format"}``;
* ``<name>.json``: ``{"format": "freespace-checkpoint", "version": 2, "architecture": registry name, "task",
  "config": the model config as a dict (GridSpec as a dict), "classes": logit order, "metadata": {metrics,
  training info...}, "weights": "<name>.safetensors", "sha256": hex digest of that file, "freespace_version",
  "torch_version"}``.

Each file is written atomically (temporary name, then rename), the weights first. The JSON names the weights'
SHA-256 and the weights name the JSON's, so a crash between the two renames (a new ``.safetensors`` beside the
old ``.json``) and an edit of either file are detected on load instead of pairing a config with weights it does
not describe. Version 1 files (the same, without ``card_sha256``) are still read, with every other check.

Loading believes nothing before it is checked, and allocates nothing before the sizes are known:

1. the card: at most :data:`~freespace.io.jsonfile.MAX_SETTINGS_BYTES`, nested at most
   :data:`~freespace.core.validate.MAX_NESTING` deep, known keys of the right types, no NaN or infinity outside
   its ``metadata``;
2. the config: its fields' types and ranges (the config dataclass), then the model's size from a build on the
   meta device (:func:`freespace.models.registry.state_shapes`; :data:`~freespace.models._checks.MAX_PARAMETERS`);
   the metadata inference reads (``input_size``: at most MAX_IMAGE_SIDE pixels a side);
3. the weights' header (8 bytes of length, at most :data:`MAX_HEADER_BYTES` of JSON): every tensor's dtype,
   shape and byte range, compared with the config's before the tensors are read;
4. the weights' SHA-256 against the card, the card's against the weights' header, the tensors' values (finite);
5. only then the model is built and the tensors loaded into it.

The same layout (``save_tensors`` / ``load_tensors``) holds any dict of tensors with JSON metadata, e.g. an
optimizer's state for resumable training (``optimizer_state_to_tensors`` / ``load_optimizer_state``).

Metadata is JSON as Python writes it: NaN and infinities are allowed there (written ``NaN``, ``Infinity``), and
only there.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors_bytes
from safetensors.torch import save as save_safetensors_bytes
from torch import nn

import freespace
from freespace.core import validate
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import refuse_unfinished
from freespace.io.jsonfile import parse_settings, read_settings
from freespace.models.registry import MODELS, build_config, config_to_dict, entry_of, state_shapes

FORMAT = "freespace-checkpoint"
TENSORS_FORMAT = "freespace-tensors"
OPTIMIZER_FORMAT = "freespace-optimizer-state"
#: The version written; :data:`READ_VERSIONS` are read (1: no digest of the card in the weights).
VERSION = 2
READ_VERSIONS: tuple[int, ...] = (1, 2)
WEIGHTS_SUFFIX = ".safetensors"
#: The weights' header metadata entry that holds {"format", "card_sha256"} (as JSON).
HEADER_KEY = "freespace"
#: Largest safetensors header read (a few hundred bytes per tensor; a DeepLabV3+ has about 400 tensors).
MAX_HEADER_BYTES = 16 << 20
PathLike = str | os.PathLike[str]

#: The keys of a card and the JSON types of their values; ``None`` marks those that every card must have.
_CARD_KEYS: dict[str, dict[str, tuple[type, ...]]] = {
    FORMAT: {
        "format": (str,),
        "version": (int,),
        "architecture": (str,),
        "task": (str,),
        "config": (dict,),
        "classes": (list,),
        "metadata": (dict,),
        "weights": (str,),
        "sha256": (str,),
        "freespace_version": (str,),
        "torch_version": (str,),
    },
    TENSORS_FORMAT: {"format": (str,), "version": (int,), "meta": (dict,), "weights": (str,), "sha256": (str,)},
}
_REQUIRED: dict[str, tuple[str, ...]] = {
    FORMAT: ("architecture", "config", "weights", "sha256"),
    TENSORS_FORMAT: ("meta", "weights", "sha256"),
}
#: Where a card may hold NaN and infinities (metrics that were undefined), per format.
_LENIENT: dict[str, tuple[str, ...]] = {FORMAT: ("metadata",), TENSORS_FORMAT: ("meta",)}
#: safetensors dtype names -> torch dtypes (those this torch has).
_DTYPES: dict[str, torch.dtype] = {
    name: getattr(torch, attr)
    for name, attr in {
        "F64": "float64",
        "F32": "float32",
        "F16": "float16",
        "BF16": "bfloat16",
        "I64": "int64",
        "I32": "int32",
        "I16": "int16",
        "I8": "int8",
        "U64": "uint64",
        "U32": "uint32",
        "U16": "uint16",
        "U8": "uint8",
        "BOOL": "bool",
        "F8_E4M3": "float8_e4m3fn",
        "F8_E5M2": "float8_e5m2",
    }.items()
    if hasattr(torch, attr)
}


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


def card_digest(doc: Mapping[str, Any]) -> str:
    """SHA-256 of a card's content as parsed from its file: every key but "weights" and "sha256", written
    canonically (sorted keys, no spaces, ASCII), so that the weights' header can name it and any edit of the card
    changes it."""
    body = {k: v for k, v in doc.items() if k not in ("weights", "sha256")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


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
    """Write ``tensors`` (with the card's digest) to ``weights_path``, then ``doc`` (+ weights name and SHA-256)
    beside it, each atomically."""
    text = _dump_json(doc, what)  # refuse bad metadata before anything is written
    json_path = weights_path.with_suffix(".json")
    try:
        # Serialised in memory so that the bytes hashed are the bytes written (and the file gets atomic_write's
        # permissions; safetensors' own writer makes a 0600 file). The digest is of the card as it will be read.
        # One metadata entry: safetensors writes several in no fixed order, and the same model must give the same
        # bytes.
        info = {"format": str(doc["format"]), "card_sha256": card_digest(json.loads(text))}
        data = save_safetensors_bytes(tensors, metadata={HEADER_KEY: json.dumps(info, sort_keys=True)})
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


def read_card(path: PathLike, fmt: str = FORMAT) -> dict[str, Any]:
    """A checkpoint's (or tensor file's) JSON card, checked against its schema; nothing else is read.

    Raises:
        FreespaceInputError: naming the card: missing, too large, not JSON, nested too deep, NaN or infinity
            outside its metadata, another format, an unsupported version, unknown keys, a value of the wrong type.
    """
    p = Path(path)
    if not p.is_file():
        raise FreespaceInputError("file not found (a checkpoint is <name>.json + <name>.safetensors)", p)
    doc = read_settings(p, "checkpoint card", allow_nonfinite=_LENIENT[fmt])
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FreespaceInputError(f"expected a JSON object with format {fmt!r}, got {validate.show(got)}", p)
    if isinstance(doc.get("version"), bool) or doc.get("version") not in READ_VERSIONS:
        raise FreespaceInputError(
            f"unsupported {fmt} version {validate.show(doc.get('version'))}; this reads {list(READ_VERSIONS)}", p
        )
    types = _CARD_KEYS[fmt]
    unknown = sorted(set(doc) - set(types))
    if unknown:
        raise FreespaceInputError(f"unknown key(s) {validate.show(unknown)}; a {fmt} card has {sorted(types)}", p)
    for key in _REQUIRED[fmt]:
        if key not in doc:
            raise FreespaceInputError(f"the card lacks {key!r}", p)
    for key, value in doc.items():
        if not isinstance(value, types[key]):
            if key == "weights":  # the message the file-name check gives
                raise FreespaceInputError(
                    f"'weights' must name a {WEIGHTS_SUFFIX} file beside it, got {validate.show(value)}", p
                )
            if key == "architecture":
                raise FreespaceInputError(f"unknown architecture {validate.show(value)}; known: {sorted(MODELS)}", p)
            kind = {dict: "object", str: "string", list: "array", int: "integer"}[types[key][0]]
            raise FreespaceInputError(
                f"{key!r} must be a JSON {kind}, got {type(value).__name__} {validate.show(value)}", p
            )
    weights = doc["weights"]
    if Path(weights).name != weights or not weights.endswith(WEIGHTS_SUFFIX) or weights.startswith("."):
        raise FreespaceInputError(f"'weights' must name a {WEIGHTS_SUFFIX} file beside it, got {weights!r}", p)
    sha = doc["sha256"]
    if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
        raise FreespaceInputError(f"'sha256' must be 64 lower-case hex digits, got {validate.show(sha)}", p)
    return doc


@dataclass(frozen=True)
class WeightsHeader:
    """What a ``.safetensors`` file's header says, read without its tensors.

    Attributes:
        tensors: name -> (safetensors dtype name, shape).
        metadata: the header's ``__metadata__`` (str -> str).
        size: bytes the file must have: 8 + header + tensor data.
    """

    tensors: dict[str, tuple[str, tuple[int, ...]]]
    metadata: dict[str, str]
    size: int


def read_weights_header(path: PathLike) -> WeightsHeader:
    """The header of a ``.safetensors`` file (8 bytes of little-endian length, then that much JSON), checked: known
    dtypes, shapes of non-negative integers, byte ranges that tile the data exactly and match the shapes.

    Raises:
        FreespaceInputError: naming the file: shorter than its header, a header longer than
            :data:`MAX_HEADER_BYTES` or than the file, not JSON, or inconsistent.
    """
    p = Path(path)
    try:
        file_size = p.stat().st_size
        with p.open("rb") as f:
            head = f.read(8)
            length = int.from_bytes(head, "little") if len(head) == 8 else -1
            if length < 2 or length > MAX_HEADER_BYTES or 8 + length > file_size:
                raise FreespaceInputError(
                    f"not a readable safetensors file: header length {length} in a file of {file_size} bytes "
                    f"(at most MAX_HEADER_BYTES = {MAX_HEADER_BYTES})",
                    p,
                )
            raw = f.read(length)
    except OSError as exc:
        raise FreespaceInputError(f"cannot read the weights ({exc.strerror or exc})", p) from None
    try:
        header = parse_settings(raw, p, what="safetensors header")
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"not a readable safetensors file: {exc.reason}", p) from None

    def bad(why: str) -> FreespaceInputError:
        return FreespaceInputError(f"not a readable safetensors file: {why}", p)

    if not isinstance(header, dict):
        raise bad("the header is not a JSON object")
    metadata = header.pop("__metadata__", {})
    if not isinstance(metadata, dict) or not all(isinstance(v, str) for v in metadata.values()):
        raise bad("__metadata__ must map names to strings")
    tensors: dict[str, tuple[str, tuple[int, ...]]] = {}
    ranges: list[tuple[int, int, str]] = []
    for name, entry in header.items():
        if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
            raise bad(f"tensor {validate.show(name)} must have dtype, shape and data_offsets")
        dtype, shape, offsets = entry["dtype"], entry["shape"], entry["data_offsets"]
        if not isinstance(dtype, str) or dtype not in _DTYPES:
            raise bad(f"tensor {validate.show(name)} has dtype {validate.show(dtype)}; known: {sorted(_DTYPES)}")
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
        ):
            raise bad(f"tensor {validate.show(name)} has shape {validate.show(shape)}")
        if (
            not isinstance(offsets, list)
            or len(offsets) != 2
            or not all(isinstance(n, int) and not isinstance(n, bool) for n in offsets)
            or not 0 <= offsets[0] <= offsets[1]
        ):
            raise bad(f"tensor {validate.show(name)} has data_offsets {validate.show(offsets)}")
        nbytes = math.prod(shape) * _DTYPES[dtype].itemsize
        if offsets[1] - offsets[0] != nbytes:
            raise bad(f"tensor {validate.show(name)} of shape {shape} {dtype} needs {nbytes} bytes, got {offsets}")
        tensors[name] = (dtype, tuple(shape))
        ranges.append((offsets[0], offsets[1], name))
    end = 0
    for begin, stop, name in sorted(ranges):
        if begin != end:
            raise bad(f"tensor {validate.show(name)}'s data starts at byte {begin}, expected {end}")
        end = stop
    if 8 + length + end != file_size:
        raise bad(f"the header describes {8 + length + end} bytes, the file has {file_size}")
    return WeightsHeader(tensors, metadata, file_size)


def _check_card_digest(doc: dict[str, Any], header: WeightsHeader, json_path: Path, weights_path: Path) -> None:
    """Version 2: the weights' header must name the card's digest (version 1 files carry none)."""
    if doc["version"] < 2:
        return
    try:
        info = json.loads(header.metadata.get(HEADER_KEY, "{}"))
    except (json.JSONDecodeError, RecursionError):
        info = None
    named = info.get("card_sha256") if isinstance(info, dict) else None
    if not isinstance(named, str):
        raise FreespaceInputError(
            f"the weights carry no card_sha256 of {json_path.name} (a version 2 checkpoint has it)", weights_path
        )
    if named != card_digest(doc):
        raise FreespaceInputError(
            f"the content differs from the one {weights_path.name} was saved with (card_sha256): the card was "
            "edited, or belongs to other weights",
            json_path,
        )


def _read_tensors(
    doc: dict[str, Any], weights_path: Path, header: WeightsHeader | None = None
) -> dict[str, torch.Tensor]:
    """The tensors of ``weights_path``, after its SHA-256 matches the card's (and its size the header's)."""
    data = weights_path.read_bytes()  # hash and parse the same bytes: no window for a concurrent rewrite
    if (header is not None and len(data) != header.size) or hashlib.sha256(data).hexdigest() != doc["sha256"]:
        raise FreespaceInputError(
            "SHA-256 differs from the one in the card: the weights were changed or the save was cut short",
            weights_path,
        )
    try:
        return load_safetensors_bytes(data)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise FreespaceInputError(f"not a readable safetensors file: {exc}", weights_path) from exc


def _open_pair(path: PathLike, name: str, fmt: str) -> tuple[dict[str, Any], Path, Path]:
    """(checked card, json_path, weights_path) of a pair; the weights file must exist."""
    json_path, _ = _pair_paths(path, name)
    doc = read_card(json_path, fmt)
    weights_path = json_path.parent / doc["weights"]
    if not weights_path.is_file():
        raise FreespaceInputError(f"weights file missing (named by {json_path.name})", weights_path)
    return doc, json_path, weights_path


def _read_pair(path: PathLike, name: str, fmt: str) -> tuple[dict, dict, Path, Path]:
    """Read and verify a card and its weights (no model to compare them with): (doc, CPU tensors, json_path,
    weights_path)."""
    doc, json_path, weights_path = _open_pair(path, name, fmt)
    tensors = _read_tensors(doc, weights_path)  # no model to size: its SHA-256 first
    _check_card_digest(doc, read_weights_header(weights_path), json_path, weights_path)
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


def _checked_config(
    doc: dict[str, Any], json_path: Path
) -> tuple[str, Any, dict[str, tuple[tuple[int, ...], torch.dtype]]]:
    """(architecture, config object, the state dict's shapes and dtypes) of a card, all checked; nothing allocated."""
    arch = doc["architecture"]
    if arch not in MODELS:
        raise FreespaceInputError(f"unknown architecture {validate.show(arch)}; known: {sorted(MODELS)}", json_path)
    entry = MODELS[arch]
    if doc.get("task", entry.task) != entry.task:
        raise FreespaceInputError(
            f"task {validate.show(doc.get('task'))} does not match {arch!r}'s task {entry.task!r}", json_path
        )
    try:
        config = build_config(arch, **doc["config"])
        shapes = state_shapes(arch, config)
    except FreespaceInputError as exc:
        raise FreespaceInputError(f"config: {exc.reason}", json_path) from None
    size = doc.get("metadata", {}).get("input_size")
    if size is not None:  # what inference resizes every image to
        try:
            validate.size("metadata", "input_size", size)
        except FreespaceInputError as exc:
            raise FreespaceInputError(exc.reason, json_path) from None
    classes = list(getattr(config, "classes", ()))
    if "classes" in doc and doc["classes"] != classes:
        raise FreespaceInputError(
            f"'classes' {validate.show(doc['classes'])} differ from the config's {classes!r}", json_path
        )
    return arch, config, shapes


def _compare_header(
    arch: str, shapes: dict[str, tuple[tuple[int, ...], torch.dtype]], header: WeightsHeader, weights_path: Path
) -> None:
    """The weights' header must hold exactly the config's tensors, each of its shape and dtype."""
    missing = sorted(set(shapes) - set(header.tensors))
    unexpected = sorted(set(header.tensors) - set(shapes))
    if missing or unexpected:
        raise FreespaceInputError(
            f"tensors do not match {arch!r} with this config: missing {missing[:8]}, unexpected "
            f"{[k[:80] for k in unexpected[:8]]}",
            weights_path,
        )
    for key, (want_shape, want_dtype) in shapes.items():
        dtype, shape = header.tensors[key]
        if shape != want_shape:
            raise FreespaceInputError(f"{key!r} has shape {shape}, the config needs {want_shape}", weights_path)
        if _DTYPES[dtype] != want_dtype:
            raise FreespaceInputError(f"{key!r} is {_DTYPES[dtype]}, the model needs {want_dtype}", weights_path)


def load_checkpoint(
    path: PathLike, *, name: str = "model", device: str | torch.device = "cpu", unfinished: bool = False
) -> tuple[nn.Module, dict[str, Any]]:
    """Check a checkpoint's card and weights against each other (module docstring), then rebuild the model through
    the factory and load its weights (safetensors only).

    Args:
        path: the checkpoint folder (then ``<name>.json`` in it), its ``.json`` or its ``.safetensors``.
        name: file stem used when ``path`` is a folder.
        device: where the model's tensors go.
        unfinished: also read the checkpoint of a training run short of its schedule's end (its folder holds the
            :data:`~freespace.core.outputs.UNFINISHED` marker): the run resuming itself. Else such a folder (and a
            temporary ``.<name>.partial-XXXX`` one) is refused, naming ``--resume``.

    Returns:
        (model in eval mode, the JSON card as a dict: "architecture", "task", "config", "classes", "metadata"...).

    Raises:
        FreespaceInputError, naming the file (and the field): missing files, bad JSON, wrong format or version,
        unknown keys or architecture, an invalid config or one over the size limits, a weights header that does
        not match the config (missing or unexpected tensors, wrong shape or dtype), checksum or card digest
        mismatch, unreadable safetensors, non-finite values, normalisation buffers that differ from the config;
        an unfinished run.
    """
    if not unfinished:
        refuse_unfinished(_pair_paths(path, name)[0].parent, "checkpoint")
    doc, json_path, weights_path = _open_pair(path, name, FORMAT)
    arch, config, shapes = _checked_config(doc, json_path)
    header = read_weights_header(weights_path)
    _compare_header(arch, shapes, header, weights_path)
    tensors = _read_tensors(doc, weights_path, header)
    _check_card_digest(doc, header, json_path, weights_path)
    for key, (want_shape, want_dtype) in shapes.items():
        got = tensors[key]
        if tuple(got.shape) != want_shape or got.dtype != want_dtype:  # the bytes read are the header's
            raise FreespaceInputError(f"{key!r} is not what the header says", weights_path)
        if not _all_finite(got):
            raise FreespaceInputError(f"{key!r} holds NaN or infinity", weights_path)
    model = MODELS[arch].model_cls(config)  # its size was checked by state_shapes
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

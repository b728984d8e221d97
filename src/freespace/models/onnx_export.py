"""Export a registered freespace model to ONNX, with its input contract in the file, checked by onnxruntime.

What the file holds::

    graph       input "input" (B, C, H, W) float32 (VoxNet: (B, 1, n, n, n)), output "logits"
                (segmentation: (B, classes, H, W); collision: (B, classes)); B is dynamic by default.
                A CGMNet measuring depth from the fence plane has a second input, "fence_plane_depth"
                (B, 1, H, W) float32: its plane is a Hough vote and a choice among candidates, which is no
                graph; the consumer fits it (freespace.models.cgmnet.fence_plane_depth) and feeds it
    opset       17 by default (the legacy TorchScript exporter, ``torch.onnx.export(..., dynamo=False)``)
    metadata    metadata_props, all strings (JSON where structured):
                freespace.format        "freespace-onnx", freespace.version "1"
                freespace.architecture  registry name ("deeplabv3plus", "cgmnet", "voxnet")
                freespace.task          "segmentation" | "collision" | "depth"
                freespace.classes       JSON list, the output channels' (logits') order
                freespace.input_kind    "rgb" (RGB in [0, 1]), "cgm_counts", "cgm_log_odds", "voxels"
                freespace.input_layout  "NCHW" (VoxNet: "NCDHW")
                freespace.input_shape   JSON list of the traced shape, batch first (-1 when dynamic)
                freespace.input_scale   "255" for images: feed pixel / 255; "1" for grids: raw values
                freespace.normalisation prose: what the model does to its input inside, and what not to do outside
                freespace.config        JSON of the model config
                freespace.grid          JSON GridSpec (CGMNet only: region, resolution, cell depth of its CGMs)
                freespace.side_inputs   JSON list of the inputs after "input" ([] for most models)
                freespace.torch_version, freespace.freespace_version
                ...                     plus the caller's ``metadata`` keys, verbatim

Normalisation stays inside the graph (the models' ``mean`` / ``std`` buffers, CGMNet's count transform), so an
ONNX consumer feeds what the torch model takes: RGB floats in [0, 1] for DeepLabV3+, raw CGMs for CGMNet.

The file is written atomically: exported to a temporary name beside the target, metadata added, checked with
``onnx.checker``, run through onnxruntime (``verify``), and only then renamed; a failure anywhere leaves nothing.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

import freespace
from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.models.registry import config_to_dict, entry_of

PathLike = str | os.PathLike[str]

ONNX_FORMAT = "freespace-onnx"
ONNX_VERSION = 1
#: Prefix of the metadata keys this module writes; the caller's own keys may not start with it.
META_PREFIX = "freespace."
INPUT_NAME = "input"
OUTPUT_NAME = "logits"
#: The second input of a fence-plane CGMNet: its fence plane's depth per cell, metres (B, 1, H, W).
SIDE_INPUT_NAME = "fence_plane_depth"
DEFAULT_OPSET = 17
#: Largest |onnxruntime - torch| accepted by ``verify`` (float32 convolutions reordered by onnxruntime).
DEFAULT_ATOL = 1e-4
#: Share of |torch| accepted on top of ``DEFAULT_ATOL`` (numpy.allclose's rule). Log-probabilities reach -20,
#: where float32 keeps about 2e-6 and a deep net's rounding adds up to 1.5e-4 (the real-road segmenter at
#: 288 x 512: up to 1.45e-4 at log-probabilities of -16 to -19, probabilities within 4e-6).
DEFAULT_RTOL = 1e-5


@dataclass(frozen=True)
class OnnxExport:
    """What :func:`export_onnx` wrote."""

    path: Path
    """The ONNX file."""
    architecture: str
    """Registry name of the model; the file's doc string names it too, with its task and input
    normalisation."""
    input_name: str
    """The graph's (first) input name: :data:`INPUT_NAME`."""
    output_name: str
    """The graph's output name: :data:`OUTPUT_NAME`, the logits."""
    input_shape: tuple[int, ...]
    """The traced input shape, batch first (the batch is dynamic when ``dynamic_batch``)."""
    output_shape: tuple[int, ...]
    """Torch's output shape for that input."""
    opset: int
    """ONNX opset version."""
    dynamic_batch: bool
    """Whether the batch dimension is symbolic."""
    side_inputs: tuple[str, ...] = ()
    """Names of the graph's inputs after ``input_name`` (a fence-plane CGMNet's ``fence_plane_depth``; empty for
    the other models)."""
    metadata: Mapping[str, str] = field(default_factory=dict)
    """Every metadata_props entry written (key -> string)."""
    max_abs_diff: float | None = None
    """Largest |onnxruntime - torch| over the verification batches; None when not verified."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "path": str(self.path),
            "architecture": self.architecture,
            "input_name": self.input_name,
            "output_name": self.output_name,
            "input_shape": list(self.input_shape),
            "output_shape": list(self.output_shape),
            "opset": self.opset,
            "dynamic_batch": self.dynamic_batch,
            "side_inputs": list(self.side_inputs),
            "max_abs_diff": self.max_abs_diff,
            "metadata": dict(self.metadata),
        }


def _onnx_modules() -> tuple[Any, Any]:
    try:
        import onnx
        import onnxruntime
    except ImportError as exc:
        raise FreespaceError(
            f"ONNX export needs the onnx and onnxruntime packages (pip install 'freespace[onnx]'): {exc}"
        ) from exc
    return onnx, onnxruntime


def _input_kind(model: nn.Module) -> tuple[str, str, float, str]:
    """(input kind, layout, scale a consumer divides raw values by, normalisation note) of a registered model."""
    config = model.config
    name = entry_of(model).name
    mean, std = getattr(config, "mean", None), getattr(config, "std", None)
    mean, std = (list(v) if isinstance(v, tuple) else v for v in (mean, std))
    if name == "deeplabv3plus":
        note = (
            f"feed RGB as float in [0, 1] (uint8 / 255), NCHW; the model subtracts mean {mean} and divides by std "
            f"{std} inside: apply no mean/std outside"
        )
        return "rgb", "NCHW", 255.0, note
    if name == "cgmnet":
        kind = "cgm_counts" if config.input_kind == "counts" else "cgm_log_odds"
        clip = "" if config.depth_clip is None else f", clamped to {list(config.depth_clip)} m"
        note = (
            f"feed raw CGMs (channel 0 {'hit counts' if kind == 'cgm_counts' else 'log-odds'}, channel 1 mean depth "
            f"in metres); inside: count transform {config.count_transform!r} on channel 0, depth reference "
            f"{config.depth_reference!r} on channel 1{clip}, then (x - {mean}) / {std}"
        )
        if config.depth_reference == "fence_plane":
            note += (
                f"; feed '{SIDE_INPUT_NAME}' (B, 1, H, W) too: the depth in metres of each map's fence plane at its "
                "cell centres (freespace.models.cgmnet.fence_plane_depth of the same CGMs"
                + ("" if config.floor_slope is None else f", floor_slope={config.floor_slope:g}")
                + f", candidates={config.plane_candidates}"
                + "), which the graph subtracts from channel 1 where a cell is seen"
            )
        return kind, "NCHW", 1.0, note
    if name == "voxnet":
        note = f"feed raw voxel grids (B, 1, n, n, n); inside: (x - {config.mean}) / {config.std}"
        return "voxels", "NCDHW", 1.0, note
    return "tensor", "NCHW", 1.0, "the model's own forward contract; see its config"


def _has_side_input(model: nn.Module) -> bool:
    """Whether the model takes a second input (a CGMNet measuring depth from the fence plane)."""
    return getattr(model.config, "depth_reference", None) == "fence_plane" and hasattr(model, "side_input")


class _WithSide(nn.Module):
    """``model(x, side)`` as a two-input module, so that tracing sees the side input as a graph input."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor, side: torch.Tensor) -> torch.Tensor:
        return self.model(x, side)


def _inputs(model: nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The graph's inputs for ``x``: ``(x,)``, or ``(x, side)`` with the side input computed as torch would."""
    if not _has_side_input(model):
        return (x,)
    with torch.no_grad():
        return (x, model.side_input(x))


def _check_shape(input_shape: object, model: nn.Module) -> tuple[int, ...]:
    if input_shape is None:
        fixed = getattr(model.config, "input_shape", None)
        if fixed is None:
            raise FreespaceInputError(
                f"{entry_of(model).name} has no fixed input size: give input_shape (B, C, H, W), e.g. (1, 3, 360, 640)"
            )
        return (1, *tuple(int(v) for v in fixed))
    if (
        not isinstance(input_shape, tuple | list)
        or len(input_shape) < 2
        or not all(isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 1 for v in input_shape)
    ):
        raise FreespaceInputError(f"input_shape must be integers >= 1, batch first (B, C, H, W), got {input_shape!r}")
    shape = tuple(int(v) for v in input_shape)
    fixed = getattr(model.config, "input_shape", None)
    if fixed is not None and tuple(fixed) != shape[1:]:
        raise FreespaceInputError(
            f"{entry_of(model).name} takes (B, {', '.join(map(str, fixed))}) by its config, got input_shape {shape}"
        )
    return shape


def example_input(model: nn.Module, shape: Sequence[int], seed: int = 0) -> torch.Tensor:
    """A plausible float32 input of ``shape`` for a registered model (used to trace and to verify).

    RGB images: uniform [0, 1]; CGMs of counts: hit counts 0..20 on about 30 % of the cells with mean depth
    0.2..2 m there; log-odds CGMs: N(0, 2) on channel 0, depth 0..2 m on channel 1; anything else: uniform [0, 1].
    """
    g = torch.Generator().manual_seed(seed)
    kind = _input_kind(model)[0]
    if kind == "cgm_counts":
        b, _, h, w = shape
        hit = torch.rand(b, h, w, generator=g) < 0.3
        counts = torch.randint(0, 21, (b, h, w), generator=g).float() * hit
        depth = (0.2 + 1.8 * torch.rand(b, h, w, generator=g)) * hit
        return torch.stack([counts, depth], dim=1)
    if kind == "cgm_log_odds":
        b, _, h, w = shape
        return torch.stack([2.0 * torch.randn(b, h, w, generator=g), 2.0 * torch.rand(b, h, w, generator=g)], dim=1)
    return torch.rand(*shape, generator=g)


def _prop_value(value: Any, key: str) -> str:
    if isinstance(value, str):
        return value
    try:
        return json.dumps(value, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise FreespaceInputError(f"metadata {key!r} must be a string or JSON-serialisable, got {value!r}") from exc


def _metadata(
    model: nn.Module, shape: tuple[int, ...], dynamic_batch: bool, extra: Mapping[str, Any] | None
) -> dict[str, str]:
    entry = entry_of(model)
    kind, layout, scale, note = _input_kind(model)
    config = model.config
    props = {
        "format": ONNX_FORMAT,
        "version": str(ONNX_VERSION),
        "architecture": entry.name,
        "task": entry.task,
        "classes": json.dumps(list(getattr(config, "classes", ()) or ())),
        "input_kind": kind,
        "input_layout": layout,
        "input_shape": json.dumps([-1 if dynamic_batch else shape[0], *shape[1:]]),
        "input_scale": f"{scale:g}",
        "normalisation": note,
        "config": json.dumps(config_to_dict(config), allow_nan=False),
        "torch_version": torch.__version__,
        "freespace_version": freespace.__version__,
    }
    grid = getattr(config, "grid", None)
    if grid is not None:
        props["grid"] = json.dumps(grid.to_dict())
    props["side_inputs"] = json.dumps([SIDE_INPUT_NAME] if _has_side_input(model) else [])
    out = {META_PREFIX + k: v for k, v in props.items()}
    if extra is not None:
        if not isinstance(extra, Mapping):
            raise FreespaceInputError(f"metadata must be a dict of key -> value, got {type(extra).__name__}")
        for key, value in extra.items():
            if not isinstance(key, str) or not key or key.startswith(META_PREFIX):
                raise FreespaceInputError(
                    f"metadata keys must be non-empty strings not starting with {META_PREFIX!r} (those are "
                    f"written by the exporter), got {key!r}"
                )
            out[key] = _prop_value(value, key)
    return out


def _check_target(path: PathLike) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".onnx":
        raise FreespaceInputError(f"the ONNX file name must end in .onnx, got {p.name!r}", p)
    if p.is_dir():
        raise FreespaceInputError("is a folder; give the .onnx file to write", p)
    if p.parent.exists() and not p.parent.is_dir():
        raise FreespaceInputError(f"{p.parent} is not a folder", p)
    return p


def _check_options(opset: object, atol: object, rtol: object) -> None:
    """``opset`` an integer in [11, 23], ``atol`` and ``rtol`` numbers >= 0; else FreespaceInputError."""
    if isinstance(opset, bool) or not isinstance(opset, int) or not 11 <= opset <= 23:
        raise FreespaceInputError(f"opset must be an integer in [11, 23], got {opset!r}")
    for name, value in (("atol", atol), ("rtol", rtol)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise FreespaceInputError(f"{name} must be a number >= 0, got {value!r}")


def tolerance_excess(got: np.ndarray, want: np.ndarray, rtol: float) -> tuple[float, float]:
    """(largest |got - want|, largest |got - want| - rtol * |want|) over two arrays of one shape; NaN -> inf.

    ``got`` agrees with ``want`` by numpy.allclose's rule when the second is at most ``atol``."""
    if not want.size:
        return 0.0, 0.0
    ref = want.astype(np.float64)
    diff = np.abs(got.astype(np.float64) - ref)
    worst, excess = float(diff.max()), float((diff - rtol * np.abs(ref)).max())
    return (worst, excess) if math.isfinite(worst) and math.isfinite(excess) else (math.inf, math.inf)


def _run_onnxruntime(ort: Any, path: Path, feed: Mapping[str, np.ndarray]) -> np.ndarray:
    options = ort.SessionOptions()
    options.intra_op_num_threads = max(1, torch.get_num_threads())
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return session.run(None, dict(feed))[0]


def export_onnx(
    model: nn.Module,
    path: PathLike,
    input_shape: Sequence[int] | None = None,
    *,
    opset: int = DEFAULT_OPSET,
    dynamic_batch: bool = True,
    metadata: Mapping[str, Any] | None = None,
    verify: bool = True,
    atol: float = DEFAULT_ATOL,
    rtol: float = DEFAULT_RTOL,
) -> OnnxExport:
    """Export a registered model to an ONNX file, atomically, with freespace metadata; optionally verified.

    Args:
        model: a float model built by ``create_model`` (or loaded by ``load_checkpoint``); exported in eval mode
            (its training flag is restored afterwards), on its own device.
        path: the ``.onnx`` file to write (folders are created).
        input_shape: the traced input shape, batch first: DeepLabV3+ (B, 3, H, W), CGMNet (B, 2, H, W) (H, W its
            grid's), VoxNet (B, 1, n, n, n). None: the model config's fixed shape with B = 1 (DeepLabV3+ has
            none: give it).
        opset: ONNX opset version (>= 11; 17 by default).
        dynamic_batch: make the batch dimension symbolic ("batch"); H and W stay as traced.
        metadata: extra metadata_props, key -> string (other values are stored as JSON); keys may not start
            with ``"freespace."``.
        verify: run the file with onnxruntime (CPU) on a seeded example input at batch B (and at B + 1 when the
            batch is dynamic) and compare with torch; refuse to write it when an output value differs by more
            than ``atol + rtol * |torch's value|``.
        atol: the accepted absolute difference of any output value.
        rtol: the accepted difference per unit of |torch's value|, on top of ``atol``.

    Returns:
        :class:`OnnxExport` (with ``max_abs_diff`` when verified).

    Raises:
        FreespaceInputError: an unregistered model, a bad ``input_shape``, ``path`` or ``metadata``, a model
            torch cannot export, or (``verify``) outputs that differ from torch's by more than that.
        FreespaceError: onnx or onnxruntime not installed.
    """
    onnx, ort = _onnx_modules()
    entry = entry_of(model)
    target = _check_target(path)
    _check_options(opset, atol, rtol)
    shape = _check_shape(input_shape, model)
    props = _metadata(model, shape, dynamic_batch, metadata)
    device = next((p.device for p in model.parameters()), torch.device("cpu"))
    x = example_input(model, shape).to(device)
    names = [INPUT_NAME, SIDE_INPUT_NAME] if _has_side_input(model) else [INPUT_NAME]
    dynamic_axes = {**{n: {0: "batch"} for n in names}, OUTPUT_NAME: {0: "batch"}} if dynamic_batch else None

    was_training = model.training
    model.eval()
    try:
        args = _inputs(model, x)
        with torch.no_grad():
            reference = model(*args)
        if not isinstance(reference, torch.Tensor):
            raise FreespaceInputError(f"{entry.name} returns a {type(reference).__name__}; one tensor is exported")
        with atomic_write(target) as tmp:
            module = model if len(args) == 1 else _WithSide(model).eval()  # eval: the exporter restores it
            _trace(module, args, tmp, names, dynamic_axes, opset, f"{entry.name} to ONNX opset {opset}", target)
            _stamp(onnx, tmp, props, entry, target)
            max_diff, excess = (
                _verify(model, ort, tmp, names, x, reference, dynamic_batch, target, rtol) if verify else (None, 0.0)
            )
            if not excess <= atol:
                raise FreespaceInputError(
                    f"onnxruntime's outputs differ from torch's by up to {max_diff:.3g} "
                    f"(> {atol:g} + {rtol:g} x |torch's value|); not written",
                    target,
                )
    finally:
        model.train(was_training)
    return OnnxExport(
        path=target,
        architecture=entry.name,
        input_name=INPUT_NAME,
        output_name=OUTPUT_NAME,
        input_shape=shape,
        output_shape=tuple(reference.shape),
        opset=opset,
        dynamic_batch=dynamic_batch,
        side_inputs=tuple(names[1:]),
        metadata=props,
        max_abs_diff=max_diff,
    )


def _trace(
    module: nn.Module,
    args: tuple[torch.Tensor, ...],
    tmp: Path,
    names: Sequence[str],
    dynamic_axes: Mapping[str, Mapping[int, str]] | None,
    opset: int,
    what: str,
    target: Path,
) -> None:
    """Trace ``module`` on ``args`` into the ONNX file ``tmp`` at ``opset``, with the torch exporter's deprecation
    and tracer warnings silenced.

    Raises:
        FreespaceInputError: naming ``target``: torch cannot export ``what`` (the model, the opset).
    """
    with warnings.catch_warnings():
        # The legacy exporter warns that it is deprecated, and tracing warns about Python-side shape checks
        # (constants in the trace, which is right for our fixed-size inputs).
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", UserWarning)
        try:
            torch.onnx.export(
                module,
                args,
                str(tmp),
                dynamo=False,
                opset_version=opset,
                input_names=list(names),
                output_names=[OUTPUT_NAME],
                dynamic_axes=dynamic_axes,
                do_constant_folding=True,
            )
        except FreespaceError:
            raise
        except Exception as exc:  # torch raises RuntimeError, torch.onnx.errors.*, TypeError, ...
            raise FreespaceInputError(f"torch cannot export {what}: {type(exc).__name__}: {exc}", target) from exc


def _stamp(onnx: Any, tmp: Path, props: Mapping[str, str], entry: Any, target: Path) -> None:
    """Rewrite the ONNX file ``tmp`` with the freespace metadata ``props``, producer and doc string, once the
    checker passes it.

    Raises:
        FreespaceInputError: naming ``target``: the graph is not valid ONNX.
    """
    proto = onnx.load(str(tmp))
    del proto.metadata_props[:]
    for key, value in props.items():
        entry_prop = proto.metadata_props.add()
        entry_prop.key, entry_prop.value = key, value
    proto.producer_name = "freespace"
    proto.producer_version = freespace.__version__
    proto.doc_string = f"freespace {entry.name} ({entry.task}); {props[META_PREFIX + 'normalisation']}"
    try:
        onnx.checker.check_model(proto)
    except onnx.checker.ValidationError as exc:
        raise FreespaceInputError(f"the exported graph is not valid ONNX: {exc}", target) from exc
    onnx.save(proto, str(tmp))


def _verify(
    model: nn.Module,
    ort: Any,
    path: Path,
    names: Sequence[str],
    x: torch.Tensor,
    reference: torch.Tensor,
    dynamic_batch: bool,
    target: Path,
    rtol: float,
) -> tuple[float, float]:
    """:func:`tolerance_excess` of onnxruntime against torch, worst of the traced batch and, with a dynamic batch,
    one more."""
    batches = [(_inputs(model, x), reference)]
    if dynamic_batch:
        x2 = example_input(model, (x.shape[0] + 1, *x.shape[1:]), seed=1).to(x.device)
        args = _inputs(model, x2)
        with torch.no_grad():
            batches.append((args, model(*args)))
    worst, excess = 0.0, 0.0
    for inp, ref in batches:
        feed = {n: t.detach().cpu().numpy().astype(np.float32) for n, t in zip(names, inp, strict=True)}
        try:
            got = _run_onnxruntime(ort, path, feed)
        except Exception as exc:  # onnxruntime's Fail, InvalidArgument, RuntimeException...
            raise FreespaceInputError(f"onnxruntime cannot run the exported model: {exc}", target) from exc
        want = ref.detach().float().cpu().numpy()
        if got.shape != want.shape:
            raise FreespaceInputError(f"onnxruntime gives shape {got.shape}, torch {want.shape}", target)
        diff, over = tolerance_excess(got, want, rtol)
        worst, excess = max(worst, diff), max(excess, over)
    return worst, excess


def read_onnx_metadata(path: PathLike) -> dict[str, str]:
    """The metadata_props of an ONNX file (key -> string); FreespaceInputError naming it when unreadable."""
    onnx, _ = _onnx_modules()
    p = Path(path)
    if not p.is_file():
        raise FreespaceInputError("ONNX model not found", p)
    try:
        proto = onnx.load(str(p), load_external_data=False)
    except Exception as exc:  # google.protobuf.message.DecodeError and friends
        raise FreespaceInputError(f"not an ONNX model ({type(exc).__name__}: {exc})", p) from exc
    return {prop.key: prop.value for prop in proto.metadata_props}


__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_OPSET",
    "INPUT_NAME",
    "META_PREFIX",
    "ONNX_FORMAT",
    "ONNX_VERSION",
    "OUTPUT_NAME",
    "SIDE_INPUT_NAME",
    "OnnxExport",
    "example_input",
    "export_onnx",
    "read_onnx_metadata",
]

"""Run any segmentation ONNX model with onnxruntime and read its output as a free-space class map.

One road image in, one class map out, at the image's size::

    image (H, W, 3) uint8 RGB
    resize to the model's input size (h, w)      bilinear (as :func:`~freespace.io.images.resize_image`)
    x = pixel / scale                            scale 255: [0, 1]; scale 1: raw 0..255
    x = (x - mean) / std                         per channel, only when mean / std are given (outside the model)
    (1, 3, h, w) NCHW or (1, h, w, 3) NHWC       float32 (float16 / float64 when the model's input is;
                                                 a uint8 input gets the raw pixels)
    output (1, C, h', w') / (1, h', w', C)       "logits" / "probabilities": argmax over C;
                                                 "binary": one channel, > 0.5 (after a sigmoid when logits);
                                                 "ids": integer class ids (1, h', w')
    scores resized to (H, W)                     bilinear, half-pixel centres (as torch's ``F.interpolate(...,
                                                 align_corners=False)``), before the argmax or the threshold: the
                                                 torch segmenter's way, so both backends draw the same boundaries
                                                 (:func:`resize_scores`); "ids" outputs: nearest
    channel -> our class                         ClassMapping: drivable / ego lane / other lanes / obstacle

The class map comes out in one of two forms, told by :attr:`OnnxSegmenter.ego_available`:

* with an ego-lane channel: our ``default`` scheme ids, 0 background, 1 ego lane, 2 other lanes (the other-lane
  channel and any drivable channel that is not the ego lane), 3 obstacle;
* without: ``binary`` ids, 0 not drivable (background and obstacles), 1 drivable.

Defaults come from the model when it was exported by freespace (:mod:`freespace.models.onnx_export`): its
metadata says the layout (NCHW), the scaling (pixel / 255), that normalisation is inside the graph (no mean/std
outside), and the class names, mapped by name (``ego_lane``, ``other_lanes``, ``obstacle``, ``drivable``).
For a foreign model: NCHW unless the static input shape has 3 channels last, pixel / 255, no mean/std, "binary"
for a one-channel output, else "logits", and channel 1 drivable when there are two channels; any other channel
count needs a mapping (``drivable_channels`` or ``ego_channel``). Every option can be given explicitly.

A one-channel "binary" output in ``binary_activation="auto"`` is taken as logits when any value lies outside
[0, 1] and as probabilities otherwise; a logit map that happens to lie within [0, 1] is then misread, so say
``"sigmoid"`` (logits) or ``"none"`` (probabilities) when you know which.
"""

from __future__ import annotations

import importlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from freespace.core.errors import FreespaceError, FreespaceInputError
from freespace.drive.labels import SCHEMES, LabelScheme
from freespace.io.images import check_image_size, check_rgb, resize_image, resize_labels

PathLike = str | os.PathLike[str]
Layout = Literal["nchw", "nhwc"]
OutputKind = Literal["logits", "probabilities", "binary", "ids"]
BinaryActivation = Literal["auto", "sigmoid", "none"]
LAYOUTS: tuple[str, ...] = ("nchw", "nhwc")
OUTPUT_KINDS: tuple[str, ...] = ("logits", "probabilities", "binary", "ids")
BINARY_ACTIVATIONS: tuple[str, ...] = ("auto", "sigmoid", "none")

#: Our ``default`` scheme ids the class map uses when the model has an ego-lane channel.
BACKGROUND, EGO_LANE, OTHER_LANES, OBSTACLE = 0, 1, 2, 3
#: Class names (freespace's schemes) -> role, for models exported by freespace.
_NAME_ROLES = {"ego_lane": "ego", "other_lanes": "other", "obstacle": "obstacle", "drivable": "drivable"}
_FLOAT_TYPES = {"tensor(float)": np.float32, "tensor(float16)": np.float16, "tensor(double)": np.float64}


def _axis_weights(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear interpolation along one axis with half-pixel centres, as torch's bilinear ``align_corners=False``:
    source ``(i + 0.5) * n_in / n_out - 0.5`` clamped at 0; returns (lower index, upper index, upper weight)."""
    # float32 throughout, as torch computes it on the CPU: the same weights to the last bit or two
    scale = np.float32(n_in) / np.float32(n_out)
    src = np.maximum((np.arange(n_out, dtype=np.float32) + np.float32(0.5)) * scale - np.float32(0.5), 0)
    lo = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    hi = np.minimum(lo + 1, n_in - 1)
    return lo, hi, (src - lo).astype(np.float32)


def resize_scores(scores: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(C, h, w) float scores (logits or probabilities) -> (C, H, W) float32, bilinear with half-pixel centres,
    no antialiasing: what :func:`torch.nn.functional.interpolate` with ``mode="bilinear", align_corners=False``
    gives, which the torch segmenter (:mod:`freespace.predict.segmentation`) applies to its logits.

    Args:
        scores: (C, h, w) floats.
        size: (H, W) pixels.
    """
    s = np.asarray(scores, dtype=np.float32)
    if s.ndim != 3:
        raise FreespaceInputError(f"scores must be (C, h, w), got shape {s.shape}")
    out_h, out_w = check_image_size(size, "size")
    _, in_h, in_w = s.shape
    if (in_h, in_w) == (out_h, out_w):
        return s
    lo, hi, t = _axis_weights(in_h, out_h)
    rows = s[:, lo, :] * (1.0 - t)[None, :, None] + s[:, hi, :] * t[None, :, None]  # (C, H, w)
    lo, hi, t = _axis_weights(in_w, out_w)
    return rows[:, :, lo] * (1.0 - t)[None, None, :] + rows[:, :, hi] * t[None, None, :]  # (C, H, W)


def _channel(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise FreespaceInputError(f"{what} must be a channel index >= 0, got {value!r}")
    return int(value)


def _channels(value: object, what: str) -> tuple[int, ...]:
    if value is None:
        return ()
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        value = (value,)
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise FreespaceInputError(f"{what} must be channel indices >= 0, got {value!r}")
    return tuple(sorted({_channel(v, what) for v in value}))


@dataclass(frozen=True)
class ClassMapping:
    """Which output channels (or class ids) of a model mean what, in our terms.

    Attributes:
        drivable: channels that are drivable road (with an ego channel: the drivable road outside the ego lane,
            i.e. other lanes).
        ego: the ego-lane channel, or None (then the class map is binary drivable / not).
        other: the other-lanes channel, or None.
        obstacle: channels that are obstacles (class 3 with an ego lane; not drivable in a binary map).

    Channels named nowhere are background. A channel may have only one role.
    """

    drivable: tuple[int, ...] = ()
    ego: int | None = None
    other: int | None = None
    obstacle: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        drivable = _channels(self.drivable, "drivable channels")
        obstacle = _channels(self.obstacle, "obstacle channels")
        ego = None if self.ego is None else _channel(self.ego, "the ego-lane channel")
        other = None if self.other is None else _channel(self.other, "the other-lanes channel")
        object.__setattr__(self, "drivable", drivable)
        object.__setattr__(self, "obstacle", obstacle)
        object.__setattr__(self, "ego", ego)
        object.__setattr__(self, "other", other)
        if ego is None and not drivable and other is None:
            raise FreespaceInputError("a class mapping needs drivable channels or an ego-lane channel")
        roles: dict[int, str] = {}
        named = [("drivable", c) for c in drivable] + [("obstacle", c) for c in obstacle]
        named += [(role, c) for role, c in (("ego lane", ego), ("other lanes", other)) if c is not None]
        for role, c in named:
            if c in roles:
                raise FreespaceInputError(f"channel {c} is both {roles[c]} and {role}; give each channel one role")
            roles[c] = role

    @property
    def ego_available(self) -> bool:
        """Whether the class map distinguishes the ego lane (an ego-lane channel is mapped)."""
        return self.ego is not None

    @property
    def max_channel(self) -> int:
        """The largest channel index any role names."""
        named = [*self.drivable, *self.obstacle, *(c for c in (self.ego, self.other) if c is not None)]
        return max(named)

    def lut(self, channels: int) -> np.ndarray:
        """(channels,) uint8: our class id of each channel (``default`` ids with an ego lane, else 0/1)."""
        lut = np.zeros(max(int(channels), self.max_channel + 1), dtype=np.uint8)
        if self.ego_available:
            lut[list(self.drivable)] = OTHER_LANES
            if self.other is not None:
                lut[self.other] = OTHER_LANES
            lut[list(self.obstacle)] = OBSTACLE
            lut[self.ego] = EGO_LANE
        else:
            lut[list(self.drivable)] = 1
            if self.other is not None:
                lut[self.other] = 1
        return lut

    @classmethod
    def from_classes(cls, classes: Sequence[str]) -> ClassMapping | None:
        """The mapping of freespace class names (``ego_lane``, ``other_lanes``, ``obstacle``, ``drivable``) by
        position; None when no name is drivable or the ego lane."""
        roles: dict[str, list[int]] = {"ego": [], "other": [], "obstacle": [], "drivable": []}
        for i, name in enumerate(classes):
            role = _NAME_ROLES.get(str(name))
            if role is not None:
                roles[role].append(i)
        if not roles["ego"] and not roles["drivable"] and not roles["other"]:
            return None
        return cls(
            drivable=tuple(roles["drivable"]),
            ego=roles["ego"][0] if roles["ego"] else None,
            other=roles["other"][0] if roles["other"] else None,
            obstacle=tuple(roles["obstacle"]),
        )


@dataclass(frozen=True)
class OnnxSegmenterConfig:
    """How to feed an ONNX segmentation model and read its output; None means "from the model, else default".

    Attributes:
        input_size: (h, w) images are resized to, pixels; None: the model's static input size, else each image
            at its own size. A model with a static size refuses another.
        layout: "nchw" or "nhwc" input; None: the metadata's, else guessed from the static shape (3 channels
            last: nhwc), else nchw.
        output_layout: "nchw" or "nhwc" for a rank-4 output; None: the input's layout.
        scale: pixels are divided by it: 255 gives [0, 1], 1 raw 0..255; None: the metadata's, else 255.
        mean, std: per-channel normalisation applied outside the model after scaling, 1 or 3 values each (in
            the scaled units); None: none (freespace models normalise inside).
        input_name, output_name: graph input / output to use; None: the first.
        output_kind: "logits", "probabilities", "binary" or "ids"; None: "ids" for an integer output, "binary" for
            one channel, else "logits".
        mapping: which channels mean what; None: from the metadata's class names, else the defaults in the
            module docstring.
        binary_activation: for one-channel outputs: "sigmoid" (logits), "none" (probabilities) or "auto".
        threshold: probability above which a one-channel output is positive (0 < t < 1).
        threads: onnxruntime intra-op threads; None: onnxruntime's choice.
    """

    input_size: tuple[int, int] | None = None
    layout: Layout | None = None
    output_layout: Layout | None = None
    scale: float | None = None
    mean: tuple[float, ...] | None = None
    std: tuple[float, ...] | None = None
    input_name: str | None = None
    output_name: str | None = None
    output_kind: OutputKind | None = None
    mapping: ClassMapping | None = None
    binary_activation: BinaryActivation = "auto"
    threshold: float = 0.5
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.input_size is not None:
            object.__setattr__(self, "input_size", check_image_size(self.input_size, "the ONNX input size"))
        for name, value in (("layout", self.layout), ("output_layout", self.output_layout)):
            if value is not None and value not in LAYOUTS:
                raise FreespaceInputError(f"{name} must be one of {LAYOUTS}, got {value!r}")
        if self.scale is not None:
            s = self.scale
            if isinstance(s, bool) or not isinstance(s, int | float) or not (math.isfinite(s) and s > 0):
                raise FreespaceInputError(f"scale must be a positive number (255: pixel / 255, 1: raw), got {s!r}")
            object.__setattr__(self, "scale", float(s))
        for name in ("mean", "std"):
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, tuple | list) or len(value) not in (1, 3):
                raise FreespaceInputError(f"{name} must be 1 or 3 numbers (per RGB channel), got {value!r}")
            vals = tuple(float(v) for v in value)
            if not all(math.isfinite(v) for v in vals) or (name == "std" and not all(v > 0 for v in vals)):
                raise FreespaceInputError(
                    f"{name} must be finite numbers{' > 0' if name == 'std' else ''}, got {value!r}"
                )
            object.__setattr__(self, name, vals)
        if self.output_kind is not None and self.output_kind not in OUTPUT_KINDS:
            raise FreespaceInputError(f"output kind must be one of {OUTPUT_KINDS}, got {self.output_kind!r}")
        if self.binary_activation not in BINARY_ACTIVATIONS:
            raise FreespaceInputError(
                f"binary_activation must be one of {BINARY_ACTIVATIONS}, got {self.binary_activation!r}"
            )
        if self.mapping is not None and not isinstance(self.mapping, ClassMapping):
            raise FreespaceInputError(f"mapping must be a ClassMapping, got {type(self.mapping).__name__}")
        t = self.threshold
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0.0 < t < 1.0:
            raise FreespaceInputError(f"threshold must be a probability in (0, 1), got {t!r}")
        if self.threads is not None and (isinstance(self.threads, bool) or not isinstance(self.threads, int)):
            raise FreespaceInputError(f"threads must be an integer >= 1, got {self.threads!r}")
        if self.threads is not None and self.threads < 1:
            raise FreespaceInputError(f"threads must be an integer >= 1, got {self.threads!r}")


def _onnxruntime() -> Any:
    """The onnxruntime module (imported on first use: it is the ``onnx`` extra)."""
    try:
        return importlib.import_module("onnxruntime")
    except ImportError as exc:
        raise FreespaceError(f"ONNX models need onnxruntime (pip install 'freespace[onnx]'): {exc}") from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


def _open_session(path: Path, threads: int | None) -> Any:
    """An onnxruntime session of ``path`` on the CPU provider (errors only in its log; ``threads`` intra-op
    threads and one inter-op thread when given)."""
    ort = _onnxruntime()
    options = ort.SessionOptions()
    options.log_severity_level = 3  # errors only: onnxruntime's warnings are not the user's business here
    if threads is not None:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # InvalidProtobuf, Fail, NoSuchFile, ... from the pybind layer
        raise FreespaceInputError(f"not a readable ONNX model ({_first_line(exc)})", path) from exc


def _input_dtype(node: Any, config: OnnxSegmenterConfig, path: Path) -> type | None:
    """The float dtype the input ``node`` takes, or None for raw uint8 pixels (which take no mean / std)."""
    if node.type == "tensor(uint8)":
        if config.mean is not None or config.std is not None:
            raise FreespaceInputError(f"input {node.name!r} is uint8: it takes raw pixels, no mean/std", path)
        return None
    if node.type in _FLOAT_TYPES:
        return _FLOAT_TYPES[node.type]
    raise FreespaceInputError(f"input {node.name!r} is {node.type}; expected float or uint8 images", path)


class OnnxSegmenter:
    """A segmentation ONNX model on onnxruntime's CPU provider, giving free-space class maps.

    Args:
        path: the ``.onnx`` file.
        config: how to feed and read it (:class:`OnnxSegmenterConfig`; defaults from the model's metadata).

    Attributes:
        path: the file.
        metadata: its metadata_props (key -> string).
        input_name, output_name: the graph input and output used.
        input_size: (h, w) every image is resized to, or None (each image at its own size).
        layout, output_layout, scale, mean, std, output_kind, mapping: as resolved (``output_kind`` and
            ``mapping`` may stay None until the first output shows the channel count).
        ego_available: whether the class maps distinguish the ego lane (``default`` ids) or are binary (0/1).
        scheme: the label scheme of the class maps: ``SCHEMES["default"]`` or ``SCHEMES["binary"]``.

    Raises:
        FreespaceInputError: naming the file: missing, a folder, not an ONNX model, no such input or output
            name, an input that is not an image tensor of rank 4 (or not 3 channels), a freespace model of another
            task, options that contradict the model (another static input size).
    """

    def __init__(self, path: PathLike, config: OnnxSegmenterConfig | None = None) -> None:
        config = OnnxSegmenterConfig() if config is None else config
        if not isinstance(config, OnnxSegmenterConfig):
            raise FreespaceInputError(f"config must be an OnnxSegmenterConfig, got {type(config).__name__}")
        self.path = p = Path(path)
        self.config = config
        if not p.exists():
            raise FreespaceInputError("ONNX model not found", p)
        if not p.is_file():
            raise FreespaceInputError("is not a file; expected an .onnx model", p)
        self.session = _open_session(p, config.threads)
        self.metadata: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map or {})
        freespace_model = self.metadata.get("freespace.format") == "freespace-onnx"
        if freespace_model and self.metadata.get("freespace.task", "segmentation") != "segmentation":
            raise FreespaceInputError(
                f"a freespace {self.metadata.get('freespace.architecture')!r} model for task "
                f"{self.metadata.get('freespace.task')!r}, not a segmentation model",
                p,
            )
        node = self._pick_io(config)
        shape = list(node.shape)
        if len(shape) != 4:
            raise FreespaceInputError(
                f"input {node.name!r} has rank {len(shape)} (shape {shape}); a segmentation model takes an image "
                "batch (1, 3, H, W) or (1, H, W, 3)",
                p,
            )
        self._dtype: type | None = _input_dtype(node, config, p)
        self.layout: str = self._layout(config, shape, freespace_model)
        self.output_layout: str = config.output_layout or self.layout
        self.input_size: tuple[int, int] | None = self._input_size(config, shape)
        scale = config.scale
        if scale is None and freespace_model:
            try:
                scale = float(self.metadata.get("freespace.input_scale", "255"))
            except ValueError:
                scale = 255.0
        self.scale: float = 255.0 if scale is None else scale
        self.mean, self.std = config.mean, config.std
        self.mapping: ClassMapping | None = config.mapping
        if self.mapping is None and freespace_model:
            self.mapping = self._metadata_mapping()
        self.output_kind: str | None = config.output_kind or ("logits" if freespace_model else None)

    def _pick_io(self, config: OnnxSegmenterConfig) -> Any:
        """Set ``input_name`` and ``output_name`` (the config's, else the graph's first); returns the input node."""
        inputs = {i.name: i for i in self.session.get_inputs()}
        outputs = [o.name for o in self.session.get_outputs()]
        name = config.input_name or next(iter(inputs))
        if name not in inputs:
            raise FreespaceInputError(f"the model has no input {name!r}; inputs: {list(inputs)}", self.path)
        out_name = config.output_name or outputs[0]
        if out_name not in outputs:
            raise FreespaceInputError(f"the model has no output {out_name!r}; outputs: {outputs}", self.path)
        self.input_name, self.output_name = name, out_name
        return inputs[name]

    def _layout(self, config: OnnxSegmenterConfig, shape: list[Any], freespace_model: bool) -> str:
        """The input layout: the config's, a freespace model's metadata, else NHWC when the static shape has 3
        channels last and not first; checked against a static channel count and batch."""
        layout = config.layout
        if layout is None and freespace_model:
            layout = self.metadata.get("freespace.input_layout", "NCHW").lower()
        if layout is None:
            layout = "nhwc" if shape[3] == 3 and shape[1] != 3 else "nchw"
        if layout not in LAYOUTS:
            raise FreespaceInputError(f"the model's metadata names layout {layout!r}; give the layout", self.path)
        c_dim = 1 if layout == "nchw" else 3
        if isinstance(shape[c_dim], int) and shape[c_dim] != 3:
            raise FreespaceInputError(
                f"input {self.input_name!r} {shape} has {shape[c_dim]} channels in {layout.upper()}; an RGB image "
                f"has 3 (another layout? --onnx-layout {'nhwc' if layout == 'nchw' else 'nchw'})",
                self.path,
            )
        if isinstance(shape[0], int) and shape[0] != 1:
            raise FreespaceInputError(
                f"input {self.input_name!r} {shape} has a fixed batch of {shape[0]}; one image is fed", self.path
            )
        return layout

    def _input_size(self, config: OnnxSegmenterConfig, shape: list[Any]) -> tuple[int, int] | None:
        """(h, w) images are resized to: the config's or the model's static one (they must agree), else None."""
        h_dim, w_dim = (2, 3) if self.layout == "nchw" else (1, 2)
        static = (shape[h_dim], shape[w_dim])
        static_size = (int(static[0]), int(static[1])) if all(isinstance(v, int) and v > 0 for v in static) else None
        if config.input_size is not None and static_size is not None and config.input_size != static_size:
            raise FreespaceInputError(
                f"input {self.input_name!r} is fixed at {static_size[0]} x {static_size[1]} (H x W); got input "
                f"size {config.input_size[0]} x {config.input_size[1]}",
                self.path,
            )
        return config.input_size or static_size

    def _metadata_mapping(self) -> ClassMapping:
        """The class mapping of a freespace model's ``freespace.classes`` metadata (by class name)."""
        try:
            classes = json.loads(self.metadata.get("freespace.classes", "[]"))
        except json.JSONDecodeError as exc:
            raise FreespaceInputError(f"metadata freespace.classes is not JSON: {exc}", self.path) from exc
        mapping = ClassMapping.from_classes(classes) if isinstance(classes, list) else None
        if mapping is None:
            raise FreespaceInputError(
                f"no class among {classes} is drivable or the ego lane; give the drivable channels", self.path
            )
        return mapping

    # ----------------------------------------------------------------------------------------------- properties

    @property
    def ego_available(self) -> bool:
        """Whether class maps use ``default`` ids with an ego lane (else binary 0/1 drivable)."""
        return self.mapping is not None and self.mapping.ego_available

    @property
    def scheme(self) -> LabelScheme:
        """``SCHEMES["default"]`` with an ego lane, else ``SCHEMES["binary"]``."""
        return SCHEMES["default"] if self.ego_available else SCHEMES["binary"]

    # ----------------------------------------------------------------------------------------------- running

    def preprocess(self, image: np.ndarray) -> np.ndarray:
        """The input tensor of one (H, W, 3) uint8 RGB image: (1, 3, h, w) or (1, h, w, 3), the model's dtype."""
        check_rgb(image)
        x = image if self.input_size is None else resize_image(image, self.input_size)
        if self._dtype is None:
            t = np.ascontiguousarray(x)
        else:
            t = x.astype(np.float32) / np.float32(self.scale)
            if self.mean is not None:
                t = t - np.asarray(self.mean, dtype=np.float32)
            if self.std is not None:
                t = t / np.asarray(self.std, dtype=np.float32)
            t = t.astype(self._dtype, copy=False)
        t = t[None]  # (1, h, w, 3)
        if self.layout == "nchw":
            t = t.transpose(0, 3, 1, 2)
        return np.ascontiguousarray(t)

    def run(self, image: np.ndarray) -> np.ndarray:
        """The raw output array of one image (batch dimension included)."""
        x = self.preprocess(image)
        try:
            (out,) = self.session.run([self.output_name], {self.input_name: x})
        except Exception as exc:  # onnxruntime's InvalidArgument, RuntimeException, Fail
            raise FreespaceInputError(
                f"onnxruntime failed on an input of shape {list(x.shape)} ({_first_line(exc)})", self.path
            ) from exc
        return np.asarray(out)

    def _scores(self, out: np.ndarray) -> np.ndarray:
        """(C, h, w) scores or class ids of a raw output."""
        if out.ndim == 4 and out.shape[0] == 1:
            return out[0] if self.output_layout == "nchw" else out[0].transpose(2, 0, 1)
        if out.ndim == 3 and out.shape[0] == 1:
            return out  # (1, h, w): one channel or class ids
        raise FreespaceInputError(
            f"output {self.output_name!r} has shape {list(out.shape)}; expected (1, C, h, w), (1, h, w, C) or "
            "(1, h, w)",
            self.path,
        )

    def _resolve(self, scores: np.ndarray) -> tuple[str, ClassMapping]:
        """The output kind and mapping, now that the channel count C = scores.shape[0] is known."""
        channels = scores.shape[0]
        integer = np.issubdtype(scores.dtype, np.integer)
        kind = self.output_kind or ("ids" if integer else "binary" if channels == 1 else "logits")
        if kind == "ids" and (not integer or channels != 1):
            raise FreespaceInputError(
                f"output kind 'ids' needs integer class ids (1, h, w), got {scores.dtype} with {channels} channels",
                self.path,
            )
        if kind == "binary" and channels != 1:
            raise FreespaceInputError(
                f"output kind 'binary' needs one channel, got {channels}; use 'logits' or 'probabilities' with "
                "drivable channels",
                self.path,
            )
        if kind != "ids" and integer:
            raise FreespaceInputError(
                f"output {self.output_name!r} is integer ({scores.dtype}): use kind 'ids'", self.path
            )
        mapping = self.mapping
        if mapping is None:
            if kind == "binary" or (channels == 1 and kind != "ids"):
                mapping = ClassMapping(drivable=(0,))
            elif channels == 2 and kind != "ids":
                mapping = ClassMapping(drivable=(1,))
            else:
                raise FreespaceInputError(
                    f"the model gives {channels} channels ({kind}); say which are drivable (--drivable-channels) or "
                    "the ego lane (--ego-channel)",
                    self.path,
                )
        one_channel = kind == "binary" or (channels == 1 and kind in ("logits", "probabilities"))
        if one_channel and mapping.max_channel > 0:
            raise FreespaceInputError(
                f"a one-channel output has only channel 0; the mapping names channel {mapping.max_channel}",
                self.path,
            )
        if kind in ("logits", "probabilities") and channels > 1 and mapping.max_channel >= channels:
            raise FreespaceInputError(
                f"the mapping names channel {mapping.max_channel}, the output has {channels} (0..{channels - 1})",
                self.path,
            )
        return kind, mapping

    def classify(self, out: np.ndarray, size: tuple[int, int] | None = None) -> np.ndarray:
        """The uint8 class map (``default`` ids or binary) of a raw output: at the output's resolution (h', w'),
        or at ``size`` (H, W), the scores resized bilinearly before they are classified (:func:`resize_scores`;
        class ids by nearest neighbour)."""
        scores = self._scores(out)
        kind, mapping = self._resolve(scores)
        if self.output_kind is None or self.mapping is None:  # resolved once, from the first output
            self.output_kind, self.mapping = kind, mapping
        if kind != "ids" and not np.isfinite(scores).all():
            raise FreespaceInputError(f"output {self.output_name!r} holds NaN or infinity", self.path)
        lut = mapping.lut(scores.shape[0])
        if kind == "ids":
            ids = scores[0].astype(np.int64)
            inside = (ids >= 0) & (ids < lut.size)
            classes = np.where(inside, lut[np.clip(ids, 0, lut.size - 1)], BACKGROUND).astype(np.uint8)
            return classes if size is None else resize_labels(np.ascontiguousarray(classes), size)
        if size is not None:
            scores = resize_scores(scores, size)
        if scores.shape[0] == 1:
            s = scores[0].astype(np.float64)
            logits = kind == "logits" or (
                kind == "binary"
                and (
                    self.config.binary_activation == "sigmoid"
                    or (self.config.binary_activation == "auto" and (s.min() < 0.0 or s.max() > 1.0))
                )
            )
            t = self.config.threshold
            # sigmoid(s) > t  <=>  s > log(t / (1 - t)): no exp overflow for large logits
            positive = s > (math.log(t / (1.0 - t)) if logits else t)
            return np.where(positive, lut[0], BACKGROUND).astype(np.uint8)
        return lut[np.argmax(scores, axis=0)]

    def segment(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class map of an (H, W, 3) uint8 RGB image, at the image's size (see the module docstring).

        After the first call, ``output_kind`` and ``mapping`` hold what was resolved from the output.
        """
        check_rgb(image)
        return self.classify(self.run(image), image.shape[:2])

    def info(self) -> dict[str, Any]:
        """JSON-ready description of how the model is fed and read."""
        m = self.mapping
        return {
            "path": str(self.path),
            "input_name": self.input_name,
            "output_name": self.output_name,
            "input_size": None if self.input_size is None else list(self.input_size),
            "layout": self.layout,
            "output_layout": self.output_layout,
            "scale": self.scale,
            "mean": None if self.mean is None else list(self.mean),
            "std": None if self.std is None else list(self.std),
            "output_kind": self.output_kind,
            "mapping": None
            if m is None
            else {"drivable": list(m.drivable), "ego": m.ego, "other": m.other, "obstacle": list(m.obstacle)},
            "ego_available": self.ego_available,
            "freespace_metadata": {k: v for k, v in self.metadata.items() if k.startswith("freespace.")},
        }


def load_onnx_segmenter(path: PathLike, **options: Any) -> OnnxSegmenter:
    """``OnnxSegmenter(path, OnnxSegmenterConfig(**options))``; the mapping may be given as ``drivable_channels``,
    ``ego_channel``, ``other_channel``, ``obstacle_channels`` instead of ``mapping``."""
    roles = {k: options.pop(k) for k in ("drivable_channels", "ego_channel", "other_channel", "obstacle_channels")
             if k in options}  # fmt: skip
    roles = {k: v for k, v in roles.items() if v is not None and v != ()}
    if roles:
        if options.get("mapping") is not None:
            raise FreespaceInputError("give a mapping or channel roles, not both")
        options["mapping"] = ClassMapping(
            drivable=roles.get("drivable_channels", ()),
            ego=roles.get("ego_channel"),
            other=roles.get("other_channel"),
            obstacle=roles.get("obstacle_channels", ()),
        )
    try:
        config = OnnxSegmenterConfig(**options)
    except TypeError as exc:
        raise FreespaceInputError(f"unknown ONNX segmenter option: {exc}") from exc
    return OnnxSegmenter(path, config)


__all__ = [
    "BINARY_ACTIVATIONS",
    "LAYOUTS",
    "OUTPUT_KINDS",
    "ClassMapping",
    "OnnxSegmenter",
    "OnnxSegmenterConfig",
    "load_onnx_segmenter",
    "resize_scores",
]

"""CGMNet inference in C++, one map at a time: the real-time path of ``collision predict``.

A batch-1 forward of the torch module on one CPU core is bound by FC 1024's 34 M weights (135 MB in float32,
about 11 ms to read; 34 MB in int8). :class:`NativeCGMNet` runs the same network in the C++ kernel
``freespace._native.CGMNetEngine``:

    raw CGM (2, H, W) -> normalise (as CGMNet.normalize) -> conv 3x3 + ReLU + max-pool 2, twice, fused
    -> features f (C2 * H' * W') -> FC 1: y = W r + W (f - r) -> ReLU -> FC 2 -> logits

or, for the pool head (``head="pool"``), after the two stages: conv 3x3 pad 1 + ReLU + max-pool 2, twice, fused,
conv 3x3 pad 1 + ReLU, each channel's max and mean -> FC 1 (dense) -> ReLU -> FC 2 -> logits.

FC 1 reads only the weight rows of the features that differ from a reference vector ``r``, whose product
``W r`` is folded into the bias once. Features are ReLU outputs, and every cell of an empty region of the grid
(no points) gives the same features wherever it lies, so with ``r`` = the features of an empty map
(``reference="empty"``, the default) FC 1 skips the rows of the empty regions and of the zeros elsewhere that
the empty map shares: the same linear map, up to float rounding in the order of the sums. ``weights="int8"``
keeps FC 1's weights as int8 with one symmetric scale per hidden unit (a quarter of the bytes to read; the
activations stay float32, unlike torch's dynamic quantisation, which also rounds them to 8 bits).

The plane fit of a ``fence_plane`` network (``CGMNet.side_input``) runs before the kernel, as in the torch
module, and is part of every prediction's time.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from freespace.core.errors import FreespaceInputError
from freespace.models.cgmnet import CGMNet

Weights = Literal["float32", "int8"]
WEIGHTS: tuple[str, ...] = ("float32", "int8")
Reference = Literal["empty", "zero"]
REFERENCES: tuple[str, ...] = ("empty", "zero")
_DEPTH_REFERENCE_CODES = {"sensor": 0, "frame_mean": 1, "fence_plane": 2}
_COUNT_TRANSFORM_CODES = {"none": 0, "log1p": 1, "occupancy": 2}


def _finite_f32(values: object, name: str) -> np.ndarray:
    """``values`` as the kernel reads them: float32, C-contiguous, aligned; real and finite, or
    FreespaceInputError (NaN would pass the kernel's ReLU and max-pool as 0 where torch propagates it)."""
    a = np.asarray(values)
    if a.dtype.kind not in "biuf":
        raise FreespaceInputError(f"NativeCGMNet reads real numbers, got a {name} of dtype {a.dtype}")
    a = np.require(a, dtype=np.float32, requirements=["C", "A"])
    if not np.isfinite(a).all():
        raise FreespaceInputError(f"NativeCGMNet reads finite values, got a {name} with NaN or inf")
    return a


class NativeCGMNet:
    """A trained :class:`CGMNet` compiled into the C++ batch-1 kernel (inference only, CPU).

    Args:
        model: the float network (read once; later changes to it are not seen).
        weights: FC 1's weights, "float32" (the network's own) or "int8" (per hidden unit scales).
        reference: FC 1's reference vector: "empty" (the features of a map with no points) or "zero" (skip only
            the zero features). The pool head (``head="pool"``) has none: its FC 1 reads its 2 x head_channels
            features, and the skipped work is elsewhere: its three convolutions write an empty map's outputs
            wherever their windows hold only empty cells, as the first two stages do.

    Calling it on a batch (B, 2, H, W) of raw CGMs returns (B, classes) logits like the torch module, so that it
    stands in for it wherever a batch is evaluated; :meth:`logits` takes one map.

    Raises:
        FreespaceInputError: not a CGMNet, an unknown ``weights`` or ``reference``, int8 weights for the pool
            head, or non-finite weights.
    """

    def __init__(self, model: CGMNet, weights: Weights = "float32", reference: Reference = "empty") -> None:
        from freespace import _native

        if not isinstance(model, CGMNet):
            raise FreespaceInputError(f"NativeCGMNet compiles a CGMNet, got {type(model).__name__}")
        if weights not in WEIGHTS:
            raise FreespaceInputError(f"weights must be one of {WEIGHTS}, got {weights!r}")
        pool = model.config.head == "pool"
        if pool and weights == "int8":
            raise FreespaceInputError(
                "weights='int8' quantises the paper head's large FC 1; the pool head's FC 1 is small (2 x "
                f"{model.config.head_channels} inputs) and runs in float32"
            )
        if reference not in REFERENCES:
            raise FreespaceInputError(f"reference must be one of {REFERENCES}, got {reference!r}")
        c = model.config
        self.config = c
        self.model = model
        self.weights = weights
        self.reference = reference
        state = {
            k: np.ascontiguousarray(v.detach().cpu().numpy(), dtype=np.float32) for k, v in model.state_dict().items()
        }
        for name, arr in state.items():
            if not np.isfinite(arr).all():
                raise FreespaceInputError(f"CGMNet weight {name!r} holds non-finite values")
        clip = c.depth_clip
        norm = (
            _COUNT_TRANSFORM_CODES[c.count_transform],
            _DEPTH_REFERENCE_CODES[c.depth_reference],
            clip is not None,
            float(clip[0]) if clip else 0.0,
            float(clip[1]) if clip else 0.0,
            float(c.mean[0]),
            float(c.mean[1]),
            float(c.std[0]),
            float(c.std[1]),
        )
        try:
            self._engine = _native.CGMNetEngine(
                c.grid.height,
                c.grid.width,
                norm,
                state["conv1.weight"],
                state["conv1.bias"],
                state["conv2.weight"],
                state["conv2.bias"],
                state["fc1.weight"],
                state["fc1.bias"],
                state["fc2.weight"],
                state["fc2.bias"],
                weights == "int8",
                tuple(state[f"conv{i}.{p}"] for i in (3, 4, 5) for p in ("weight", "bias")) if pool else None,
            )
        except ValueError as exc:
            raise FreespaceInputError(f"NativeCGMNet: {exc}") from exc
        self.feature_count = int(self._engine.feature_count)
        if reference == "empty" and not pool:
            empty = np.zeros(c.input_shape, dtype=np.float32)
            side = np.zeros(c.input_shape[1:], dtype=np.float32) if c.depth_reference == "fence_plane" else None
            self._engine.set_reference(self.features(empty, side))
        #: FC 1 weight rows read by the last call of :meth:`logits` (out of ``feature_count``)
        self.rows_read = 0

    def calibrate(self, cgms: np.ndarray, sides: np.ndarray | None = None) -> float:
        """Choose each feature's reference from sample maps: 0 or its empty-map value, whichever it takes more often.

        Args:
            cgms: (N, 2, H, W) raw CGMs like those the network will see (a training split, N of a few hundred).
            sides: (N, H, W) or (N, 1, H, W) fence-plane depths for a ``fence_plane`` network (None: fitted).

        Returns:
            The mean fraction of FC 1's weight rows that the samples read with the chosen reference.

        The result of every map stays the same linear map (only which rows are skipped changes). The pool head
        reads every feature of its small FC 1: FreespaceInputError.
        """
        if self.config.head == "pool":
            raise FreespaceInputError("calibrate chooses FC 1's reference of the paper head; the pool head has none")
        cgms = np.asarray(cgms, dtype=np.float32)
        if cgms.ndim != 4 or cgms.shape[0] < 1:
            raise FreespaceInputError(f"calibrate takes (N, 2, H, W) CGMs, N >= 1, got {cgms.shape}")
        if sides is not None:
            sides = np.asarray(sides, dtype=np.float32).reshape(cgms.shape[0], *cgms.shape[2:])
        c = self.config
        empty = self.features(
            np.zeros(c.input_shape, np.float32),
            np.zeros(c.input_shape[1:], np.float32) if c.depth_reference == "fence_plane" else None,
        )
        at_zero = np.zeros(self.feature_count, np.int64)
        at_empty = np.zeros(self.feature_count, np.int64)
        feats = []
        for i in range(cgms.shape[0]):
            f = self.features(cgms[i], None if sides is None else sides[i])
            at_zero += f == 0
            at_empty += f == empty
            feats.append(f)
        ref = np.where(at_empty > at_zero, empty, np.float32(0)).astype(np.float32)
        self._engine.set_reference(ref)
        self.reference = "calibrated"
        return float(np.mean([np.count_nonzero(f != ref) for f in feats]) / self.feature_count)

    def side_input(self, cgm: np.ndarray) -> np.ndarray | None:
        """(H, W) float32 fence-plane depth of one raw CGM (metres) for a ``fence_plane`` network, else None."""
        if self.config.depth_reference != "fence_plane":
            return None
        from freespace.grid.plane import fence_depth_f32

        # what CGMNet.side_input gives (fence_plane_depth), without its batch and tensor round trips: the fit
        # and the plane's depth in one C++ call
        c = self.config
        return fence_depth_f32(np.asarray(cgm, dtype=np.float32), c.grid, c.floor_slope, c.plane_candidates)

    def _check(self, cgm: np.ndarray, side: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        cgm = _finite_f32(cgm, "CGM")
        if cgm.shape != self.config.input_shape:
            raise FreespaceInputError(f"NativeCGMNet reads one CGM {self.config.input_shape}, got {cgm.shape}")
        if self.config.depth_reference == "fence_plane":
            side = self.side_input(cgm) if side is None else _finite_f32(side, "fence-plane depth")
            if side.shape != cgm.shape[1:]:
                raise FreespaceInputError(f"the fence-plane depth must be {cgm.shape[1:]}, got {side.shape}")
        else:
            side = None
        return cgm, side

    def features(self, cgm: np.ndarray, side: np.ndarray | None = None) -> np.ndarray:
        """(C2 * H' * W',) float32 features entering FC 1 of one raw CGM (2, H, W), torch's flatten order.

        ``side`` (H, W): the fence-plane depth, metres, for a ``fence_plane`` network (None: fitted here).
        """
        cgm, side = self._check(cgm, side)
        out = np.empty(self.feature_count, dtype=np.float32)
        self._engine.features(cgm, side, out)
        return out

    def logits(self, cgm: np.ndarray, side: np.ndarray | None = None) -> np.ndarray:
        """(classes,) float32 logits of one raw CGM (2, H, W) (channel 0 hits or log-odds, channel 1 metres).

        ``side`` (H, W): the fence-plane depth, metres, for a ``fence_plane`` network (None: fitted here).
        """
        cgm, side = self._check(cgm, side)
        values, rows = self._engine.forward(cgm, side)
        self.rows_read = int(rows)
        return np.asarray(values, dtype=np.float32)

    def predict_proba(self, cgm: np.ndarray, side: np.ndarray | None = None) -> np.ndarray:
        """(classes,) float64 softmax of :meth:`logits`."""
        z = self.logits(cgm, side).astype(np.float64)
        e = np.exp(z - z.max())
        return e / e.sum()

    def __call__(self, x: torch.Tensor, side: torch.Tensor | None = None) -> torch.Tensor:
        """(B, classes) float32 logits of raw CGMs (B, 2, H, W), one map at a time; ``side`` (B, 1, H, W) or None."""
        arr = x.detach().cpu().numpy()
        if arr.ndim != 4:
            raise FreespaceInputError(f"NativeCGMNet takes (B, 2, H, W) CGMs, got {tuple(arr.shape)}")
        sides = None if side is None else side.detach().cpu().numpy()
        out = [self.logits(arr[i], None if sides is None else sides[i, 0]) for i in range(arr.shape[0])]
        return torch.from_numpy(np.stack(out) if out else np.zeros((0, self.config.num_classes), np.float32))

    def eval(self) -> NativeCGMNet:
        """Itself (always in inference mode), so that it stands in for a torch module."""
        return self

"""Collision models behind one interface (CGMNet, VoxNet, the fence rule): a point cloud in, a decision out.

A :class:`CollisionModel` knows what its model reads (a CGM or a voxel grid on a given GridSpec) and turns a
point cloud or a data set split into that input, so that ``collision predict`` and ``collision eval``
(:mod:`freespace.eval.collision`) treat every model alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from freespace.core.errors import FreespaceInputError
from freespace.core.outputs import refuse_unfinished
from freespace.grid import GridSpec, collision_grid_map
from freespace.grid.pose import SensorPose
from freespace.models.rule import FenceRule

Kind = Literal["cgmnet", "voxnet", "rule"]
Engine = Literal["torch", "native", "native-int8"]


ENGINES: tuple[str, ...] = ("torch", "native", "native-int8")


RULE_FILE = "rule.json"


@dataclass
class CollisionModel:
    """A loaded collision model.

    Attributes:
        kind: "cgmnet", "voxnet" or "rule".
        spec: the grid its input is built on (metres, sensor frame).
        net: the torch module (None for the rule).
        rule: the fence rule (None for the networks).
        info: the checkpoint's JSON (metadata, metrics, history).
        voxel_size: voxels per edge (VoxNet).
        path: where it was loaded from.
        engine: what runs a CGMNet: "torch" (the module), "native" (the C++ batch-1 kernel,
            :class:`~freespace.models.NativeCGMNet`, FC 1 in float32) or "native-int8" (FC 1 in int8). VoxNet and
            the rule always run as they are.
    """

    kind: Kind
    spec: GridSpec
    net: torch.nn.Module | None = None
    rule: FenceRule | None = None
    info: dict[str, Any] = field(default_factory=dict)
    voxel_size: int = 32
    path: str = ""
    engine: Engine = "torch"
    _runner: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise FreespaceInputError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.engine != "torch" and self.kind == "cgmnet" and self.net is not None:
            from freespace.models import NativeCGMNet

            self._runner = NativeCGMNet(self.net, weights="int8" if self.engine == "native-int8" else "float32")

    def inputs_from_points(self, points: np.ndarray) -> np.ndarray:
        """The model's input for one cloud: a CGM (2, H, W) or a voxel grid (D, D, D)."""
        if self.kind == "voxnet":
            from freespace.grid.voxel import voxel_grid

            return voxel_grid(points, self.spec, self.voxel_size)
        if getattr(getattr(self.net, "config", None), "input_kind", "counts") == "log_odds":
            from freespace.grid.fusion import FusedCGM

            fused = FusedCGM(self.spec)  # a model of fused approaches, given one frame: a map of one frame
            fused.integrate(points)
            return fused.cgm()
        return collision_grid_map(points, self.spec)

    def inputs_from_split(self, split: Any) -> np.ndarray:
        """The stored inputs of a data set split: its CGMs or its voxel grids."""
        arr = split.voxels if self.kind == "voxnet" else split.cgm
        expect = (self.voxel_size,) * 3 if self.kind == "voxnet" else self.spec.shape
        if arr.shape[1:] != expect:
            raise FreespaceInputError(
                f"the data set's {'voxel grids' if self.kind == 'voxnet' else 'CGMs'} are {arr.shape[1:]}, "
                f"but the model {self.path or self.kind} reads {expect}"
            )
        return arr

    @property
    def uses_pose(self) -> bool:
        """Whether a sensor pose changes what the model reads: a fence-plane CGMNet (its reference depth)."""
        return self.kind == "cgmnet" and getattr(getattr(self.net, "config", None), "depth_reference", "") == (
            "fence_plane"
        )

    def pose_references(self, inputs: np.ndarray, poses: Sequence[SensorPose | None]) -> torch.Tensor:
        """(N, 1, H, W) reference depths of a fence-plane CGMNet's maps, metres: with the frame's pose where one
        is given (:func:`freespace.grid.pose.pose_reference_depth`), else the map's own fit."""
        from freespace.grid.plane import fence_depth_f32, fit_fence_plane
        from freespace.grid.pose import pose_reference_depth

        if len(poses) != len(inputs):
            raise FreespaceInputError(f"{len(poses)} poses for {len(inputs)} maps")
        assert self.net is not None
        slope, candidates = self.net.config.floor_slope, self.net.config.plane_candidates
        out = np.zeros((len(inputs), 1, *inputs.shape[2:]), dtype=np.float32)
        for i, (cgm, pose) in enumerate(zip(inputs, poses, strict=True)):
            if pose is None:
                out[i, 0] = fence_depth_f32(cgm, self.spec, slope, candidates)
            else:
                plane = fit_fence_plane(cgm, self.spec, candidates=candidates)
                out[i, 0] = pose_reference_depth(cgm, self.spec, pose, slope, plane=plane)
        return torch.from_numpy(out)

    def predict_proba(
        self, inputs: np.ndarray, batch_size: int = 128, poses: Sequence[SensorPose | None] | None = None
    ) -> np.ndarray:
        """(N,) P(collision) of a batch of inputs (N, 2, H, W) or (N, D, D, D).

        ``poses``: the sensor's pose of each input (None where not known), for a model that :attr:`uses_pose`;
        ignored by the others."""
        if self.kind == "rule":
            assert self.rule is not None
            return self.rule.predict(inputs).astype(np.float64)
        assert self.net is not None
        x = torch.from_numpy(np.ascontiguousarray(inputs, dtype=np.float32))
        if self.kind == "voxnet":
            x = x[:, None]
        side = self.pose_references(inputs, poses) if poses is not None and self.uses_pose else None
        net = self._runner if self._runner is not None else self.net.eval()
        out = []
        with torch.no_grad():
            for i in range(0, len(x), batch_size):
                batch = x[i : i + batch_size]
                logits = net(batch) if side is None else net(batch, side[i : i + batch_size])
                out.append(torch.softmax(logits, dim=1)[:, 1].double().numpy())
        return np.concatenate(out) if out else np.zeros(0)


def load_collision_model(path: str | PathLike[str], engine: Engine = "torch") -> CollisionModel:
    """Load a run folder, a checkpoint file (.json / .safetensors) or a rule file (rule.json).

    ``engine`` chooses what runs a CGMNet ("torch", "native", "native-int8"; see :class:`CollisionModel`).
    """
    from freespace.models import load_checkpoint

    if engine not in ENGINES:
        raise FreespaceInputError(f"engine must be one of {ENGINES}, got {engine!r}")

    p = Path(path)
    rule_path = p / RULE_FILE if p.is_dir() else p
    if rule_path.name == RULE_FILE and rule_path.is_file():
        refuse_unfinished(rule_path.parent, "rule")  # a temporary folder of a tuning cut short
        rule = FenceRule.load(rule_path)
        return CollisionModel("rule", rule.spec, rule=rule, path=str(rule_path))
    net, info = load_checkpoint(p)
    arch = info.get("architecture")
    meta = info.get("metadata") or {}
    if arch == "cgmnet":
        return CollisionModel("cgmnet", net.config.grid, net=net, info=info, path=str(p), engine=engine)
    if arch == "voxnet":
        spec_dict = meta.get("grid_spec")
        if not isinstance(spec_dict, dict):
            raise FreespaceInputError("VoxNet checkpoint lacks metadata.grid_spec (the voxel grid's region)", p)
        return CollisionModel(
            "voxnet", GridSpec.from_dict(spec_dict), net=net, info=info, voxel_size=net.config.grid_size, path=str(p)
        )
    raise FreespaceInputError(f"checkpoint architecture {arch!r} is not a collision model", p)


def trained_sensor(info: Mapping[str, Any]) -> str | None:
    """The intrinsics preset of the depth camera a checkpoint's training frames came from, or None.

    ``barn generate`` records its D435 model's resolution in the data card (``camera.resolution``, e.g.
    ``"848x480"``), which training copies into the checkpoint (``metadata.data_card``): "d435-848x480".
    """
    from freespace.core.camera import PRESETS

    card = (info.get("metadata") or {}).get("data_card") if isinstance(info, Mapping) else None
    camera = card.get("camera") if isinstance(card, dict) else None
    resolution = camera.get("resolution") if isinstance(camera, dict) else None
    name = f"d435-{resolution}" if isinstance(resolution, str) else None
    return name if name in PRESETS else None


def same_camera_preset(sensor: str, path: str | PathLike[str]) -> str:
    """The preset of ``sensor``'s camera (``d435-...``) at the size of the depth image ``path``; ``sensor`` itself
    when the size cannot be read (reading the image then says what is wrong).

    Raises:
        FreespaceInputError: naming ``path``: no preset of that camera has the image's size.
    """
    from PIL import Image

    from freespace.core.camera import PRESETS

    family = sensor.rsplit("-", 1)[0] + "-"
    try:
        with Image.open(path) as image:
            size = image.size  # (width, height), from the header
    except Exception:  # not an image PIL reads: the depth reader gives the error
        return sensor
    for name, camera in PRESETS.items():
        if name.startswith(family) and (camera.width, camera.height) == size:
            return name
    trained = PRESETS[sensor]
    raise FreespaceInputError(
        f"depth image is {size[0]} x {size[1]} but the intrinsics are for {trained.width} x {trained.height}, the "
        f"camera this model was trained on ({sensor}), at no resolution of its presets; give --intrinsics",
        path,
    )

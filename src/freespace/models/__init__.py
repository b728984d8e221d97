"""Models: registry and factory, CGMNet, VoxNet, DeepLabV3+, DepthNet, safetensors + JSON checkpoints, int8, and
CGMNet's C++ batch-1 kernel (``NativeCGMNet``).

Build a model by name (``create_model("cgmnet", dropout=0.0)``), save and load it with its config, class table and
metrics (``save_checkpoint`` / ``load_checkpoint``). Importing this package registers every model module below.
"""

from freespace.models.cgmnet import CGMNet, CGMNetConfig, channel_statistics
from freespace.models.checkpoint import (
    load_checkpoint,
    load_optimizer_state,
    load_tensors,
    optimizer_state_to_tensors,
    save_checkpoint,
    save_tensors,
)
from freespace.models.deeplabv3plus import DeepLabV3Plus, DeepLabV3PlusConfig
from freespace.models.depthnet import DepthNet, DepthNetConfig
from freespace.models.native_cgmnet import NativeCGMNet
from freespace.models.quantize import quantize_dynamic_int8
from freespace.models.registry import MODELS, ModelEntry, create_model, list_models, register_model
from freespace.models.voxnet import VoxNet, VoxNetConfig

__all__ = [
    "MODELS",
    "CGMNet",
    "CGMNetConfig",
    "DeepLabV3Plus",
    "DeepLabV3PlusConfig",
    "DepthNet",
    "DepthNetConfig",
    "ModelEntry",
    "NativeCGMNet",
    "VoxNet",
    "VoxNetConfig",
    "channel_statistics",
    "create_model",
    "list_models",
    "load_checkpoint",
    "load_optimizer_state",
    "load_tensors",
    "optimizer_state_to_tensors",
    "quantize_dynamic_int8",
    "register_model",
    "save_checkpoint",
    "save_tensors",
]

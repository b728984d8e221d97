"""Shipped pretrained checkpoints by name: what a command uses when it is given no ``--checkpoint``.

Each name is a freespace checkpoint folder (``model.safetensors`` + ``model.json``) inside the installed package
(``freespace/pretrained/<name>/``), so a ``pip install`` carries it; in the source tree ``weights/<name>`` links to
the same folder. Each has a model card in ``docs/models/`` (index: ``weights/README.md``). Nothing is downloaded.
"""

from __future__ import annotations

from pathlib import Path

from freespace.core.errors import FreespaceInputError

_ROOT = Path(__file__).resolve().parents[1] / "pretrained"

#: name -> (folder under freespace/pretrained, what it is)
PRETRAINED: dict[str, tuple[str, str]] = {
    "drive/default": (
        "drive_default",
        "real-road drivable space: DeepLabV3+ on EfficientNet-Lite0, road-factored head, 216 x 384 input, 4 classes",
    ),
}
DEFAULT_SEGMENTER = "drive/default"


def pretrained_path(name: str = DEFAULT_SEGMENTER) -> Path:
    """The checkpoint folder of shipped model ``name``.

    Raises:
        FreespaceInputError: an unknown name, or a package installed without its weights.
    """
    if name not in PRETRAINED:
        raise FreespaceInputError(f"no shipped model {name!r}; shipped: {', '.join(sorted(PRETRAINED))}")
    path = _ROOT / PRETRAINED[name][0]
    if not (path / "model.json").is_file() or not (path / "model.safetensors").is_file():
        raise FreespaceInputError(f"the shipped model {name!r} is missing from this installation", path)
    return path

"""``freespace export onnx``: a checkpoint as an ONNX file that carries its input contract, checked by onnxruntime.

The input size: a CGMNet's and a VoxNet's is fixed by their config (the grid); a DeepLabV3+ is traced at the
checkpoint's training size (``metadata["input_size"]``) unless ``--height`` and ``--width`` say otherwise. The
batch is dynamic unless ``--static-batch``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from freespace.cli import EXIT_OK
from freespace.cli.options import INPUT, OUTPUT, add_overwrite_option, command_group, path_roles
from freespace.core.errors import FreespaceInputError


def register(sub: argparse._SubParsersAction) -> None:
    es = command_group(sub, "export", "export a checkpoint to another format (ONNX)", "FORMAT")
    o = es.add_parser("onnx", help="a checkpoint as ONNX (opset 17), metadata inside, verified with onnxruntime")
    o.add_argument("--checkpoint", required=True, metavar="PATH", help="run folder or checkpoint file (required)")
    o.add_argument("--out", required=True, metavar="FILE", help="the ONNX file to write (required)")
    o.add_argument("--height", type=int, metavar="PIXELS", help="input height, pixels (default: the checkpoint's)")
    o.add_argument("--width", type=int, metavar="PIXELS", help="input width, pixels (default: the checkpoint's)")
    o.add_argument("--opset", type=int, default=17, metavar="N", help="ONNX opset version (default 17)")
    o.add_argument("--static-batch", action="store_true", help="fix the batch at 1 (default: dynamic)")
    o.add_argument("--no-verify", action="store_true", help="do not compare onnxruntime's outputs with torch's")
    o.add_argument("--atol", type=float, default=1e-4, metavar="TOLERANCE", help="accepted |diff| (default 1e-4)")
    o.add_argument(
        "--rtol",
        type=float,
        default=1e-5,
        metavar="TOLERANCE",
        help="accepted |diff| per unit of |torch's value|, on top of --atol (default 1e-5)",
    )
    o.add_argument("--json", action="store_true", help="print one JSON object")
    add_overwrite_option(o, "the --out file")
    o.set_defaults(run=run_onnx)
    path_roles(o, checkpoint=INPUT, out=OUTPUT)


def _input_shape(model, info: dict, args: argparse.Namespace, source: Path) -> tuple[int, ...]:
    for name in ("height", "width"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise FreespaceInputError(f"--{name} must be >= 1, got {value}")
    fixed = getattr(model.config, "input_shape", None)
    if fixed is not None:
        if len(fixed) == 3:
            for name, value, want in (("height", args.height, fixed[1]), ("width", args.width, fixed[2])):
                if value is not None and value != want:
                    raise FreespaceInputError(
                        f"{info.get('architecture')} takes {fixed[1]} x {fixed[2]} (H x W, its grid); --{name} "
                        f"{value} differs",
                        source,
                    )
        elif args.height is not None or args.width is not None:
            raise FreespaceInputError(f"{info.get('architecture')} has a fixed input {tuple(fixed)}", source)
        return (1, *fixed)
    if (args.height is None) != (args.width is None):
        raise FreespaceInputError("give both --height and --width, or neither")
    if args.height is not None:
        return (1, 3, args.height, args.width)
    size = (info.get("metadata") or {}).get("input_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v >= 1 for v in size)):
        raise FreespaceInputError("the checkpoint records no input size; give --height and --width", source)
    return (1, 3, size[0], size[1])


def run_onnx(args: argparse.Namespace) -> int:
    from freespace.models.checkpoint import load_checkpoint
    from freespace.models.onnx_export import export_onnx

    source = Path(args.checkpoint)
    if not source.exists():
        raise FreespaceInputError("checkpoint not found (a run folder, or its model.json / model.safetensors)", source)
    model, info = load_checkpoint(source)
    shape = _input_shape(model, info, args, source)
    meta = info.get("metadata") or {}
    extra: dict[str, object] = {"checkpoint": str(source)}
    if isinstance(meta.get("scheme"), dict):
        extra["label_scheme"] = meta["scheme"]
    if "input_size" in meta:
        extra["training_input_size"] = meta["input_size"]
    result = export_onnx(
        model,
        args.out,
        shape,
        opset=args.opset,
        dynamic_batch=not args.static_batch,
        metadata=extra,
        verify=not args.no_verify,
        atol=args.atol,
        rtol=args.rtol,
    )
    if args.json:
        print(json.dumps(result.to_dict()))
        return EXIT_OK
    batch = "B" if result.dynamic_batch else str(shape[0])
    dims = ", ".join([batch, *map(str, shape[1:])])
    check = "not verified" if result.max_abs_diff is None else f"onnxruntime max |diff| {result.max_abs_diff:.2g}"
    print(f"{result.architecture}: {result.path} (input {result.input_name!r} ({dims}), opset {result.opset}), {check}")
    return EXIT_OK

"""Can the drivable-space network run at 10 frames/s? Batch-1 DeepLabV3+ eval forward speed on the CPU.

Times, at 640 x 360 (W x H) on ``--threads`` torch threads (2 by default, the target machine's cores):

* the light default, whatever ``SegTrainConfig()``'s model is (the ``deeplabv3plus_light`` variant);
* light variants: MobileNetV2 at widths 0.35 / 0.5 / 0.75 / 1.0 with the paper's 256-channel ASPP and decoder,
  the same with 128 and (from width 0.5) 96 channels, and the light default on a 512 x 288 input; the light
  default again with its BatchNorm folded into the convolutions (what an inference runtime does);
* ResNet-50 at output stride 16 and 8 (the ``deeplabv3plus_heavy`` variant, marked "(heavy)"), and Xception-65 (the
  thesis's backbone, ``configs/drive/xception65_os16.toml``) at output stride 16;
* with ``onnxruntime`` installed, the light default exported by :func:`freespace.models.onnx_export.export_onnx`
  and run by onnxruntime on the same number of threads.

For each: parameters (millions), multiply-accumulates per frame (G, counted once by torch's FlopCounterMode: a
figure the machine's load does not change), the median milliseconds of ``--iters`` forwards after ``--warmup``
untimed ones (under ``torch.inference_mode``), p90, the median process CPU time per forward (``cpu ms``: all
threads together), frames/s of the median, and its ratio to the 10 frames/s target. Each variant is timed in NCHW
and in channels_last memory layout; the faster one is reported (column ``layout``). A variant stops early once it
has spent ``--max-seconds`` and has at least 3 timed forwards (the column ``n`` says how many), so ResNet-50 at
output stride 8 does not take minutes. Untrained weights: speed does not depend on them. Never asserts.

Timings on a shared machine are noisy. While another job keeps a 2-core machine busy, 2 torch threads can run 10
to 30 times slower than on an idle one (every parallel region waits for a thread the OS has descheduled: ``cpu
ms`` about equal to the wall time instead of twice it gives it away), whereas ``--threads 1`` only loses its
share of the core; on an idle machine 2 threads ran about 1.3 times faster than 1. Even idle, a 2-core Intel
Xeon's speed wandered by up to 2x between runs; compare variants within one run, and trust the MAC column across runs.

Usage: ``python benchmarks/bench_drive.py [--threads 2] [--iters 15] [--only x0.5] [--no-heavy] [--no-onnx]
[--json]``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from _timing import timing_parser
from freespace.models.deeplabv3plus import DeepLabV3Plus, DeepLabV3PlusConfig
from freespace.models.variants import variant_config
from freespace.train.segmentation import SegTrainConfig

TARGET_FPS = 10.0
#: (W, H) of the target input.
FULL = (640, 360)
SMALL = (512, 288)


def _light_overrides() -> dict[str, Any]:
    """The light default's architecture fields: ``SegTrainConfig().model``, classes left to the default."""
    model = SegTrainConfig().model
    skip = ("classes", "num_classes")
    return {f.name: getattr(model, f.name) for f in dataclasses.fields(model) if f.name not in skip}


def _mnv2(width: float, channels: int, **extra: Any) -> dict[str, Any]:
    return {
        "backbone": "mobilenetv2",
        "width": width,
        "output_stride": 16,
        "aspp_channels": channels,
        "decoder_channels": channels,
        **extra,
    }


def variants(heavy: bool = True) -> list[tuple[str, dict[str, Any], tuple[int, int]]]:
    """(label, DeepLabV3PlusConfig fields, (W, H)) of every variant timed, light default first."""
    light = _light_overrides()
    out: list[tuple[str, dict[str, Any], tuple[int, int]]] = [
        ("light default", light, FULL),
        ("light default", light, SMALL),
    ]
    for width in (0.35, 0.5, 0.75, 1.0):
        for channels in (256, 128, 96):
            if width == 0.35 and channels == 96:
                continue  # below the width worth having: the paper's head and the 128 lever are enough
            fields = _mnv2(width, channels)
            if DeepLabV3PlusConfig(**fields) != DeepLabV3PlusConfig(**light):  # the light default is timed above
                out.append((f"mnv2 x{width:g} aspp/dec {channels}", fields, FULL))
    if heavy:
        heavy_preset = variant_config("deeplabv3plus_heavy")
        for stride in (16, 8):
            fields = {"backbone": "resnet", "resnet_depth": 50, "output_stride": stride}
            name = f"resnet-50 os{stride}" + (" (heavy)" if DeepLabV3PlusConfig(**fields) == heavy_preset else "")
            out.append((name, fields, FULL))
        out.append(("xception-65 os16", {"backbone": "xception", "xception_depth": 65, "output_stride": 16}, FULL))
    return out


def macs_g(model: torch.nn.Module, x: torch.Tensor) -> float:
    """Multiply-accumulates of one forward, in G (FlopCounterMode counts 2 flops per MAC)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.inference_mode(), counter:
        model(x)
    return counter.get_total_flops() / 2e9


def fold_batchnorm(model: torch.nn.Module) -> torch.nn.Module:
    """An eval-mode copy of ``model`` with every BatchNorm folded into the convolution before it (same outputs up to
    float rounding): what an inference runtime (onnxruntime, TensorRT) does on its own.

    Folded pairs: a Conv2d directly followed by a BatchNorm2d in an ``nn.Sequential``, and ``convN`` / ``bnN``
    attribute pairs (the ResNet blocks); the BatchNorm becomes an ``nn.Identity``.
    """
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if isinstance(module, torch.nn.Sequential):
            for i in range(len(module) - 1):
                conv, bn = module[i], module[i + 1]
                if isinstance(conv, torch.nn.Conv2d) and isinstance(bn, torch.nn.BatchNorm2d):
                    module[i], module[i + 1] = fuse_conv_bn_eval(conv, bn), torch.nn.Identity()
        for name, conv in list(module.named_children()):
            bn = getattr(module, "bn" + name[len("conv") :], None) if name.startswith("conv") else None
            if isinstance(conv, torch.nn.Conv2d) and isinstance(bn, torch.nn.BatchNorm2d):
                setattr(module, name, fuse_conv_bn_eval(conv, bn))
                setattr(module, "bn" + name[len("conv") :], torch.nn.Identity())
    return folded


def time_ms(run: Callable[[], object], iters: int, warmup: int, max_seconds: float) -> tuple[list[float], list[float]]:
    """(wall, process CPU) milliseconds of each of ``iters`` calls of ``run`` after ``warmup`` untimed ones; stops
    after ``max_seconds`` once 3 are timed."""
    for _ in range(warmup):
        run()
    wall: list[float] = []
    cpu: list[float] = []
    start = time.perf_counter()
    for _ in range(iters):
        c0, t0 = time.process_time_ns(), time.perf_counter_ns()
        run()
        wall.append((time.perf_counter_ns() - t0) / 1e6)
        cpu.append((time.process_time_ns() - c0) / 1e6)
        if len(wall) >= 3 and time.perf_counter() - start > max_seconds:
            break
    return wall, cpu


def _summary(times: tuple[list[float], list[float]]) -> dict[str, float]:
    ms, cpu = times
    med = statistics.median(ms)
    p90 = statistics.quantiles(ms, n=10)[-1] if len(ms) > 1 else ms[0]
    return {"median_ms": med, "p90_ms": p90, "fps": 1000.0 / med, "cpu_ms": statistics.median(cpu), "n": len(ms)}


def time_torch(model: torch.nn.Module, x: torch.Tensor, iters: int, warmup: int, max_seconds: float) -> dict:
    """The faster of NCHW and channels_last, as a summary dict with ``layout``."""
    best: dict[str, Any] | None = None
    for layout in ("nchw", "channels_last"):
        fmt = torch.channels_last if layout == "channels_last" else torch.contiguous_format
        m = model.to(memory_format=fmt)
        xi = x.contiguous(memory_format=fmt)
        with torch.inference_mode():
            result = {**_summary(time_ms(lambda m=m, xi=xi: m(xi), iters, warmup, max_seconds)), "layout": layout}
        if best is None or result["median_ms"] < best["median_ms"]:
            best = result
    model.to(memory_format=torch.contiguous_format)
    assert best is not None
    return best


def time_onnx(
    model: DeepLabV3Plus, size: tuple[int, int], threads: int, iters: int, warmup: int, max_seconds: float
) -> dict[str, Any]:
    """onnxruntime (CPU, ``threads`` intra-op threads, graph optimisations on) on the exported light model."""
    import onnxruntime as ort

    from freespace.models.onnx_export import export_onnx

    w, h = size
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "light.onnx"
        info = export_onnx(model, path, (1, 3, h, w), dynamic_batch=False)
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        x = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
        feed = {info.input_name: x}
        result = _summary(time_ms(lambda: session.run(None, feed), iters, warmup, max_seconds))
    return {**result, "layout": "onnxruntime", "max_abs_diff": info.max_abs_diff, "ort_version": ort.__version__}


def main() -> None:
    parser = timing_parser(
        __doc__,
        threads=2,
        iters=15,
        warmup=3,
        threads_help="torch (and onnxruntime) intra-op threads (default 2)",
        iters_help="timed forwards per variant and layout (default 15)",
        warmup_help="untimed forwards first (default 3)",
    )
    parser.add_argument("--max-seconds", type=float, default=15.0, help="per variant and layout (default 15)")
    parser.add_argument("--only", default="", help="time only the variants whose label contains this text")
    parser.add_argument("--no-heavy", action="store_true", help="skip the ResNet-50 and Xception-65 variants")
    parser.add_argument("--no-onnx", action="store_true", help="skip onnxruntime")
    parser.add_argument("--fold-bn", action="store_true", help="fold BatchNorm into the convolutions of every variant")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows: list[dict[str, Any]] = []
    if not args.json:
        print(
            f"DeepLabV3+ batch-1 eval forward, {args.threads} thread(s), median of up to {args.iters} after "
            f"{args.warmup} warm-up; torch {torch.__version__}, {platform.processor() or platform.machine()}; "
            f"target {TARGET_FPS:g} frames/s"
        )
        print(
            f"{'variant':<28}{'input':>9}{'params':>9}{'GMAC':>7}{'layout':>15}{'n':>4}{'median ms':>11}"
            f"{'p90':>8}{'cpu ms':>8}{'frames/s':>10}{'x target':>10}"
        )

    def emit(label: str, size: tuple[int, int], params: float, gmac: float, result: dict[str, Any]) -> None:
        row = {"variant": label, "input": f"{size[0]}x{size[1]}", "params_m": params, "gmac": gmac, **result}
        rows.append(row)
        if not args.json:
            print(
                f"{label:<28}{row['input']:>9}{params:>8.2f}M{gmac:>7.2f}{result['layout']:>15}{result['n']:>4}"
                f"{result['median_ms']:>11.1f}{result['p90_ms']:>8.1f}{result['cpu_ms']:>8.1f}{result['fps']:>10.2f}"
                f"{result['fps'] / TARGET_FPS:>9.2f}x",
                flush=True,
            )

    timing = (args.iters, args.warmup, args.max_seconds)
    for label, fields, size in variants(heavy=not args.no_heavy):
        if args.only not in label:
            continue
        model = DeepLabV3Plus(DeepLabV3PlusConfig(**fields)).eval()
        w, h = size
        x = torch.rand(1, 3, h, w)
        params = sum(p.numel() for p in model.parameters()) / 1e6
        gmac = macs_g(model, x)
        timed = fold_batchnorm(model) if args.fold_bn else model
        emit(label + (", BN folded" if args.fold_bn else ""), size, params, gmac, time_torch(timed, x, *timing))
        if label != "light default" or size != FULL:
            continue
        if not args.fold_bn:
            emit(label + ", BN folded", size, params, gmac, time_torch(fold_batchnorm(model), x, *timing))
        if not args.no_onnx:
            try:
                result = time_onnx(model, size, args.threads, *timing)
            except Exception as exc:  # a benchmark reports what failed and goes on
                if not args.json:
                    print(f"{label + ', onnxruntime':<28} timing failed: {type(exc).__name__}: {exc}")
            else:
                emit(label + ", onnxruntime", size, params, gmac, result)
    if args.json:
        print(json.dumps({"threads": args.threads, "target_fps": TARGET_FPS, "rows": rows}, indent=2))
    else:
        print(
            "(GMAC: multiply-accumulates per frame; layout: the faster memory format; cpu ms: process CPU time per "
            f"forward; x target: frames/s / {TARGET_FPS:g}; untrained weights; a busy machine makes every wall time "
            "longer)"
        )


if __name__ == "__main__":
    main()

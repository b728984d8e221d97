"""``freespace bench cgm``: speed of the CGM kernels against the NumPy reference, measured in the same run.

Inputs are the size of a D435 848x480 frame, in two kinds, since the kernel's speed depends on them: a
scene-like frame (a rendered feed-fence scene: smooth surfaces, D435 noise) and uniform noise (every pixel a
random depth in 0..4 m, so that about half the pixels fall outside the grid at random). Figures are printed,
never asserted: this is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import numpy as np

from freespace.cli import EXIT_OK
from freespace.cli.options import (
    DEFAULT_CELL_DEPTH,
    INPUT,
    INPUT_TREE,
    add_cell_depth_option,
    add_seed_option,
    command_group,
    path_roles,
)

if TYPE_CHECKING:
    import torch

    from freespace.grid import GridSpec
    from freespace.predict.collision import CollisionModel
    from freespace.synth.barn import BarnFrame


def register(sub: argparse._SubParsersAction) -> None:
    bs = command_group(sub, "bench", "benchmarks that print figures", "BENCHMARK")
    c = bs.add_parser("cgm", help="points/s and frames/s of the CGM kernels vs the NumPy reference")
    add_seed_option(c, "seeds the simulated frames (default 0)", default=0)
    c.add_argument(
        "--min-time", type=float, default=0.4, metavar="SECONDS", help="seconds per measurement (default 0.4)"
    )
    c.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    c.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    add_cell_depth_option(c)
    c.set_defaults(run=run_cgm)
    r = bs.add_parser("predict", help="ms per frame of collision prediction (depth -> CGM -> CGMNet), float32 vs int8")
    r.add_argument(
        "--checkpoint",
        metavar="PATH",
        help="a trained CGMNet run (default: the paper's network, untrained weights: speed does not depend on them)",
    )
    r.add_argument(
        "--data",
        metavar="DIR",
        help="a barn data set: also report test accuracy of float32 and int8 (default: speed only)",
    )
    r.add_argument(
        "--frames", type=int, default=20, metavar="N", help="simulated 848x480 frames to cycle through (default 20)"
    )
    r.add_argument("--iters", type=int, default=200, metavar="N", help="timed predictions per variant (default 200)")
    add_seed_option(r, "seeds the simulated frames and untrained weights (default 0)", default=0)
    r.add_argument("--all-cores", action="store_true", help="do not pin to one core and one torch thread")
    r.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    r.set_defaults(run=run_predict)
    path_roles(r, checkpoint=INPUT, data=INPUT_TREE)
    g = bs.add_parser("segment", help="frames/s of a road segmenter on whole frames: torch and ONNX Runtime")
    g.add_argument(
        "--checkpoint", metavar="PATH", help="a segmentation run or checkpoint (default: the shipped drive/default)"
    )
    g.add_argument(
        "--size",
        nargs=2,
        type=int,
        default=(360, 640),
        metavar=("HEIGHT", "WIDTH"),
        help="frame size, pixels (default 360 640)",
    )
    g.add_argument("--threads", type=int, default=2, metavar="N", help="intra-op threads of both runtimes (default 2)")
    g.add_argument("--frames", type=int, default=30, metavar="N", help="timed frames per variant (default 30)")
    g.add_argument("--no-onnx", action="store_true", help="torch only")
    g.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    g.set_defaults(run=run_segment)
    path_roles(g, checkpoint=INPUT)


def best_time(fn: Callable[[], object], min_time: float) -> float:
    """Seconds per call: the best of 3 rounds, each of as many calls as fill ``min_time`` / 3."""
    fn()  # warm up (allocations, code paths)
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(min_time / 3 / one))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def frames(seed: int) -> dict[str, np.ndarray]:
    """z16 depth frames (480, 848): a rendered fence scene with a cow's head, and uniform noise."""
    from freespace.core.camera import PRESETS
    from freespace.synth.depth_camera import D435Config, render_depth
    from freespace.synth.fence import fence_scene
    from freespace.synth.raycast import render_scene

    intr = PRESETS["d435-848x480"]
    rng = np.random.default_rng(seed)
    scene = render_depth(render_scene(fence_scene(seed, head=True), intr), D435Config(), rng)
    noise = rng.integers(0, 4000, size=(intr.height, intr.width), dtype=np.uint16)
    return {"scene-like": scene, "uniform noise": noise}


def measure(seed: int, min_time: float, cell_depth: str = "mean") -> dict:
    from freespace.core.camera import PRESETS
    from freespace.grid import GridSpec, collision_grid_map, depth_to_cgm
    from freespace.grid.reference import reference_depth_points

    intr = PRESETS["d435-848x480"]
    spec = GridSpec(cell_depth=cell_depth)
    rows = []
    for kind, depth in frames(seed).items():
        # The cloud of the same frame, every pixel a point (invalid pixels as NaN rows), float32 as sensors give.
        n = depth.size
        pts = np.full((n, 3), np.nan, dtype=np.float32)
        valid = depth.reshape(-1) != 0
        pts[valid] = reference_depth_points(depth, intr, 0.001).astype(np.float32)
        t_ref = best_time(lambda p=pts: collision_grid_map(p, spec, backend="reference"), min_time)
        t_nat = best_time(lambda p=pts: collision_grid_map(p, spec, backend="native"), min_time)
        d_ref = best_time(lambda d=depth: depth_to_cgm(d, intr, spec, backend="reference"), min_time)
        d_nat = best_time(lambda d=depth: depth_to_cgm(d, intr, spec, backend="native"), min_time)
        rows.append(
            {
                "input": kind,
                "points": n,
                "points_in_grid": int(collision_grid_map(pts)[0].sum()),
                "reference_points_per_s": n / t_ref,
                "native_points_per_s": n / t_nat,
                "points_ratio": t_ref / t_nat,
                "reference_depth_fps": 1 / d_ref,
                "native_depth_fps": 1 / d_nat,
                "depth_ratio": d_ref / d_nat,
            }
        )
    return {"frame": f"{intr.width}x{intr.height}", "cell_depth": cell_depth, "rows": rows}


@contextlib.contextmanager
def _one_core(all_cores: bool, torch_threads: bool = False) -> Iterator[int | None]:
    """Pin the process to its lowest CPU (and torch to one thread with ``torch_threads``) while the block runs,
    and put both back after it: a command run from Python leaves its caller (and the processes it starts later)
    as they were. Yields the CPU, or None when ``all_cores`` or the OS cannot pin."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_setaffinity") and not all_cores else None
    pinned = None if cpus is None else min(cpus)
    threads = None
    try:
        if pinned is not None:
            os.sched_setaffinity(0, {pinned})
        if torch_threads and not all_cores:
            import torch

            threads = torch.get_num_threads()
            torch.set_num_threads(1)
        yield pinned
    finally:
        if cpus is not None:
            os.sched_setaffinity(0, cpus)
        if threads is not None:
            import torch

            torch.set_num_threads(threads)


def run_cgm(args: argparse.Namespace) -> int:
    with _one_core(args.all_cores) as pinned:
        result = measure(args.seed, args.min_time, args.cell_depth or DEFAULT_CELL_DEPTH)
    result["pinned_cpu"] = pinned
    if args.json:
        print(json.dumps(result))
        return EXIT_OK
    where = f"one core (CPU {pinned})" if pinned is not None else "all cores"
    print(
        f"freespace bench cgm: {result['frame']} frames, channel 1 the {result['cell_depth']} z, {where}, "
        "best of 3 rounds"
    )
    print(f"{'input':<16}{'path':<20}{'reference':>16}{'native':>16}{'ratio':>9}")
    for r in result["rows"]:
        print(
            f"{r['input']:<16}{'cloud -> CGM':<20}{r['reference_points_per_s'] / 1e6:>11.1f} Mp/s"
            f"{r['native_points_per_s'] / 1e6:>11.1f} Mp/s{r['points_ratio']:>8.1f}x"
        )
        print(
            f"{'':<16}{'z16 depth -> CGM':<20}{r['reference_depth_fps']:>12.0f} fps"
            f"{r['native_depth_fps']:>12.0f} fps{r['depth_ratio']:>8.1f}x"
        )
    return EXIT_OK


def _percentiles_ms(times_s: list[float]) -> dict[str, float]:
    ms = np.sort(np.asarray(times_s)) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p10_ms": float(np.percentile(ms, 10)),
        "p90_ms": float(np.percentile(ms, 90)),
    }


class _OrtNet:
    """An onnxruntime session that reads and returns torch tensors, like the module it was exported from.

    A fence-plane CGMNet's graph has a second input; ``side`` computes it from the CGMs (the model's
    ``side_input``: the plane fit, timed with the rest as it is part of every prediction).
    """

    def __init__(self, path: str, side: Callable[[torch.Tensor], torch.Tensor | None] | None = None) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
        self.names = [i.name for i in self.session.get_inputs()]
        self.side = side

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        import torch

        from freespace.core.errors import FreespaceInputError

        feed = {self.names[0]: x.numpy()}
        if len(self.names) > 1:
            if self.side is None:
                raise FreespaceInputError(f"the ONNX graph takes {self.names}; no side input was given")
            feed[self.names[1]] = self.side(x).numpy()
        return torch.from_numpy(self.session.run(None, feed)[0])


def _onnxruntime_variants(net: torch.nn.Module, tmp_dir: str) -> dict:
    """CGMNet through onnxruntime, float32 and dynamically quantized int8; none when onnx is not installed."""
    try:
        from onnxruntime.quantization import QuantType, quantize_dynamic

        from freespace.models.onnx_export import export_onnx
    except ImportError:
        return {}
    import logging
    import warnings

    f32 = os.path.join(tmp_dir, "cgmnet.onnx")
    i8 = os.path.join(tmp_dir, "cgmnet.int8.onnx")
    export_onnx(net, f32)
    logging.getLogger("root").setLevel(logging.ERROR)  # the quantizer's advice to pre-process
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        quantize_dynamic(f32, i8, weight_type=QuantType.QInt8)
    side = getattr(net, "side_input", None)
    return {"onnxruntime float32": _OrtNet(f32, side), "onnxruntime int8": _OrtNet(i8, side)}


def measure_predict(
    checkpoint: str | None, data: str | None, n_frames: int, iters: int, seed: int, tmp_dir: str
) -> dict:
    """Per-frame latency of z16 depth (480, 848) -> CGM (native) -> CGMNet -> P(collision), per variant.

    Variants: torch float32, torch dynamic int8 (``quantize_dynamic_int8``), when onnxruntime is installed
    the network exported to ONNX, float32 and dynamically quantized int8 (one intra-op thread), and the C++
    batch-1 kernel (:class:`~freespace.models.NativeCGMNet`) with FC 1 in float32 and, for the paper's head, in
    int8. Each row also
    gives the FC 1 weight rows the native kernel read per frame (median), of the features entering FC 1. Frames are
    simulated D435 barn frames (both classes). With ``data``, every variant is also evaluated on the data set's
    test split (accuracy, and how often each disagrees with torch float32).
    """
    import torch

    from freespace.core.errors import FreespaceInputError
    from freespace.models import NativeCGMNet, quantize_dynamic_int8
    from freespace.synth.barn import BarnConfig, barn_frame

    if n_frames < 1 or iters < 1:
        raise FreespaceInputError("--frames and --iters must be >= 1")
    model = _bench_model(checkpoint, seed)
    config = BarnConfig(label_region=model.spec)
    shots = [barn_frame(seed * 1_000_003 + i, collision=bool(i % 2), config=config) for i in range(n_frames)]
    variants = {"float32": model.net.eval(), "int8": quantize_dynamic_int8(model.net)}
    variants.update(_onnxruntime_variants(model.net, tmp_dir))
    variants["native float32"] = NativeCGMNet(model.net, weights="float32")
    if model.net.config.head == "fc":  # int8 quantises the paper head's large FC 1; the pool head's is small
        variants["native int8"] = NativeCGMNet(model.net, weights="int8")
    with torch.inference_mode():
        rows = [_time_variant(name, net, shots, model.spec, iters) for name, net in variants.items()]
    intr = shots[0].camera.intrinsics
    result: dict = {
        "frame": f"{intr.width}x{intr.height}",
        "rows": rows,
        "checkpoint": checkpoint,
        "torch_threads": torch.get_num_threads(),
    }
    if data:
        _score_variants(result, variants, model, data)
    return result


def _bench_model(checkpoint: str | None, seed: int) -> CollisionModel:
    """The CGMNet to time: the checkpoint's (a CGMNet run), else the paper's network with weights seeded by
    ``seed`` (speed does not depend on them)."""
    import torch

    from freespace.core.errors import FreespaceInputError
    from freespace.models import CGMNet, CGMNetConfig
    from freespace.predict.collision import CollisionModel, load_collision_model

    if checkpoint:
        model = load_collision_model(checkpoint)
        if model.kind != "cgmnet":
            raise FreespaceInputError(f"bench predict times CGMNet; this checkpoint is a {model.kind}", checkpoint)
        return model
    torch.manual_seed(seed)
    net = CGMNet(CGMNetConfig()).eval()
    return CollisionModel("cgmnet", net.config.grid, net=net)


def _time_variant(
    name: str, net: Callable[[torch.Tensor], torch.Tensor], shots: list[BarnFrame], spec: GridSpec, iters: int
) -> dict:
    """One variant's row: per-frame milliseconds of the CGM build and of the whole prediction over ``iters``
    predictions cycling through ``shots`` (after five warm-up ones), and for the native kernel the FC 1 weight
    rows it read per frame (median) of its features."""
    import torch

    from freespace.grid import depth_to_cgm
    from freespace.models import NativeCGMNet

    intr, scale = shots[0].camera.intrinsics, shots[0].camera.depth_scale

    def classify(cgm: np.ndarray) -> float:
        if isinstance(net, NativeCGMNet):  # numpy in and out, one map, as collision predict calls it
            return float(net.predict_proba(cgm)[1])
        return float(torch.softmax(net(torch.from_numpy(cgm)[None]), dim=1)[0, 1])

    def predict(depth: np.ndarray) -> float:
        return classify(depth_to_cgm(depth, intr, depth_scale=scale, spec=spec))

    n_frames = len(shots)
    for shot in shots[: min(5, n_frames)]:  # warm up
        predict(shot.depth)
    build, total = [], []
    for i in range(iters):
        depth = shots[i % n_frames].depth
        t0 = time.perf_counter()
        cgm = depth_to_cgm(depth, intr, depth_scale=scale, spec=spec)
        t1 = time.perf_counter()
        classify(cgm)
        t2 = time.perf_counter()
        build.append(t1 - t0)
        total.append(t2 - t0)
    row = {"variant": name, "cgm_build": _percentiles_ms(build), "total": _percentiles_ms(total)}
    if isinstance(net, NativeCGMNet) and net.config.head == "fc":  # the pool head's small FC 1 reads every row
        rows_read = []
        for shot in shots:
            net.logits(depth_to_cgm(shot.depth, intr, depth_scale=scale, spec=spec))
            rows_read.append(net.rows_read)
        row["fc1_rows_read"] = float(np.median(rows_read))
        row["fc1_rows"] = net.feature_count
    return row


def _score_variants(
    result: dict, variants: dict[str, Callable[[torch.Tensor], torch.Tensor]], model: CollisionModel, data: str
) -> None:
    """Add each variant's accuracy on the barn data set ``data``'s test split to its row of ``result``, and how
    often it disagrees with torch float32."""
    import torch

    from freespace.io.barn import load_barn_dataset

    split = load_barn_dataset(data).test
    x = torch.from_numpy(np.ascontiguousarray(model.inputs_from_split(split), dtype=np.float32))
    y = np.asarray(split.labels, dtype=np.int64)
    preds = {}
    with torch.inference_mode():
        for name, net in variants.items():
            preds[name] = torch.cat([net(x[i : i + 128]).argmax(1) for i in range(0, len(x), 128)]).numpy()
    for row in result["rows"]:
        row["test_accuracy"] = float((preds[row["variant"]] == y).mean())
    result["test_frames"] = len(y)
    result["int8_disagreements"] = int((preds["int8"] != preds["float32"]).sum())
    for row in result["rows"]:
        row["disagreements"] = int((preds[row["variant"]] != preds["float32"]).sum())


def run_predict(args: argparse.Namespace) -> int:
    import tempfile

    with (
        _one_core(args.all_cores, torch_threads=True) as pinned,
        tempfile.TemporaryDirectory(prefix="freespace-bench-") as tmp,
    ):
        result = measure_predict(args.checkpoint, args.data, args.frames, args.iters, args.seed, tmp)
    result["pinned_cpu"] = pinned
    if args.json:
        print(json.dumps(result))
        return EXIT_OK
    where = (
        f"one core (CPU {pinned}), {result['torch_threads']} torch thread(s)"
        if pinned is not None
        else f"all cores, {result['torch_threads']} torch thread(s)"
    )
    weights = result["checkpoint"] or "untrained paper CGMNet"
    print(f"freespace bench predict: {result['frame']} z16 depth -> CGM -> CGMNet ({weights}), {where}, batch 1")
    print(
        f"{'variant':<22}{'CGM build':>12}{'total median':>15}{'p10':>9}{'p90':>9}{'test accuracy':>15}{'differs':>9}"
    )
    f32 = result["rows"][0]["total"]["median_ms"]
    for r in result["rows"]:
        acc = f"{100 * r['test_accuracy']:.1f} %" if "test_accuracy" in r else "-"
        differs = str(r["disagreements"]) if "disagreements" in r else "-"
        print(
            f"{r['variant']:<22}{r['cgm_build']['median_ms']:>9.2f} ms{r['total']['median_ms']:>12.2f} ms"
            f"{r['total']['p10_ms']:>9.2f}{r['total']['p90_ms']:>9.2f}{acc:>15}{differs:>9}"
        )
    print("(differs: test frames whose label differs from torch float32's)" if "test_frames" in result else "")
    for r in result["rows"]:
        if "fc1_rows_read" in r:
            print(
                f"{r['variant']}: FC 1 read {r['fc1_rows_read']:.0f} of {r['fc1_rows']} weight rows a frame (median; "
                "the rest equal the empty map's features)"
            )
    for r in result["rows"]:
        ms = r["total"]["median_ms"]
        print(f"{r['variant']}: {f32 / ms:.2f}x the speed of torch float32 ({ms:.2f} ms against {f32:.2f} ms a frame)")
    return EXIT_OK


def run_segment(args: argparse.Namespace) -> int:
    from freespace.core.errors import FreespaceInputError
    from freespace.eval.speed import segmentation_speed
    from freespace.models.variants import DEFAULT_SEGMENTER, pretrained_path
    from freespace.predict.segmentation import load_segmenter

    if args.threads < 1 or args.frames < 1:
        raise FreespaceInputError(f"--threads and --frames must be >= 1, got {args.threads} and {args.frames}")
    checkpoint = args.checkpoint or pretrained_path(DEFAULT_SEGMENTER)
    segmenter = load_segmenter(checkpoint)
    result = segmentation_speed(
        segmenter, tuple(args.size), threads=args.threads, frames=args.frames, onnx=not args.no_onnx
    )
    result["checkpoint"] = str(checkpoint)
    result["cpu"] = _cpu_name()
    if args.json:
        print(json.dumps(result))
        return EXIT_OK
    h, w = result["frame_size"]
    size = result["input_size"]
    inside = "its own size" if size is None else f"{size[0]} x {size[1]}"
    print(
        f"freespace bench segment: {checkpoint}, {w} x {h} frames (model input {inside}), "
        f"{result['threads']} thread(s), batch 1, on {result['cpu']}"
    )
    base = result["variants"]["torch"]["median_ms"]
    for name, v in result["variants"].items():
        print(
            f"{name:<12}{v['median_ms']:>8.1f} ms median ({v['p90_ms']:.1f} p90), {v['fps']:>6.1f} frames/s, "
            f"{base / v['median_ms']:.2f}x torch"
        )
    return EXIT_OK


def _cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (Linux), else the platform's processor string."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()

"""Batch-1 DeepLabV3+ eval forward speed on the CPU, frames per second at 640 x 360, per backbone and stride.

Prints, for MobileNetV2 at widths 0.5, 0.75, 1.0 and output strides 16 and 8, and for ResNet-18 and -50 at output
stride 16: parameters (millions), median / p10 / p90 milliseconds per forward and the median's frames per second;
never asserts. Untrained weights (speed does not depend on them). Usage:
``python benchmarks/bench_deeplab.py [--threads 2] [--iters 20] [--size 640x360] [--only mobilenetv2]``.
"""

from __future__ import annotations

import platform

import torch

from _timing import forward_times_ms, median_p10_p90, timing_parser
from freespace.models import create_model

#: (label, config overrides) of the variants timed.
VARIANTS: tuple[tuple[str, dict], ...] = (
    ("mobilenetv2 x0.5  os16", {"backbone": "mobilenetv2", "width": 0.5, "output_stride": 16}),
    ("mobilenetv2 x0.75 os16", {"backbone": "mobilenetv2", "width": 0.75, "output_stride": 16}),
    ("mobilenetv2 x1.0  os16", {"backbone": "mobilenetv2", "width": 1.0, "output_stride": 16}),
    ("mobilenetv2 x0.5  os8", {"backbone": "mobilenetv2", "width": 0.5, "output_stride": 8}),
    ("mobilenetv2 x1.0  os8", {"backbone": "mobilenetv2", "width": 1.0, "output_stride": 8}),
    ("resnet-18 os16", {"backbone": "resnet", "resnet_depth": 18, "output_stride": 16}),
    ("resnet-50 os16", {"backbone": "resnet", "resnet_depth": 50, "output_stride": 16}),
)


def main() -> None:
    parser = timing_parser(__doc__, threads=2, iters=20, warmup=3)
    parser.add_argument("--size", default="640x360", help="W x H of the input image (default 640x360)")
    parser.add_argument("--only", default="", help="time only the variants whose label contains this text")
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    x = torch.rand(1, 3, h, w)
    print(
        f"DeepLabV3+ batch-1 eval forward, {w}x{h}, {args.threads} thread(s), {args.iters} iterations, "
        f"torch {torch.__version__}, {platform.processor() or platform.machine()}"
    )
    print(f"{'variant':<24}{'params':>10}{'median ms':>12}{'p10':>9}{'p90':>9}{'frames/s':>10}")
    for label, overrides in VARIANTS:
        if args.only not in label:
            continue
        model = create_model("deeplabv3plus", **overrides).eval()
        params = sum(p.numel() for p in model.parameters()) / 1e6
        med, p10, p90 = median_p10_p90(forward_times_ms(model, x, args.iters, args.warmup))
        print(f"{label:<24}{params:>9.2f}M{med:>12.1f}{p10:>9.1f}{p90:>9.1f}{1000 / med:>10.2f}")


if __name__ == "__main__":
    main()

"""Batch-1 CGMNet forward latency on the CPU, float32 against dynamic int8 (``quantize_dynamic_int8``).

Prints median / p10 / p90 milliseconds per forward and their ratio, never asserts. The paper's network is
bound by reading FC 1024's 33.9 M weights (135.7 MB float32, 33.9 MB int8); the convolutions are timed alone
too, to show that split. Usage: ``python benchmarks/bench_cgmnet.py [--threads 1] [--iters 200]``.
"""

from __future__ import annotations

import platform

import torch

from _timing import forward_times_ms, median_p10_p90, timing_parser
from freespace.models import CGMNet, CGMNetConfig, quantize_dynamic_int8


def _cgms(n: int, h: int, w: int) -> torch.Tensor:
    """(n, 2, h, w) CGM-like maps: 30 % of cells hit by 1..60 points at 0.3..2 m (content does not change speed)."""
    hit = torch.rand(n, h, w) < 0.3
    return torch.stack([torch.randint(1, 61, (n, h, w)).float() * hit, (0.3 + 1.7 * torch.rand(n, h, w)) * hit], 1)


def _convs(model: CGMNet):
    def run(x: torch.Tensor) -> torch.Tensor:
        x = model.normalize(x).contiguous(memory_format=torch.channels_last)  # as CGMNet.forward
        x = model.pool(torch.relu(model.conv1(x)))
        return model.pool(torch.relu(model.conv2(x)))

    return run


def main() -> None:
    parser = timing_parser(__doc__, threads=1, iters=200, warmup=20)
    parser.add_argument("--batch", type=int, default=1, help="CGMs per forward")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    model = CGMNet(CGMNetConfig()).eval()
    int8 = quantize_dynamic_int8(model)
    c, h, w = model.config.input_shape
    x = _cgms(args.batch, h, w)

    fc_mb = model.fc1.weight.numel() * 4 / 1e6
    print(
        f"CGMNet {c}x{h}x{w}, batch {args.batch}, {args.threads} thread(s), torch {torch.__version__}, "
        f"{platform.processor() or platform.machine()}, quantized engine {torch.backends.quantized.engine}"
    )
    print(f"FC 1024 weights: {model.fc1.weight.numel() / 1e6:.1f} M = {fc_mb:.1f} MB float32, {fc_mb / 4:.1f} MB int8")
    results = {}
    # Interleave two rounds so that a drifting clock or a noisy neighbour shows up as a round-to-round spread.
    for round_ in (1, 2):
        for name, fn in (("float32", model), ("int8", int8), ("convs only", _convs(model))):
            med, p10, p90 = median_p10_p90(forward_times_ms(fn, x, args.iters, args.warmup))
            results.setdefault(name, []).append(med)
            print(f"round {round_} {name:>10}: median {med:6.2f} ms  (p10 {p10:6.2f}, p90 {p90:6.2f})")
    f32, i8, conv = (min(results[k]) for k in ("float32", "int8", "convs only"))
    print(f"best-round medians: float32 {f32:.2f} ms, int8 {i8:.2f} ms, convs alone {conv:.2f} ms")
    print(
        f"speed-up float32 / int8: {f32 / i8:.2f}x; FC part float32 ~{f32 - conv:.2f} ms, int8 ~{i8 - conv:.2f} ms "
        f"({fc_mb / max(f32 - conv, 1e-9):.1f} GB/s effective weight read in float32)"
    )

    with torch.inference_mode():
        xs = _cgms(64, h, w)
        a, b = model(xs), int8(xs)
    same = int((a.argmax(1) == b.argmax(1)).sum())
    print(
        f"int8 vs float32 on 64 random CGMs (untrained weights): max |logit diff| {float((a - b).abs().max()):.4f} "
        f"(logits {float(a.min()):.3f}..{float(a.max()):.3f}), same argmax {same}/64"
    )


if __name__ == "__main__":
    main()

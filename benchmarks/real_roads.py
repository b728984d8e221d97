"""Real roads, per source: binary drivable IoU on CamVid val, IDD-Lite val and the real BDD100K frames, beside the
simulated 4-class mIoU, for one or more segmenters; pictures of each source's worst frames.

Every source is scored as ``freespace drive eval`` scores it (one plain pass at the model's input size, unless
``--flip-average``). What "drivable" means differs by source, and the table says which:

* BDD100K (``bdd100k/``, 7 frames of its train split, never trained on by the shipped models): the official
  drivable maps, direct + alternative, the area this car may drive (its hood and divided carriageways are not);
* CamVid val (101 frames) and IDD-Lite val (204): their road surface ("road" / "drivable"), partial labels;
  obstacle IoU against every vehicle and person they label (BDD's obstacle is only one on the drivable area:
  parked cars beside the road are background to the model, so this figure stays well below 1 by definition);
* a simulated set (``--sim DIR``, its val split): the 4-class mIoU (background, ego lane, other lanes, obstacle).

Usage::

    python benchmarks/real_roads.py --checkpoint weights/drive/default weights/drive/w1_320 \\
        [--shared ../shared/data] [--sim segtest] [--figures DIR] [--worst 3] [--json PATH] [--threads 2]

Cameras of other aspect ratios (``--band 3.3``): each real source is scored again on a horizontal band of every
frame whose width is 3.3 times its height (KITTI's 1242 x 375), its bottom 85 % down the frame (the hood of a
BDD100K frame stays out, the road ahead in). The model's fixed input size shows such a frame stretched, as it
shows a wide camera's; the row's ``band`` cells give that score beside the whole frames'.

Prints one markdown table, a row per checkpoint; never asserts. About 30 s a checkpoint on 2 cores (more with
``--sim`` or the flip).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError
from freespace.drive.datasets import RoadDataset, load_road_dataset
from freespace.drive.labels import overlay
from freespace.eval.segmentation import SegEvalResult, evaluate_segmentation, evaluation_scheme
from freespace.io.images import png_bytes
from freespace.predict.segmentation import load_segmenter, segment_image

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: name -> (folder under shared/data, format, split, what its "drivable" is)
REAL_SOURCES: dict[str, tuple[str, str, str, str]] = {
    "bdd100k": ("bdd100k", "bdd100k", "train", "drivable area (direct + alternative)"),
    "camvid": ("camvid", "camvid", "val", "road"),
    "idd": ("idd-lite", "idd", "val", "drivable (road surface)"),
}


def write_file(path: Path, data: bytes) -> None:
    """``data`` into ``path`` under a temporary name, then renamed (folders created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        Path(tmp).write_bytes(data)


def pct(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


#: Where a ``--band`` ends, as a share of the frame's height from the top.
BAND_BOTTOM = 0.85


class Banded:
    """A road data set whose frames (image, labels, source ids) are cut to a horizontal band of width / height
    ``aspect``, its bottom :data:`BAND_BOTTOM` down the frame (the whole height where the frame is wider)."""

    def __init__(self, data: RoadDataset, aspect: float) -> None:
        self.data, self.aspect, self.scheme = data, aspect, data.scheme

    def __len__(self) -> int:
        return len(self.data)

    def rows(self, h: int, w: int) -> tuple[int, int]:
        """(first, end) rows of the band of an (h, w) frame."""
        tall = min(h, max(1, round(w / self.aspect)))
        end = max(tall, min(h, round(BAND_BOTTOM * h)))
        return end - tall, end

    def __getitem__(self, index: int):
        sample = self.data[index]
        top, end = self.rows(*sample.labels.shape)
        cut = {"image": sample.image[top:end], "labels": sample.labels[top:end]}
        if sample.source_ids is not None:
            cut["source_ids"] = sample.source_ids[top:end]
        return dataclasses.replace(sample, **cut)


def worst_pictures(segmenter, data: RoadDataset, result: SegEvalResult, out: Path, worst: int, tag: str) -> None:
    """Labels | prediction over the image for the ``worst`` frames by binary drivable IoU."""
    scored = sorted((v, k) for k, v in result.frame_binary_iou.items() if not math.isnan(v))
    names = {k for _, k in scored[:worst]}
    for i in range(len(data)):
        sample = data[i]
        if sample.name not in names:
            continue
        pred = segment_image(segmenter.model, sample.image, segmenter.input_size, segmenter.flip_average)
        picture = np.concatenate(
            [overlay(sample.image, sample.labels, data.scheme), overlay(sample.image, pred, segmenter.scheme)], axis=1
        )
        iou = result.frame_binary_iou[sample.name]
        write_file(out / f"{tag}_{sample.name}_iou{round(100 * iou)}.png", png_bytes(picture))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, nargs="+", help="segmentation run folders or checkpoints")
    parser.add_argument("--shared", default=str(SHARED), help="the real sample data (default ../shared/data)")
    parser.add_argument("--sim", help="a simulated data set (BDD100K layout) whose val split gives the 4-class mIoU")
    parser.add_argument("--sources", nargs="+", default=list(REAL_SOURCES), choices=list(REAL_SOURCES))
    parser.add_argument("--flip-average", action="store_true", help="average each frame with its mirror")
    parser.add_argument("--figures", help="write each source's worst frames here (labels | prediction)")
    parser.add_argument("--worst", type=int, default=3, help="pictures per source (default 3)")
    parser.add_argument("--limit", type=int, help="only the first N frames of each source")
    parser.add_argument("--json", help="also write the figures as JSON here")
    parser.add_argument("--threads", type=int, help="torch CPU threads")
    parser.add_argument(
        "--band", type=float, metavar="ASPECT", help="also score a band of width / height ASPECT of every frame"
    )
    args = parser.parse_args(argv)
    if args.band is not None and not 0.5 <= args.band <= 10:
        parser.error(f"--band must be a width / height between 0.5 and 10, got {args.band}")
    try:
        import torch

        if args.threads:
            torch.set_num_threads(args.threads)
        shared = Path(args.shared)
        rows, report = [], {}
        for ckpt in args.checkpoint:
            segmenter = load_segmenter(ckpt, flip_average=args.flip_average)
            scheme = evaluation_scheme(segmenter.scheme)
            figures: dict[str, dict] = {}
            for name in args.sources:
                folder, fmt, split, _ = REAL_SOURCES[name]
                data = load_road_dataset(shared / folder, fmt, split, scheme)
                result = evaluate_segmentation(segmenter, data, limit=args.limit)
                figures[name] = {
                    "frames": result.frames,
                    "binary_drivable_iou": result.binary_drivable_iou,
                    "obstacle_iou": None if result.obstacle is None else float(result.obstacle.iou()[1]),
                    "frames_per_second": result.frames_per_second,
                    "worst": sorted((round(v, 4), k) for k, v in result.frame_binary_iou.items() if not math.isnan(v))[
                        : args.worst
                    ],
                }
                if args.figures:
                    tag = f"{Path(ckpt).name}_{name}"
                    worst_pictures(segmenter, data, result, Path(args.figures), args.worst, tag)
                line = f"{ckpt}: {name} {pct(result.binary_drivable_iou)} %"
                if args.band is not None:
                    banded = evaluate_segmentation(segmenter, Banded(data, args.band), limit=args.limit)
                    figures[name]["band"] = {"aspect": args.band, "binary_drivable_iou": banded.binary_drivable_iou}
                    line += f", band {args.band:g}:1 {pct(banded.binary_drivable_iou)} %"
                print(line, file=sys.stderr, flush=True)
            if args.sim:
                data = load_road_dataset(args.sim, "bdd100k", "val", scheme)
                result = evaluate_segmentation(segmenter, data, limit=args.limit)
                figures["sim"] = {"frames": result.frames, "miou": result.miou, "iou": result.to_dict()["iou"]}
            report[ckpt] = figures
            rows.append((ckpt, figures))
        header = ["checkpoint", *(f"{n} ({REAL_SOURCES[n][3]}), {REAL_SOURCES[n][2]}" for n in args.sources)]
        if args.band is not None:
            header += [f"{n}, band {args.band:g}:1" for n in args.sources]
        header += ["CamVid / IDD obstacle IoU"] + (["simulated 4-class mIoU"] if args.sim else [])
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" + "---:|" * (len(header) - 1))
        for ckpt, f in rows:
            cells = [f"{pct(f[n]['binary_drivable_iou'])} %" for n in args.sources]
            if args.band is not None:
                cells += [f"{pct(f[n]['band']['binary_drivable_iou'])} %" for n in args.sources]
            obstacle = [pct(f[n]["obstacle_iou"]) for n in ("camvid", "idd") if n in f]
            cells.append(" / ".join(obstacle) + " %" if obstacle else "n/a")
            if args.sim:
                cells.append(f"{pct(f['sim']['miou'])} %")
            print(f"| `{ckpt}` | " + " | ".join(cells) + " |")
        if args.json:
            write_file(Path(args.json), (json.dumps(report, indent=2, default=float) + "\n").encode())
    except FreespaceInputError as exc:
        print(f"real_roads: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

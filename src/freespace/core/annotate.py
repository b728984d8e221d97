"""Words on pictures: labels that never overlap, legends, panel titles and colour bars, drawn with Pillow.

Everything here works on RGB pictures (``(H, W, 3)`` uint8 arrays or Pillow images) in pixels, x right, y down.
A :data:`Box` is ``(left, top, right, bottom)`` with right and bottom exclusive, so a box of one pixel at (3, 5)
is ``(3, 5, 4, 6)``. Drawing is Pillow only (no matplotlib), fast enough to annotate every frame of a video.

Labels are placed, not just drawn: a :class:`Placer` holds the boxes already drawn in a picture, and each new
label takes the first of its candidate positions that lies inside the picture and keeps a gap to all of them, or
is left out.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from freespace.core.errors import FreespaceInputError

#: (left, top, right, bottom) pixels; right and bottom exclusive.
Box = tuple[int, int, int, int]
RGB = tuple[int, int, int]
Scale = Literal["linear", "log"]

#: Text colour and the translucent backing behind labels drawn over a picture (RGBA).
TEXT_COLOUR: RGB = (255, 255, 255)
BACKING: tuple[int, int, int, int] = (0, 0, 0, 170)
#: Colours of the strips added beside a picture (titles, colour bars).
STRIP_COLOUR: RGB = (255, 255, 255)
STRIP_TEXT: RGB = (0, 0, 0)
#: Padding around a label's text inside its backing, pixels.
PAD = 2


@functools.lru_cache(maxsize=32)
def font(size_px: int) -> Any:
    """Pillow's default font at ``size_px`` pixels (cached; Pillow < 10.1: its fixed bitmap font)."""
    try:
        return ImageFont.load_default(size=int(size_px))
    except TypeError:  # pragma: no cover - Pillow < 10.1
        return ImageFont.load_default()


def font_size(height_px: int) -> int:
    """A font size that reads on a picture ``height_px`` tall: 1/40 of it, at least 10 pixels."""
    return max(10, int(height_px) // 40)


def overlaps(a: Box, b: Box, gap: int = 0) -> bool:
    """Whether boxes ``a`` and ``b`` come closer than ``gap`` pixels (0: share a pixel)."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


@functools.lru_cache(maxsize=1024)
def text_size(text: str, font_px: int) -> tuple[int, int, int, int]:
    """``(left, top, right, bottom)`` of ``text`` drawn at (0, 0) in :func:`font` ``font_px``, pixels."""
    return tuple(round(v) for v in font(font_px).getbbox(text))  # type: ignore[return-value]


def label_box(x: int, y: int, text: str, font_px: int, pad: int = PAD) -> Box:
    """The box a label drawn with its text origin at (x, y) covers, backing included."""
    left, top, right, bottom = text_size(text, font_px)
    return (x + left - pad, y + top - pad, x + right + pad, y + bottom + pad)


@dataclass
class Placer:
    """The boxes drawn in a picture ``width`` x ``height``; a new box is free when it lies inside the picture
    and keeps ``gap`` pixels to each of them.

    Attributes:
        width, height: the picture's size, pixels.
        gap: the least distance between two boxes, pixels.
        boxes: the boxes taken, in the order they were.
    """

    width: int
    height: int
    gap: int = 2
    boxes: list[Box] = field(default_factory=list)

    def inside(self, box: Box) -> bool:
        """Whether ``box`` lies in the picture."""
        return box[0] >= 0 and box[1] >= 0 and box[2] <= self.width and box[3] <= self.height

    def free(self, box: Box) -> bool:
        """Whether ``box`` lies in the picture and keeps the gap to every box taken."""
        return self.inside(box) and not any(overlaps(box, b, self.gap) for b in self.boxes)

    def take(self, box: Box) -> Box:
        """Record ``box`` as drawn (whether it was free or not); returns it."""
        self.boxes.append(box)
        return box

    def place(self, candidates: Iterable[Box]) -> Box | None:
        """Take the first free box of ``candidates``; None when none is."""
        for box in candidates:
            if self.free(box):
                return self.take(box)
        return None


def draw_label(
    draw: ImageDraw.ImageDraw,
    box: Box,
    text: str,
    font_px: int,
    *,
    fill: RGB = TEXT_COLOUR,
    backing: tuple[int, int, int, int] | None = BACKING,
    pad: int = PAD,
) -> None:
    """Draw ``text`` in ``box`` (a :func:`label_box`), over a translucent backing so it reads on any picture.

    ``draw`` must be an ``ImageDraw.Draw(image, "RGBA")`` for the backing to blend.
    """
    if backing is not None:
        draw.rectangle((box[0], box[1], box[2] - 1, box[3] - 1), fill=backing)
    left, top, _, _ = text_size(text, font_px)
    draw.text((box[0] + pad - left, box[1] + pad - top), text, fill=fill, font=font(font_px))


# --------------------------------------------------------------------------------------------------- legends


@dataclass(frozen=True)
class LegendEntry:
    """One line of a legend: a colour and what it means.

    Attributes:
        name: what the colour shows ("ego lane", "free-space boundary").
        colour: RGB 0..255.
        mark: ``"patch"`` (a filled square: an area of that colour) or ``"line"`` (a line of that colour).
    """

    name: str
    colour: RGB
    mark: Literal["patch", "line"] = "patch"


@dataclass(frozen=True)
class Legend:
    """Where a legend was drawn: its frame, and per entry the swatch and the name's box (pixels, :data:`Box`)."""

    box: Box
    entries: tuple[LegendEntry, ...]
    swatches: tuple[Box, ...]
    names: tuple[Box, ...]


def legend_size(entries: Sequence[LegendEntry], font_px: int) -> tuple[int, int]:
    """(width, height) of a legend of ``entries`` in pixels: one row per entry, a swatch and the name."""
    row = font_px + 2 * PAD
    text_w = max((text_size(e.name, font_px)[2] for e in entries), default=0)
    return (PAD + row + PAD + text_w + 2 * PAD, len(entries) * row + 2 * PAD)


def legend_candidates(size: tuple[int, int], legend: tuple[int, int], placer: Placer, margin: int = 4) -> list[Box]:
    """Where a legend of ``legend`` (width, height) may go in a picture of ``size`` (W, H), best first: the top
    right corner, then just below each box already taken there, then the other corners."""
    (w, h), (lw, lh) = size, legend
    right, bottom = w - margin - lw, h - margin - lh
    out = [(right, margin, right + lw, margin + lh)]
    for b in sorted(placer.boxes, key=lambda b: b[3]):
        top = b[3] + placer.gap + 1
        out.append((right, top, right + lw, top + lh))
        out.append((margin, top, margin + lw, top + lh))
    out += [(margin, margin, margin + lw, margin + lh), (right, bottom, w - margin, h - margin)]
    out.append((margin, bottom, margin + lw, h - margin))
    return out


def layout_legend(entries: Sequence[LegendEntry], font_px: int, at: Box) -> Legend:
    """The boxes of a legend of ``entries`` drawn in the frame ``at`` (from :func:`legend_candidates`)."""
    row = font_px + 2 * PAD
    swatches, names = [], []
    for i, e in enumerate(entries):
        top = at[1] + PAD + i * row
        swatches.append((at[0] + PAD + 1, top + 1, at[0] + PAD + row - 1, top + row - 1))
        width = text_size(e.name, font_px)[2]
        names.append((at[0] + 2 * PAD + row, top, at[0] + 2 * PAD + row + width + 2 * PAD, top + row))
    return Legend(at, tuple(entries), tuple(swatches), tuple(names))


#: A legend covering more than this share of a picture (a thumbnail) is left out: the picture comes first.
MAX_LEGEND_COVER = 0.25


def place_legend(size: tuple[int, int], entries: Sequence[LegendEntry], font_px: int, placer: Placer) -> Legend | None:
    """Find a place for a legend of ``entries`` in a picture of ``size`` (W, H) that overlaps nothing ``placer``
    holds (see :func:`legend_candidates`) and take it; None when none is free, when the legend would cover more
    than :data:`MAX_LEGEND_COVER` of the picture, or when there are no entries."""
    if not entries:
        return None
    width, height = legend_size(entries, font_px)
    if width * height > MAX_LEGEND_COVER * size[0] * size[1]:
        return None
    at = placer.place(legend_candidates(size, (width, height), placer))
    return None if at is None else layout_legend(entries, font_px, at)


def paint_legend(image: Image.Image, legend: Legend, font_px: int) -> None:
    """Draw a placed legend: its translucent frame, per entry a swatch (patches: a filled square of the entry's
    colour with a white edge; lines: a 3 px line across the swatch) and the name.

    The legend is rendered once per (entries, font size) and pasted through its alpha (a video draws the same
    legend on every frame)."""
    sprite, alpha = _legend_sprite(legend.entries, font_px)
    image.paste(sprite, legend.box[:2], alpha)


@functools.lru_cache(maxsize=64)
def _legend_sprite(entries: tuple[LegendEntry, ...], font_px: int) -> tuple[Image.Image, Image.Image]:
    """A legend of ``entries`` drawn at (0, 0) on its translucent backing: (RGB picture, L alpha)."""
    legend = layout_legend(entries, font_px, (0, 0, *legend_size(entries, font_px)))
    sprite = Image.new("RGBA", legend.box[2:], BACKING)
    draw = ImageDraw.Draw(sprite)
    for e, s, n in zip(legend.entries, legend.swatches, legend.names, strict=True):
        if e.mark == "line":
            mid = (s[1] + s[3]) // 2
            draw.rectangle((s[0], mid - 1, s[2] - 1, mid + 1), fill=(*e.colour, 255))
        else:
            draw.rectangle((s[0], s[1], s[2] - 1, s[3] - 1), fill=(*e.colour, 255), outline=(255, 255, 255, 255))
        draw_label(draw, n, e.name, font_px, fill=(*TEXT_COLOUR, 255), backing=None)  # type: ignore[arg-type]
    return sprite.convert("RGB"), sprite.getchannel("A")


def draw_legend(
    image: Image.Image, entries: Sequence[LegendEntry], font_px: int, placer: Placer | None = None
) -> Legend | None:
    """:func:`place_legend` and :func:`paint_legend` in one: the legend drawn into ``image`` where it overlaps
    nothing ``placer`` holds (and recorded there); None (nothing drawn) when it fits nowhere."""
    legend = place_legend(image.size, entries, font_px, placer if placer is not None else Placer(*image.size))
    if legend is not None:
        paint_legend(image, legend, font_px)
    return legend


# --------------------------------------------------------------------------------------------------- titles


def fit_text(text: str, width_px: int, font_px: int) -> str:
    """``text``, cut short with "..." so that it fits in ``width_px`` pixels (at least the "...")."""
    if text_size(text, font_px)[2] <= width_px:
        return text
    cut = text
    while cut and text_size(cut + "...", font_px)[2] > width_px:
        cut = cut[:-1]
    return cut.rstrip() + "..."


def titled_panels(panels: Sequence[np.ndarray], titles: Sequence[str], font_px: int | None = None) -> np.ndarray:
    """Panels of one height side by side under a white strip with each panel's title above it.

    Args:
        panels: (H, W_i, 3) uint8 RGB pictures, one height.
        titles: one per panel (cut short to fit its panel's width).
        font_px: title size, pixels (default :func:`font_size` of H).

    Returns:
        (T + H, sum W_i, 3) uint8 RGB, T the strip's height (``font_px + 4 PAD``).
    """
    if len(panels) != len(titles) or not panels:
        raise FreespaceInputError(f"need one title per panel, got {len(panels)} panels and {len(titles)} titles")
    heights = {p.shape[0] for p in panels}
    if len(heights) != 1 or any(p.ndim != 3 or p.shape[2] != 3 or p.dtype != np.uint8 for p in panels):
        raise FreespaceInputError("panels must be (H, W, 3) uint8 RGB pictures of one height")
    height = heights.pop()
    font_px = font_px or font_size(height)
    strip_h = font_px + 4 * PAD
    body = np.concatenate(panels, axis=1)
    strip = Image.new("RGB", (body.shape[1], strip_h), STRIP_COLOUR)
    draw = ImageDraw.Draw(strip)
    x = 0
    for panel, title in zip(panels, titles, strict=True):
        text = fit_text(title, panel.shape[1] - 4 * PAD, font_px)
        draw_label(
            draw, (x + PAD, PAD, x + panel.shape[1], strip_h - PAD), text, font_px, fill=STRIP_TEXT, backing=None
        )
        x += panel.shape[1]
    return np.concatenate([np.asarray(strip, dtype=np.uint8), body], axis=0)


# --------------------------------------------------------------------------------------------------- colour bars


def choose_scale(values: np.ndarray, decades: float = 2.0) -> Scale:
    """``"log"`` when the positive finite ``values`` span more than ``decades`` decades (max / min > 10**decades),
    else ``"linear"`` (also with no positive value)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    if v.size == 0:
        return "linear"
    return "log" if float(v.max()) > float(v.min()) * 10.0**decades else "linear"


def nice_ticks(lo: float, hi: float, scale: Scale, target: int = 6) -> list[float]:
    """Round tick values in [lo, hi]: multiples of 1, 2 or 5 x 10^k (linear: the step nearest to a ``target``-th
    of the range), or the 1-2-5 values of each decade (log; decades first, so that a :class:`Placer` keeps those
    when crowded)."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise FreespaceInputError(f"a colour bar needs finite lo < hi, got {lo}, {hi}")
    eps = 1e-9 * (hi - lo)
    if scale == "log":
        if lo <= 0:
            raise FreespaceInputError(f"a log colour bar needs lo > 0, got {lo}")
        out: list[float] = []
        for mantissa in (1.0, 5.0, 2.0):
            for k in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1):
                v = float(f"{mantissa * 10.0**k:.12g}")
                if lo - eps <= v <= hi + eps:
                    out.append(v)
        return out
    raw = (hi - lo) / max(target, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = min((m * power for m in (1.0, 2.0, 5.0, 10.0)), key=lambda st: abs(math.log(st / raw)))  # nearest
    first = math.ceil((lo - eps) / step)
    return [float(f"{i * step:.12g}") for i in range(first, math.floor((hi + eps) / step) + 1)]


def tick_text(value: float) -> str:
    """A tick's label, 3 significant digits: ``0.5``, ``20``, ``81.3``, ``1e+04``."""
    return f"{value:.3g}"


@dataclass(frozen=True)
class ColourBar:
    """What a colour bar strip shows, and where (pixels in the strip, :data:`Box`)."""

    label: str
    """What the colours mean, with the unit and the scale, e.g. "depth [m], log scale"."""
    scale: Scale
    """``"linear"`` or ``"log"``."""
    lo: float
    """The value at the bar's left end (the data's unit)."""
    hi: float
    """The value at the bar's right end (the data's unit)."""
    bar: Box
    """The colour ramp's box."""
    ticks: tuple[float, ...]
    """The tick values labelled."""
    tick_boxes: tuple[Box, ...]
    """Each tick label's box."""
    label_box: Box
    """The label's box."""


def bar_values(lo: float, hi: float, n: int, scale: Scale) -> np.ndarray:
    """(n,) values from ``lo`` to ``hi``, evenly spaced on the scale (the colour of each bar column)."""
    return np.geomspace(lo, hi, n) if scale == "log" else np.linspace(lo, hi, n)


def colour_bar(
    width: int,
    colour_of: Callable[[np.ndarray], np.ndarray],
    lo: float,
    hi: float,
    label: str,
    *,
    scale: Scale = "linear",
    font_px: int = 10,
) -> tuple[np.ndarray, ColourBar]:
    """A horizontal colour bar strip, ``width`` wide, to put under a picture: the ramp, tick marks and their
    values (round values first, then the ends; those that would overlap one already drawn are left out), and
    ``label`` below.

    Args:
        width: strip width, pixels (the picture's).
        colour_of: values (1, N) -> (1, N, 3) uint8 RGB: the very function that coloured the picture.
        lo, hi: the values at the ramp's ends (log: > 0).
        label: what the colours mean, unit included; ", log scale" or ", linear scale" is appended.
        scale: how values are spaced along the ramp.
        font_px: text size, pixels.

    Returns:
        ((h, width, 3) uint8 RGB strip, its :class:`ColourBar` layout).
    """
    if scale not in ("linear", "log"):
        raise FreespaceInputError(f"scale must be 'linear' or 'log', got {scale!r}")
    ticks = nice_ticks(lo, hi, scale, target=max(2, width // (6 * font_px)))
    ticks += [v for v in (float(lo), float(hi)) if not any(math.isclose(v, t, rel_tol=1e-6) for t in ticks)]
    margin = max(2 * font_px, 8)  # room for the end ticks' values
    if width - 2 * margin < 16:
        margin = max((width - 16) // 2, 1)
    bar_w = max(width - 2 * margin, 1)
    bar_h = font_px
    top = PAD * 2
    full = f"{label}, {scale} scale"
    tick_h = text_size("0123456789", font_px)[3] + 2 * PAD
    height = top + bar_h + 3 + tick_h + font_px + 4 * PAD
    strip = Image.new("RGB", (width, height), STRIP_COLOUR)
    colours = np.asarray(colour_of(bar_values(lo, hi, bar_w, scale)[None, :]), dtype=np.uint8).reshape(1, bar_w, 3)
    strip.paste(Image.fromarray(np.repeat(colours, bar_h, axis=0)), (margin, top))
    draw = ImageDraw.Draw(strip)
    bar = (margin, top, margin + bar_w, top + bar_h)
    draw.rectangle((bar[0] - 1, bar[1] - 1, bar[2], bar[3]), outline=STRIP_TEXT)
    span = math.log(hi / lo) if scale == "log" else hi - lo
    placer = Placer(width, height, gap=font_px // 2)
    kept: list[tuple[float, Box]] = []
    for value in ticks:
        t = (math.log(value / lo) if scale == "log" else value - lo) / span
        x = margin + round(t * (bar_w - 1))
        text = tick_text(value)
        left, _, right, _ = text_size(text, font_px)
        box = label_box(x - (right + left) // 2, bar[3] + 3 + PAD, text, font_px)
        if placer.place([box]) is not None:
            draw.line((x, bar[3], x, bar[3] + 2), fill=STRIP_TEXT)
            draw_label(draw, box, text, font_px, fill=STRIP_TEXT, backing=None)
            kept.append((value, box))
    kept.sort()
    text = fit_text(full, width - 2 * PAD, font_px)
    lbox = label_box(0, 0, text, font_px)
    lw = lbox[2] - lbox[0]
    lx = max((width - lw) // 2, 0)
    ly = top + bar_h + 3 + tick_h
    lbox = (lx, ly, lx + lw, ly + lbox[3] - lbox[1])
    draw_label(draw, lbox, text, font_px, fill=STRIP_TEXT, backing=None)
    layout = ColourBar(
        full, scale, float(lo), float(hi), bar, tuple(v for v, _ in kept), tuple(b for _, b in kept), lbox
    )
    return np.asarray(strip, dtype=np.uint8), layout


__all__ = [
    "BACKING",
    "MAX_LEGEND_COVER",
    "Box",
    "ColourBar",
    "Legend",
    "LegendEntry",
    "Placer",
    "bar_values",
    "choose_scale",
    "colour_bar",
    "draw_label",
    "draw_legend",
    "fit_text",
    "font",
    "font_size",
    "label_box",
    "layout_legend",
    "legend_candidates",
    "legend_size",
    "nice_ticks",
    "overlaps",
    "paint_legend",
    "place_legend",
    "text_size",
    "tick_text",
    "titled_panels",
]

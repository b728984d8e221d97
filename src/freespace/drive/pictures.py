"""Road pictures that name their colours: a class overlay with its legend, and labels | prediction side by side.

The overlay is :func:`~freespace.drive.labels.overlay` (class colours blended over the image; background and
ignored pixels left as they are) with a legend in the top-right corner: one swatch per class the scheme paints,
and one per partial label set the map holds. Pillow only, a millisecond or two for a 640 x 360 frame, so a video
can be annotated frame by frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image

from freespace.core.annotate import Legend, LegendEntry, Placer, draw_legend, font_size, titled_panels
from freespace.drive.labels import LabelScheme, overlay

#: Panel titles of :func:`labels_and_prediction`.
LABELS_TITLE = "labels (ground truth)"
PREDICTION_TITLE = "prediction"


def display_name(name: str) -> str:
    """A class or set name as a legend shows it: ``"ego_lane"`` -> ``"ego lane"``."""
    return name.replace("_", " ")


def class_legend(scheme: LabelScheme, class_maps: Sequence[np.ndarray] = ()) -> list[LegendEntry]:
    """The legend of an overlay in ``scheme``: every class it paints (all but ``scheme.background``), in id order,
    then each partial label set that one of ``class_maps`` holds (painted in its first class's colour, so named
    "<set> (partial label)").

    Args:
        scheme: the label scheme whose palette painted the overlay.
        class_maps: (H, W) uint8 maps drawn with it, to find the partial sets in use (none: classes only).

    Returns:
        One :class:`~freespace.core.annotate.LegendEntry` (a patch) per colour drawn.
    """
    entries = [
        LegendEntry(display_name(name), tuple(int(c) for c in scheme.palette[i]))  # type: ignore[arg-type]
        for i, name in enumerate(scheme.classes)
        if i != scheme.background
    ]
    if scheme.partial and class_maps:
        present = np.zeros(256, dtype=bool)
        for m in class_maps:
            present |= np.bincount(np.asarray(m, dtype=np.uint8).ravel(), minlength=256) > 0  # faster than unique
        for i, name in enumerate(scheme.partial):
            if present[scheme.num_classes + i]:
                colour = tuple(int(c) for c in scheme.partial_palette_array[i])
                entries.append(LegendEntry(f"{display_name(name)} (partial label)", colour))  # type: ignore[arg-type]
    return entries


def draw_class_legend(
    picture: Image.Image,
    scheme: LabelScheme,
    class_maps: Sequence[np.ndarray] = (),
    extra: Sequence[LegendEntry] = (),
    placer: Placer | None = None,
) -> Legend | None:
    """Draw the legend of :func:`class_legend` (then ``extra`` entries: lines drawn over the overlay) into
    ``picture``, top right or wherever ``placer`` has room (:func:`~freespace.core.annotate.draw_legend`), in
    :func:`~freespace.core.annotate.font_size` of its height; returns where, None if it fits nowhere."""
    entries = [*class_legend(scheme, class_maps), *extra]
    return draw_legend(picture, entries, font_size(picture.size[1]), placer)


def overlay_picture(image: np.ndarray, class_map: np.ndarray, scheme: LabelScheme, alpha: float = 0.5) -> np.ndarray:
    """:func:`~freespace.drive.labels.overlay` with its legend drawn in the top-right corner.

    Args:
        image: (H, W, 3) uint8 RGB.
        class_map: (H, W) uint8 class ids, partial ids or the ignore index of ``scheme``.
        scheme: the label scheme (its palette and class names).
        alpha: weight of the class colour, 0..1.

    Returns:
        (H, W, 3) uint8 RGB, the image's size.
    """
    picture = Image.fromarray(overlay(image, class_map, scheme, alpha))
    draw_class_legend(picture, scheme, [class_map])
    return np.asarray(picture, dtype=np.uint8).copy()


def labels_and_prediction(
    image: np.ndarray, labels: np.ndarray, prediction: np.ndarray, scheme: LabelScheme, alpha: float = 0.5
) -> np.ndarray:
    """Labels | prediction, each an :func:`overlay_picture` of ``image``, under a strip titling each panel
    (:data:`LABELS_TITLE`, :data:`PREDICTION_TITLE`).

    Args:
        image: (H, W, 3) uint8 RGB.
        labels, prediction: (H, W) uint8 maps of ``scheme`` (labels may hold partial ids and the ignore index).
        scheme: the label scheme.
        alpha: weight of the class colour, 0..1.

    Returns:
        (T + H, 2 W, 3) uint8 RGB, T the title strip's height (:func:`~freespace.core.annotate.titled_panels`).
    """
    panels = [overlay_picture(image, m, scheme, alpha) for m in (labels, prediction)]
    return titled_panels(panels, [LABELS_TITLE, PREDICTION_TITLE])


__all__ = [
    "LABELS_TITLE",
    "PREDICTION_TITLE",
    "class_legend",
    "display_name",
    "draw_class_legend",
    "labels_and_prediction",
    "overlay_picture",
]

"""Pinhole intrinsics of a depth or colour camera."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from freespace.core.errors import FreespaceInputError


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Pinhole camera intrinsics in pixels, image origin at the top-left pixel's centre.

    A pixel (u, v) with depth z (metres) back-projects to ``x = z * (u - cx) / fx``, ``y = z * (v - cy) / fy``
    in the sensor frame (x right, y down, z forward).

    Attributes:
        fx, fy: focal lengths, pixels (> 0).
        cx, cy: principal point, pixels.
        width, height: image size in pixels, or 0 when unknown (then not checked against images).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise FreespaceInputError(f"intrinsics {name} must be a finite number, got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise FreespaceInputError(f"intrinsics fx and fy must be > 0, got fx={self.fx}, fy={self.fy}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0 or value > 100_000:
                raise FreespaceInputError(f"intrinsics {name} must be an integer in [0, 100000], got {value!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PinholeIntrinsics:
        """Build from ``{"fx", "fy", "cx", "cy"[, "width", "height"]}``; other keys are ignored."""
        if not isinstance(data, dict):
            raise FreespaceInputError(f"intrinsics must be a JSON object, got {type(data).__name__}")
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise FreespaceInputError(f"intrinsics lack {', '.join(missing)}")
        return cls(
            fx=data["fx"],
            fy=data["fy"],
            cx=data["cx"],
            cy=data["cy"],
            width=data.get("width", 0),
            height=data.get("height", 0),
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def scaled(self, factor: float) -> PinholeIntrinsics:
        """Intrinsics of the same camera at ``factor`` times the resolution (pixel-centre convention)."""
        return PinholeIntrinsics(
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            width=round(self.width * factor),
            height=round(self.height * factor),
        )


#: Named intrinsics users can pass instead of a JSON file.
#: ``primesense``: the usual Kinect v1 / PrimeSense default at 640x480 (TUM, NYU v2, SUN RGB-D frames).
#: ``d435-848x480`` and ``d435-1280x720``: a RealSense D435 depth stream with its nominal 87 degrees horizontal
#: field of view and square pixels (fx = fy = (W / 2) / tan(87 deg / 2); the vertical field is then about 57 deg).
PRESETS: dict[str, PinholeIntrinsics] = {
    "primesense": PinholeIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480),
    "d435-848x480": PinholeIntrinsics(
        424.0 / math.tan(math.radians(43.5)), 424.0 / math.tan(math.radians(43.5)), 423.5, 239.5, 848, 480
    ),
    "d435-1280x720": PinholeIntrinsics(
        640.0 / math.tan(math.radians(43.5)), 640.0 / math.tan(math.radians(43.5)), 639.5, 359.5, 1280, 720
    ),
}

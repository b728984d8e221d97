"""How many metres a pitch error costs at 10, 30 and 50 m: flat-ground geometry, printed as a table.

Usage: ``python benchmarks/pitch_sensitivity.py [--height-m 1.5] [--error-deg 1.0] [--calib FILE]``. Without
``--calib`` a level 1280 x 720 camera (fx = fy = 1000 px) at ``--height-m`` is used; the closed form
``Y' = h / tan(atan(h / Y) + e)`` does not depend on the focal length or the true pitch.
"""

from __future__ import annotations

import argparse

from freespace.core.camera import PinholeIntrinsics
from freespace.geometry import RoadCamera
from freespace.geometry.ground import format_pitch_sensitivity, pitch_error_sensitivity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--height-m", type=float, default=1.5, help="camera height above the road, metres")
    parser.add_argument("--error-deg", type=float, nargs="+", default=[0.5, 1.0], help="pitch errors, degrees")
    parser.add_argument("--distances", type=float, nargs="+", default=[10.0, 20.0, 30.0, 40.0, 50.0])
    parser.add_argument("--calib", help="a RoadCamera JSON calibration instead of the level default camera")
    args = parser.parse_args()
    if args.calib:
        camera = RoadCamera.from_json(args.calib)
    else:
        intr = PinholeIntrinsics(fx=1000.0, fy=1000.0, cx=639.5, cy=359.5, width=1280, height=720)
        camera = RoadCamera(intr, height_m=args.height_m)
    print(f"camera height {camera.height_m:.2f} m, pitch {camera.pitch_rad:.4f} rad")
    for e in args.error_deg:
        print(f"\npitch error +-{e:g} deg (+: believed to look further down than it does)")
        print(format_pitch_sensitivity(pitch_error_sensitivity(camera, args.distances, e)))


if __name__ == "__main__":
    main()

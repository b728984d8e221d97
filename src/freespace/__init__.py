"""freespace: where a machine that moves can go without hitting something, and how far.

Two halves share this package:

* collision prediction from depth-camera point clouds through the Collision Grid Map (CGM), ``freespace.grid``;
* free drivable space from a monocular road camera: segmentation (``freespace.drive``, ``freespace.models``) and
  metres (``freespace.geometry``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("freespace")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

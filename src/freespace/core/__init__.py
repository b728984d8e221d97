"""Small shared pieces every stage uses: errors, camera intrinsics, safe file writes."""

from freespace.core.atomic import atomic_write
from freespace.core.camera import PinholeIntrinsics
from freespace.core.errors import FreespaceError, FreespaceInputError

__all__ = ["FreespaceError", "FreespaceInputError", "PinholeIntrinsics", "atomic_write"]

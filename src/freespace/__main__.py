"""``python -m freespace``: the same command line as ``freespace``."""

import sys

from freespace.cli import main

sys.exit(main())

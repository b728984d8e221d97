"""Speed of the CGM kernels: the same as ``freespace bench cgm`` (arguments are passed on)."""

import sys

from freespace.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "cgm", *sys.argv[1:]]))

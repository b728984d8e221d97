"""``python -m freespace``: the same command line as ``freespace``."""

from freespace.cli import program

program()

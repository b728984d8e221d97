import subprocess
import sys

import pytest

from freespace.core import memory

# In a fresh process (the setting is process-wide): the resident memory, MB, after a 200 MB block is freed.
CODE = """
import os, sys
import numpy as np
from freespace.core.memory import retain_freed_memory
if sys.argv[1] == "1":
    assert retain_freed_memory() and retain_freed_memory()
def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
before = rss_mb()
a = np.ones(200_000_000 // 8)  # written: resident
held = rss_mb()
del a
print(held - before, rss_mb() - before)
"""


def test_env_switch_turns_it_off():
    assert memory.retain_unless_disabled({memory.ENV: "0"}) is False
    assert memory.retain_unless_disabled({memory.ENV: "off"}) is False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_blocks_stay_in_the_process():
    runs = {}
    for flag in ("0", "1"):
        out = subprocess.run([sys.executable, "-c", CODE, flag], capture_output=True, text=True, check=True).stdout
        runs[flag] = [float(v) for v in out.split()]
    (held0, after0), (held1, after1) = runs["0"], runs["1"]
    assert held0 > 150 and held1 > 150  # the block was resident while held
    assert after0 < 50  # by default glibc unmaps a block that large when it is freed
    assert after1 > 150  # kept for the next allocation of its size (no new mapping, no page faults)

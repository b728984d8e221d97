"""The C++ core under AddressSanitizer and UndefinedBehaviorSanitizer: ``scripts/sanitize.sh`` builds it apart
(``-DFREESPACE_SANITIZE=ON`` in build/sanitize) and runs the native tests against it.

The run itself (marker ``sanitize``, a few minutes: the first build is the longest part) goes only where it is
asked for, with ``-m sanitize`` or ``FREESPACE_SANITIZE=1``; the checks that the script covers every native test
module run always.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "sanitize.sh"
#: What makes a test module a test of the native code: it imports the extension or a wrapper that is nothing
#: else, or runs the CGM kernels' two backends side by side.
NATIVE_TEST = re.compile(r"from freespace import _native|NativeCGMNet|freespace\.io\.lzf|\"native\", \"reference\"")


def script_tests() -> list[str]:
    block = re.search(r"^tests=\(\n(.*?)^\)", SCRIPT.read_text(), re.S | re.M)
    assert block, "scripts/sanitize.sh lost its tests=( ... ) list"
    return block.group(1).split()


def test_the_script_runs_every_test_module_of_the_native_code():
    listed = script_tests()
    native = sorted(
        str(p.relative_to(ROOT))
        for p in (ROOT / "tests").rglob("test_*.py")
        if p.name != Path(__file__).name and NATIVE_TEST.search(p.read_text())
    )
    assert native, "no native test module found: the pattern is out of date"
    missing = [p for p in native if p not in listed]
    assert not missing, f"add these native test modules to the tests=( ... ) list of scripts/sanitize.sh: {missing}"
    gone = [p for p in listed if not (ROOT / p).is_file()]
    assert not gone, f"scripts/sanitize.sh lists test modules that do not exist: {gone}"


def test_the_cmake_option_builds_with_both_sanitizers():
    cmake = (ROOT / "CMakeLists.txt").read_text()
    assert 'option(FREESPACE_SANITIZE "' in cmake
    assert "-fsanitize=address,undefined" in cmake and "-fno-omit-frame-pointer" in cmake
    assert "-DFREESPACE_SANITIZE=ON" in SCRIPT.read_text()


def _asked_for(config) -> bool:
    return os.environ.get("FREESPACE_SANITIZE") == "1" or "sanitize" in (config.getoption("markexpr") or "")


@pytest.mark.sanitize
def test_native_tests_pass_under_asan_and_ubsan(request):
    """Builds the sanitized extension and runs the native tests against it: no failure, no sanitizer report."""
    if not _asked_for(request.config):
        pytest.skip("builds and runs the C++ core under ASan + UBSan (minutes): run with -m sanitize")
    if os.environ.get("FREESPACE_SANITIZED_NATIVE"):
        pytest.skip("already running under scripts/sanitize.sh")
    if shutil.which(os.environ.get("CXX", "g++")) is None:
        pytest.skip("no g++ (the sanitizer runtimes come from GCC)")
    run = subprocess.run(["bash", str(SCRIPT)], cwd=ROOT, capture_output=True, text=True, timeout=3600)
    report = run.stdout[-6000:] + run.stderr[-3000:]
    assert run.returncode == 0, report
    assert "sanitizer reports 0" in run.stdout, report

"""pytest plugin of ``scripts/sanitize.sh``: ``freespace._native`` from the sanitized build.

Loaded with ``-p sanitized_native`` before any test module, so that every ``from freespace import _native``
gets the extension named by ``FREESPACE_SANITIZED_NATIVE`` (built with ``-DFREESPACE_SANITIZE=ON``) rather than
the installed one.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys

import freespace

PATH = os.environ["FREESPACE_SANITIZED_NATIVE"]
with open(PATH, "rb") as _so:  # built with -DFREESPACE_SANITIZE=ON: it calls both runtimes
    _image = _so.read()
if b"__asan_report" not in _image or b"__ubsan_handle" not in _image:
    raise RuntimeError(f"sanitized_native: {PATH} is not built with -fsanitize=address,undefined")
_loader = importlib.machinery.ExtensionFileLoader("freespace._native", PATH)
_spec = importlib.util.spec_from_file_location("freespace._native", PATH, loader=_loader)
_module = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_module)
sys.modules["freespace._native"] = _module
freespace._native = _module
with open("/proc/self/maps") as _maps:  # the runtimes must be in the process (LD_PRELOAD), or nothing is checked
    _mapped = _maps.read()
if "libasan" not in _mapped or "libubsan" not in _mapped:
    raise RuntimeError("sanitized_native: libasan and libubsan are not loaded; run through scripts/sanitize.sh")


def pytest_report_header(config) -> str:
    return f"freespace._native: {PATH} (AddressSanitizer + UndefinedBehaviorSanitizer)"


def pytest_sessionfinish(session, exitstatus) -> None:
    from freespace import _native

    if _native.__file__ != PATH:  # a test that imported the installed extension would have gone unchecked
        raise RuntimeError(f"sanitized_native: freespace._native came from {_native.__file__}, not {PATH}")
    print(f"\nsanitized_native: every test used {PATH}")

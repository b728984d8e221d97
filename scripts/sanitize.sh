#!/usr/bin/env bash
# Builds freespace._native under AddressSanitizer + UndefinedBehaviorSanitizer in build/sanitize (apart from the
# installed extension, which stays as it is) and runs the tests of the native code against that build.
#
#   scripts/sanitize.sh                 the native tests, the fuzz tests' fast profile included
#   scripts/sanitize.sh --fuzz-long     the same with the fuzz tests' long profile (FREESPACE_FUZZ=long)
#   scripts/sanitize.sh -- ARGS...      pytest ARGS instead of the default test list
#
# Exit 0: every test passed and no sanitizer reported anything; 1 otherwise (the log is build/sanitize/pytest.log).
# Environment: PYTHON (default .venv/bin/python, else python3), CXX (default g++: its libasan and libubsan are
# preloaded, so the build and the runtime must come from the same GCC), FREESPACE_SANITIZE_JOBS (default 2).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build="$root/build/sanitize"
if [[ -n "${PYTHON:-}" ]]; then py=$PYTHON
elif [[ -x "$root/.venv/bin/python" ]]; then py="$root/.venv/bin/python"
else py=python3; fi
cxx=${CXX:-g++}
jobs=${FREESPACE_SANITIZE_JOBS:-2}

tests=(
  tests/core/test_native_fuzz.py
  tests/grid/test_native.py
  tests/grid/test_cgm.py
  tests/grid/test_plane.py
  tests/grid/test_fusion.py
  tests/models/test_native_cgmnet.py
  tests/io/test_lzf.py
  tests/io/test_pcd.py
)
while [[ $# -gt 0 ]]; do
  case "$1" in
    --fuzz-long) export FREESPACE_FUZZ=long; shift ;;
    --) shift; tests=("$@"); break ;;
    *) echo "sanitize.sh: unknown option $1 (see the header of $0)" >&2; exit 2 ;;
  esac
done

start=$SECONDS
mkdir -p "$build"
# The build needs nanobind (a build requirement, not installed by pip install .) and CMake; what the interpreter
# or PATH lacks is pip-installed once into build/sanitize/deps.
deps="$build/deps"
need=()
"$py" -c "import nanobind" 2>/dev/null || PYTHONPATH="$deps" "$py" -c "import nanobind" 2>/dev/null ||
  need+=("nanobind>=2.0")
command -v cmake >/dev/null || [[ -x "$deps/bin/cmake" ]] || need+=("cmake>=3.18")
command -v ninja >/dev/null || [[ -x "$deps/bin/ninja" ]] || need+=("ninja")
if [[ ${#need[@]} -gt 0 ]]; then "$py" -m pip install -q --target "$deps" "${need[@]}"; fi
export PATH="$PATH:$deps/bin"

PYTHONPATH="$deps${PYTHONPATH:+:$PYTHONPATH}" cmake -S "$root" -B "$build/cmake" -G Ninja \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER="$cxx" -DPython_EXECUTABLE="$py" -DFREESPACE_SANITIZE=ON \
  >"$build/configure.log" || { cat "$build/configure.log"; exit 1; }
cmake --build "$build/cmake" -j "$jobs" >"$build/build.log" 2>&1 || { tail -n 60 "$build/build.log"; exit 1; }
so=$(ls "$build"/cmake/_native*.so)
built=$SECONDS

# LD_PRELOAD: the interpreter is not instrumented, so the runtimes must be loaded before anything else.
# detect_leaks=0: CPython keeps its interned objects and arenas to the end by design. allocator_may_return_null=1:
# an allocation beyond ASan's 1 TiB limit fails as it would without it (NumPy raises MemoryError for a copy of a
# 10^12-point view) rather than being reported. The first report stops the
# process with exit code 86; --capture=sys leaves fd 2 to the runtimes (pytest's capture of it would lose the
# report with the process).
log="$build/pytest.log"
set +e
LD_PRELOAD="$("$cxx" -print-file-name=libasan.so) $("$cxx" -print-file-name=libubsan.so)" \
  ASAN_OPTIONS=detect_leaks=0:allocator_may_return_null=1:halt_on_error=1:exitcode=86 \
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1:exitcode=86 \
  FREESPACE_SANITIZED_NATIVE="$so" PYTHONPATH="$root/scripts${PYTHONPATH:+:$PYTHONPATH}" \
  "$py" -m pytest -p sanitized_native -p no:cacheprovider --capture=sys -q "${tests[@]}" >"$log" 2>&1
rc=$?
set -e
tail -n 30 "$log"
reports=$(grep -c -E "ERROR: AddressSanitizer|runtime error:|SUMMARY: (Address|UndefinedBehavior)Sanitizer" "$log" || true)
if [[ $rc -eq 86 && $reports -eq 0 ]]; then reports=1; fi
echo "sanitize.sh: build $((built - start)) s, tests $((SECONDS - built)) s, pytest exit $rc, sanitizer reports $reports"
if [[ $reports -gt 0 ]]; then
  grep -n -A 30 -E "ERROR: AddressSanitizer|runtime error:" "$log" | head -n 80
  exit 1
fi
[[ $rc -eq 0 ]] || exit 1

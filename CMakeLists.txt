cmake_minimum_required(VERSION 3.18...3.31)
project(freespace_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_native NB_STATIC
  src/native/module.cpp
  src/native/cgm.cpp
  src/native/plane.cpp
  src/native/cgmnet.cpp
  src/native/lzf.cpp)
target_include_directories(_native PRIVATE src/native)
# Bit-exact agreement with the NumPy reference needs IEEE arithmetic: no FMA contraction, no fast-math.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(_native PRIVATE -O3 -ffp-contract=off -fno-fast-math -Wall -Wextra)
endif()
# The network kernels match torch to rounding, not to the bit: let them contract multiply-adds to FMA.
set_source_files_properties(src/native/cgmnet.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=fast")
# The plane fit's selects between slopes (NaN tests) vectorise only when FP operations are known not to trap;
# that changes no result (same operations, same rounding, no contraction).
set_source_files_properties(src/native/plane.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math")
# A test build under AddressSanitizer and UndefinedBehaviorSanitizer (scripts/sanitize.sh builds it apart from the
# installed extension and runs the native tests against it). GCC leaves float-cast-overflow (a float cast to an
# integer that cannot hold it) out of "undefined", so it is named. Nothing recovers: the first report aborts.
option(FREESPACE_SANITIZE "Build _native with -fsanitize=address,undefined (tests only, never shipped)" OFF)
if(FREESPACE_SANITIZE)
  set(FREESPACE_SANITIZE_FLAGS -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all
      -fno-omit-frame-pointer -g)
  target_compile_options(_native PRIVATE ${FREESPACE_SANITIZE_FLAGS})
  target_link_options(_native PRIVATE ${FREESPACE_SANITIZE_FLAGS})
endif()
install(TARGETS _native LIBRARY DESTINATION freespace)

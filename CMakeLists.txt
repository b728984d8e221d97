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
  src/native/lzf.cpp)
target_include_directories(_native PRIVATE src/native)
# Bit-exact agreement with the NumPy reference needs IEEE arithmetic: no FMA contraction, no fast-math.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(_native PRIVATE -O3 -ffp-contract=off -fno-fast-math -Wall -Wextra)
endif()
install(TARGETS _native LIBRARY DESTINATION freespace)

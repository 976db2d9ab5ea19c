cmake_minimum_required(VERSION 3.25)
project(radiosity VERSION 0.9.0 LANGUAGES CXX)

# Release by default: the stages are hot loops. Portable x86-64 code; hot loops pick their ISA at
# run time (target_clones), so the binary runs on any x86-64.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# A memory checker build (`make sanitize`): AddressSanitizer + UndefinedBehaviorSanitizer on our own
# code, every report fatal. Debian's libraries (Embree, TBB, Mesa) are not instrumented.
option(RADIOSITY_SANITIZE "build with -fsanitize=address,undefined" OFF)
if(RADIOSITY_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

# libFuzzer targets (`make fuzz`, tests/fuzz/): clang only, the core built with ASan + UBSan and
# libFuzzer's coverage instrumentation; nothing else (binary, tests) is built in that tree.
option(RADIOSITY_FUZZ "build the libFuzzer targets (clang)" OFF)
if(RADIOSITY_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "RADIOSITY_FUZZ needs clang (cmake -DCMAKE_CXX_COMPILER=clang++)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
  add_compile_definitions(FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION)  # formats/radz.cpp: checksums not compared
endif()

# Dependencies, all from Debian 12 packages (scripts/setup.sh installs them).
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(tinyobjloader REQUIRED)
find_package(TinyGLTF REQUIRED)
find_package(glm REQUIRED)
find_package(ZLIB REQUIRED)
# OpenImageIO through pkg-config: Debian 12's CMake package config names OpenCV and PyImath paths that
# only exist when unrelated -dev packages are installed.
find_package(PkgConfig REQUIRED)
pkg_check_modules(OIIO REQUIRED IMPORTED_TARGET OpenImageIO)
pkg_check_modules(OPENBLAS REQUIRED IMPORTED_TARGET openblas)
pkg_check_modules(STB REQUIRED IMPORTED_TARGET stb)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)
pkg_check_modules(EGL REQUIRED IMPORTED_TARGET egl)
# libsquish: Debian 12's libsquish.pc points its include path at "/include"; find it directly.
find_library(SQUISH_LIBRARY squish REQUIRED)
find_package(Catch2 2 REQUIRED)
# The distributed precompute (distributed/): OpenMPI and ScaLAPACK, Debian's
# libopenmpi-dev and libscalapack-openmpi-dev. On by default where both are found; OFF builds the
# single-process binary only (`mpirun` then has nothing to distribute).
set(MPI_CXX_SKIP_MPICXX ON)
find_package(MPI COMPONENTS CXX QUIET)
find_library(SCALAPACK_LIBRARY NAMES scalapack-openmpi scalapack)
if(MPI_CXX_FOUND AND SCALAPACK_LIBRARY)
  set(RADIOSITY_MPI_DEFAULT ON)
else()
  set(RADIOSITY_MPI_DEFAULT OFF)
endif()
option(RADIOSITY_MPI "build the distributed precompute (MPI + ScaLAPACK)" ${RADIOSITY_MPI_DEFAULT})
if(RADIOSITY_MPI AND NOT (MPI_CXX_FOUND AND SCALAPACK_LIBRARY))
  message(FATAL_ERROR "RADIOSITY_MPI needs MPI and ScaLAPACK (apt-get install libopenmpi-dev libscalapack-openmpi-dev), or -DRADIOSITY_MPI=OFF")
endif()
find_program(MPIEXEC_PROGRAM NAMES mpirun mpiexec)

# -Wno-restrict: GCC 12 false positive inside libstdc++ for "literal" + std::string (GCC bug 105651).
set(RADIOSITY_WARNINGS -Wall -Wextra)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  list(APPEND RADIOSITY_WARNINGS -Wno-restrict)
endif()
# OpenMP SIMD pragmas only (no OpenMP runtime): vectorised float reductions in the hot loops.
add_compile_options(-fopenmp-simd)

# Core stages + formats: linked by the binary and by the test runner.
add_library(radiosity_core STATIC
  radiosity.cpp
  stages/visibility.cpp
  stages/simplify.cpp
  stages/burial.cpp
  stages/memory.cpp
  stages/form_factors.cpp
  stages/lights.cpp
  stages/linalg.cpp
  stages/transport.cpp
  stages/compression.cpp
  stages/order.cpp
  stages/bc1.cpp
  stages/product.cpp
  stages/receivers.cpp
  stages/lightmap.cpp
  stages/final_image.cpp
  methods/table.cpp
  methods/patch.cpp
  methods/lpv.cpp
  methods/metrics.cpp
  methods/prt.cpp
  methods/vct.cpp
  methods/pathtrace.cpp
  methods/vpl.cpp
  formats/scene.cpp
  formats/obj.cpp
  formats/gltf.cpp
  formats/image.cpp
  formats/radz.cpp
  formats/deflate.cpp
  formats/patches_obj.cpp
  formats/bc1_stb.cpp
  formats/bc1_squish.cpp
  gl/context.cpp
  gl/osmesa.cpp
  gl/egl.cpp
  gl/passes.cpp
  gl/lpv.cpp)
target_include_directories(radiosity_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# gl/shading.glsl holds the formulas the CPU and GL paths share: C++ includes it as it is
# (gl/shading.hpp), the GL passes get its text as a string (gl/shading_glsl.hpp, made here).
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/gl/shading.glsl RADIOSITY_SHADING_GLSL)
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/generated/gl/shading_glsl.hpp
     CONTENT "// Generated by CMake from gl/shading.glsl: do not edit.\n#pragma once\ninline const char* kShadingGlsl = R\"glsl(@RADIOSITY_SHADING_GLSL@)glsl\";\n"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/gl/shading.glsl)
target_include_directories(radiosity_core PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_compile_options(radiosity_core PRIVATE ${RADIOSITY_WARNINGS})
target_link_libraries(radiosity_core PUBLIC glm::glm TBB::tbb
  PRIVATE embree tinyobjloader::tinyobjloader TinyGLTF::TinyGLTF PkgConfig::OIIO PkgConfig::OPENBLAS PkgConfig::STB ${SQUISH_LIBRARY} PkgConfig::OSMESA PkgConfig::EGL ZLIB::ZLIB)

if(RADIOSITY_FUZZ)
  foreach(target obj gltf radz cli)
    add_executable(fuzz_${target} tests/fuzz/fuzz_${target}.cpp cli/options.cpp)
    target_link_libraries(fuzz_${target} PRIVATE radiosity_core)
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  endforeach()
  return()
endif()

add_executable(radiosity cli/main.cpp cli/options.cpp cli/compare.cpp cli/bench.cpp cli/experiments.cpp cli/huge_pages.cpp)
target_compile_options(radiosity PRIVATE ${RADIOSITY_WARNINGS})
target_link_libraries(radiosity PRIVATE radiosity_core)
if(RADIOSITY_MPI)
  # Only the binary links MPI: the core library and the test runner stay MPI-free.
  add_library(radiosity_distributed STATIC distributed/distributed.cpp distributed/compression.cpp)
  target_compile_options(radiosity_distributed PRIVATE ${RADIOSITY_WARNINGS})
  target_link_libraries(radiosity_distributed PUBLIC radiosity_core PRIVATE MPI::MPI_CXX ${SCALAPACK_LIBRARY} PkgConfig::OPENBLAS TBB::tbb)
  target_sources(radiosity PRIVATE distributed/main_mpi.cpp)
  target_link_libraries(radiosity PRIVATE radiosity_distributed)
  target_compile_definitions(radiosity PRIVATE RADIOSITY_MPI=1)
endif()
target_compile_definitions(radiosity PRIVATE RADIOSITY_SAMPLES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/samples" RADIOSITY_VERSION="${PROJECT_VERSION}")

enable_testing()
add_executable(radiosity_tests
  tests/main.cpp
  tests/test_scene.cpp
  tests/test_simplify.cpp
  tests/test_form_factors.cpp
  tests/test_transport.cpp
  tests/test_transfer.cpp
  tests/test_compression.cpp
  tests/test_radz.cpp
  tests/test_gl.cpp
  tests/test_pathtrace.cpp
  tests/test_baselines.cpp
  tests/test_prt.cpp
  tests/test_vct.cpp
  tests/test_lightmap.cpp
  tests/test_fuzz_regressions.cpp
  tests/test_metrics.cpp
  tests/test_lights.cpp
  tests/test_methods.cpp
  tests/test_robust.cpp
  cli/options.cpp
  cli/huge_pages.cpp)
target_compile_options(radiosity_tests PRIVATE ${RADIOSITY_WARNINGS})
target_compile_definitions(radiosity_tests PRIVATE
  RADIOSITY_SAMPLES="${CMAKE_CURRENT_SOURCE_DIR}/samples"
  RADIOSITY_SHARED="${CMAKE_CURRENT_SOURCE_DIR}/../shared"
  RADIOSITY_SOURCE="${CMAKE_CURRENT_SOURCE_DIR}"
  RADIOSITY_BINARY="$<TARGET_FILE:radiosity>")
target_link_libraries(radiosity_tests PRIVATE radiosity_core Catch2::Catch2)
add_dependencies(radiosity_tests radiosity)
include(Catch)
catch_discover_tests(radiosity_tests)
add_test(NAME cli_bad_input COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_bad_input.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples)
add_test(NAME radz_reference_reader COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/radz_reader.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples)
add_test(NAME golden_output COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/golden.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples)
add_test(NAME radz_value_rules COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/radz_value_rules.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples)
add_test(NAME ci_rules COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/ci_rules.sh $<TARGET_FILE:radiosity> ${CMAKE_CURRENT_SOURCE_DIR}/samples)
add_test(NAME cli_outputs COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_outputs.sh $<TARGET_FILE:radiosity>)
add_test(NAME cli_values COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_values.sh $<TARGET_FILE:radiosity>)
add_test(NAME cli_views COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_views.sh $<TARGET_FILE:radiosity>)
add_test(NAME cli_bench_oneshot COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_bench_oneshot.sh $<TARGET_FILE:radiosity>)
add_test(NAME cli_newcomer COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_newcomer.sh $<TARGET_FILE:radiosity>)
add_test(NAME cli_bake_viewer COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_bake_viewer.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples ${CMAKE_CURRENT_SOURCE_DIR}/../shared/scenes/sponza/Sponza.gltf)
add_test(NAME cli_oneshot COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/cli_oneshot.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples)

# The distributed precompute against the single-process one (tests/mpi_precompute.sh): skipped
# (return code 77) where there is no mpirun or the binary was built without MPI.
if(RADIOSITY_MPI)
  set(RADIOSITY_MPIRUN "${MPIEXEC_PROGRAM}")
else()
  set(RADIOSITY_MPIRUN "")
endif()
add_test(NAME mpi_precompute COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/mpi_precompute.sh $<TARGET_FILE:radiosity>
  ${CMAKE_CURRENT_SOURCE_DIR}/samples "${RADIOSITY_MPIRUN}")
# The script's own step limits stay inside ctest's (it reads the same number): a hung or slow step
# fails with its own line. 600 s: the script takes 215 s on 2 cores beside the rest of the suite and
# reached 300 under a concurrent build. In CI (CI=true) a missing MPI fails instead of skipping
# (tests/ci_lib.sh).
set(RADIOSITY_MPI_TEST_TIMEOUT 600)
set_tests_properties(mpi_precompute PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT ${RADIOSITY_MPI_TEST_TIMEOUT}
  ENVIRONMENT RADIOSITY_TEST_TIMEOUT=${RADIOSITY_MPI_TEST_TIMEOUT})

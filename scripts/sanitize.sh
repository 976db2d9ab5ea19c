#!/usr/bin/env bash
# Runs the sanitizer build (make sanitize): the selected Catch2 tests, the CLI's bad-input script, the
# distributed precompute's script (mpirun; without its memory-limit cases) and
# `radiosity patches` on Sponza (../shared/scenes/sponza) when it is there. Any sanitizer report ends
# the run with a non-zero status. Usage: scripts/sanitize.sh BUILD_DIR "TEST SPEC"
set -euo pipefail
build=$1; spec=$2
cd "$(dirname "$0")/.."
# Leak checking is off: Mesa and TBB keep allocations alive until exit by design.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:strict_string_checks=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
"$build/radiosity_tests" "$spec"
bash tests/cli_bad_input.sh "$build/radiosity" samples
# The distributed precompute (tests/mpi_precompute.sh) where the build has MPI and mpirun is here.
if mpirun=$(command -v mpirun) && grep -q "^RADIOSITY_MPI:BOOL=ON" "$build/CMakeCache.txt"; then
  bash tests/mpi_precompute.sh "$build/radiosity" samples "$mpirun" sanitized
else
  echo "sanitize: no mpirun or no MPI in this build, the distributed precompute skipped"
fi
sponza=../shared/scenes/sponza/Sponza.gltf
if [ -f "$sponza" ]; then
  out=$(mktemp -d); trap 'rm -rf "$out"' EXIT
  "$build/radiosity" patches "$sponza" "$out/sponza-patches.obj"
else
  echo "sanitize: $sponza not found, real-scene check skipped"
fi
echo "sanitize: passed"

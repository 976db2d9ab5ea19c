#!/usr/bin/env bash
# Runs the sanitizer build (make sanitize): the selected Catch2 tests, the CLI's bad-input script, the
# distributed precompute at np 2-4 (mpirun) and
# `radiosity patches` on Sponza (../shared/scenes/sponza) when it is there. Any sanitizer report ends
# the run with a non-zero status. Usage: scripts/sanitize.sh BUILD_DIR "TEST SPEC"
set -euo pipefail
build=$1; spec=$2
cd "$(dirname "$0")/.."
# In CI (CI=true) a part that cannot run fails unless RADIOSITY_ALLOW_SKIP names it (tests/ci_lib.sh).
source tests/ci_lib.sh
# Leak checking is off: Mesa and TBB keep allocations alive until exit by design.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:strict_string_checks=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
"$build/radiosity_tests" "$spec"
bash tests/cli_bad_input.sh "$build/radiosity" samples
# The distributed precompute where the build has MPI and mpirun is here: the 1 x 2, 1 x 3 and 2 x 2
# grids (np 2, 3, 4; at 200 patches the 2 x 2 grid's second process row holds no rows) through
# every distributed stage, the compression checked against compress() bit for bit. (All of tests/mpi_precompute.sh but its ulimit cases, 2 minutes:
# `bash tests/mpi_precompute.sh BUILD/radiosity samples $(command -v mpirun) sanitized`.)
if mpirun=$(command -v mpirun) && grep -q "^RADIOSITY_MPI:BOOL=ON" "$build/CMakeCache.txt"; then
  run=("$mpirun" --oversubscribe); [ "$(id -u)" -eq 0 ] && run+=(--allow-run-as-root)
  log=$(mktemp)
  for np in 2 3 4; do
    "${run[@]}" -np $np "$build/radiosity" bench precompute samples/CornellBox-Original-fixed.obj --counts 200,1100 --check >"$log" 2>&1 ||
      { cat "$log"; exit 1; }
    [ "$(grep -c "^check: the distributed compression equals compress()" "$log")" -eq 2 ] || { cat "$log"; exit 1; }
  done
  rm -f "$log"
  echo "sanitize: distributed precompute at np 2, 3 and 4 passed"
elif must_run mpi; then
  echo "sanitize: FAIL: no mpirun or no MPI in this build, and CI=true (RADIOSITY_ALLOW_SKIP=mpi skips it on purpose)"
  exit 1
else
  echo "sanitize: no mpirun or no MPI in this build, the distributed precompute skipped"
fi
sponza=../shared/scenes/sponza/Sponza.gltf
if [ -f "$sponza" ]; then
  out=$(mktemp -d); trap 'rm -rf "$out"' EXIT
  "$build/radiosity" patches "$sponza" "$out/sponza-patches.obj"
elif must_run sponza; then
  echo "sanitize: FAIL: $sponza not found, and CI=true (RADIOSITY_ALLOW_SKIP=sponza skips it on purpose)"
  exit 1
else
  echo "sanitize: $sponza not found, real-scene check skipped"
fi
echo "sanitize: passed"

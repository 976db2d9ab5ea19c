#!/usr/bin/env bash
# tests/ci_rules.sh RADIOSITY SAMPLES - the rule that nothing is skipped silently in CI (issue 31,
# point 8; tests/ci_lib.sh, tests/ci.hpp), on the MPI test without an mpirun: outside CI it skips
# (77, ctest's skip code); with CI=true it fails (1) naming the opt-out; with CI=true and
# RADIOSITY_ALLOW_SKIP listing mpi among others it skips again; a list without mpi does not.
set -u
bin=$1 samples=$2
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
expect() {  # expect RC ENV... : mpi_precompute.sh with no mpirun under ENV returns RC
  local want=$1; shift
  env -u CI -u RADIOSITY_ALLOW_SKIP "$@" bash "$here/mpi_precompute.sh" "$bin" "$samples" "" >"$tmp/out" 2>&1
  local rc=$?
  if [ $rc -eq "$want" ]; then echo "ok   ${*:-no CI}: rc $rc"
  else echo "FAIL ${*:-no CI}: rc $rc, expected $want:"; cat "$tmp/out"; fail=1; fi
}
expect 77
expect 77 CI=false
expect 1 CI=true
expect 1 CI=1
expect 77 CI=true RADIOSITY_ALLOW_SKIP=sponza,mpi,avx512
expect 1 CI=true RADIOSITY_ALLOW_SKIP=sponza,avx512
expect 1 CI=true RADIOSITY_ALLOW_SKIP=mpix
exit $fail

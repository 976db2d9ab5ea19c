#!/usr/bin/env bash
# tests/mpi_precompute.sh RADIOSITY SAMPLES MPIRUN [sanitized] - the distributed precompute (issue 23) against the
# single-process one on the Cornell box at about 300 patches: at np = 2 and 3 the same patches
# (PTCH, EMIT, SKYV, GRID sections equal) and S x within 1e-4 relative of the single-process file
# (both solve the symmetric form by the same block sweep in float); the same with patches of zero
# albedo (the light, and the left wall's green channel) and over several pivot blocks; the distributed compression
# against compress() of the same S, bit for bit; then the failures: a bad scene path on one
# rank, ranks reading different scenes, a memory limit, each one "radiosity: error:" line, non-zero
# status, no hang, no file; and the same .radz as the single process at np 1-4, byte for byte, at
# 1,500 patches with the default order, with zero albedo and with --bounces 4 (issue 32). Exit 77 (CTest: skipped) when MPIRUN is empty or missing (a build
# without MPI, or no OpenMPI on the machine).
set -u
bin=$1; samples=$2; mpirun=${3:-}
# A 4th argument "sanitized" (scripts/sanitize.sh) skips the memory-limit cases: AddressSanitizer
# cannot map its shadow memory under ulimit -v.
sanitized=${4:-}
source "$(dirname "$0")/ci_lib.sh"
if [ -z "$mpirun" ] || ! [ -x "$mpirun" ]; then
  # In CI (CI=true) a missing MPI fails unless RADIOSITY_ALLOW_SKIP names it (tests/ci_lib.sh).
  if must_run mpi; then
    echo "FAIL: no mpirun (or radiosity built without RADIOSITY_MPI) and CI=true: the distributed precompute must run (RADIOSITY_ALLOW_SKIP=mpi skips it on purpose)"
    exit 1
  fi
  echo "SKIP: no mpirun (or radiosity built without RADIOSITY_MPI): the distributed precompute is not tested"
  exit 77
fi
# Time limits inside ctest's (CMakeLists.txt passes the same number as RADIOSITY_TEST_TIMEOUT): each
# mpirun step gets at most 120 s (60 s for the failure cases) and never more than what is left of
# the whole script's limit less 30 s; before each case, when less than 30 s are left, the script
# stops with a FAIL line naming the case it did not reach. A hung or slow step thus ends as this
# script's own failure, never as ctest's silent kill of it.
limit=${RADIOSITY_TEST_TIMEOUT:-600}
step_limit() {  # step_limit MAX: seconds for the next step
  local left=$((limit - 30 - SECONDS))
  [ $left -lt 1 ] && left=1
  echo $(($1 < left ? $1 : left))
}
time_left_for() {  # time_left_for CASE: stop here, failing, when the limit is less than 30 s away
  if [ $((limit - 30 - SECONDS)) -lt 1 ]; then
    echo "FAIL: ${SECONDS} s of the ${limit} s limit spent before \"$1\"; the cases from there on were not run"
    exit 1
  fi
}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
py=/usr/bin/python3; [ -x "$py" ] || py=python3
here=$(cd "$(dirname "$0")" && pwd)
run=("$mpirun" --oversubscribe)
[ "$(id -u)" -eq 0 ] && run+=(--allow-run-as-root)
scene="$samples/CornellBox-Original-fixed.obj"
opts=(--patches 300)

# x: 3 floats per patch, fixed seed.
make_x() {
  "$py" -c "import array, random, sys; random.seed(7); n = int(sys.argv[1]); open(sys.argv[2], 'wb').write(array.array('f', [random.random() for _ in range(3 * n)]).tobytes())" "$1" "$2"
}
patches_of() { "$bin" inspect "$1" | sed -n 's/^patches *\([0-9]*\).*/\1/p'; }
crc_of() { "$bin" inspect "$1" | awk -v t="$2" '$1 == t { print $NF }'; }

compare() {  # compare NAME REF.radz OTHER.radz
  local name=$1 ref=$2 other=$3 n
  n=$(patches_of "$ref")
  [ "$(patches_of "$other")" = "$n" ] || { echo "FAIL $name: $(patches_of "$other") patches against $n"; fail=1; return; }
  for tag in PTCH EMIT SKYV GRID; do
    [ "$(crc_of "$ref" $tag)" = "$(crc_of "$other" $tag)" ] || { echo "FAIL $name: section $tag differs from the single-process file"; fail=1; }
  done
  make_x "$n" "$tmp/x.f32"
  "$bin" multiply "$ref" "$tmp/x.f32" "$tmp/ref.y" && "$bin" multiply "$other" "$tmp/x.f32" "$tmp/other.y" ||
    { echo "FAIL $name: multiply"; fail=1; return; }
  if out=$("$py" "$here/sx_compare.py" "$tmp/ref.y" "$tmp/other.y" 1e-4); then echo "ok   $name: $n patches, $out"
  else echo "FAIL $name: $out"; fail=1; fi
}

precompute_pair() {  # precompute_pair NAME SCENE [NP...]: single process, then each NP (default 2 and 3)
  local name=$1 s=$2; shift 2
  time_left_for "$name"
  local nps=("$@"); [ ${#nps[@]} -gt 0 ] || nps=(2 3)
  "$bin" precompute "$s" "$tmp/$name-1.radz" "${opts[@]}" >"$tmp/log" 2>&1 || { echo "FAIL $name: single-process precompute"; cat "$tmp/log"; fail=1; return; }
  for np in "${nps[@]}"; do
    if timeout "$(step_limit 120)" "${run[@]}" -np $np "$bin" precompute "$s" "$tmp/$name-np$np.radz" "${opts[@]}" >"$tmp/log" 2>&1; then
      grep -q "^memory per rank: .* on $np ranks" "$tmp/log" || { echo "FAIL $name np $np: no memory estimate line"; fail=1; }
      compare "$name np $np" "$tmp/$name-1.radz" "$tmp/$name-np$np.radz"
    else
      echo "FAIL $name: mpirun -np $np precompute"; cat "$tmp/log"; fail=1
    fi
  done
}

precompute_pair cornell "$scene"
# Zero albedo: the light (Kd 0) and the left wall's green channel, in a copy of the scene.
mkdir -p "$tmp/dark"
cp "$scene" "$tmp/dark/"
sed -e 's/^Kd 0.78 0.78 0.78/Kd 0 0 0/' -e 's/^Kd 0.63 0.065 0.05/Kd 0.63 0 0.05/' "$samples/CornellBox-Original.mtl" >"$tmp/dark/CornellBox-Original.mtl"
grep -q "^Kd 0 0 0" "$tmp/dark/CornellBox-Original.mtl" || { echo "FAIL: the zero-albedo copy has no black material"; fail=1; }
precompute_pair dark "$tmp/dark/$(basename "$scene")"
# The sweep over several pivot blocks: about 1,100 patches are 5 blocks of 256 rows, so every rank
# of the 1 x 2 and 1 x 3 grids holds more than one block column and the middle pivot blocks have
# swept columns before them and rows after them (the cross update); with Morton's order, which
# depends on the patch centres alone, the comparison of S x holds whatever the order would do.
opts=(--patches 1100 --order morton)
precompute_pair blocks "$scene"
# The same .radz at any rank count (issue 32): CornellBox-Sphere at 1,500 patches (1,487: 6 pivot
# blocks of 256), seed 3, the default (similarity) order, whose greedy chain turned the old solves'
# rounding differences (4e-8 to 1.6e-5 in S x) into another permutation, 1.5e-2 apart. The
# single-process file against np 1, 2, 3 and 4 (the 1 x 1, 1 x 2, 1 x 3 and 2 x 2 grids): byte for
# byte, every section (both transports run the same one-block calls in the same order:
# linalg::sweep_blocks); S x is printed beside it, and within 1e-6 is what a failure reports.
same_file() {  # same_file NAME SCENE NP...: the single process's file, then each NP's, byte for byte
  local name=$1 s=$2; shift 2
  time_left_for "$name"
  "$bin" precompute "$s" "$tmp/$name-1.radz" "${opts[@]}" >"$tmp/log" 2>&1 || { echo "FAIL $name: single-process precompute"; cat "$tmp/log"; fail=1; return; }
  for np in "$@"; do
    if ! timeout "$(step_limit 120)" "${run[@]}" -np $np "$bin" precompute "$s" "$tmp/$name-np$np.radz" "${opts[@]}" >"$tmp/log" 2>&1; then
      echo "FAIL $name: mpirun -np $np precompute"; cat "$tmp/log"; fail=1; continue
    fi
    local n; n=$(patches_of "$tmp/$name-1.radz")
    make_x "$n" "$tmp/x.f32"
    "$bin" multiply "$tmp/$name-1.radz" "$tmp/x.f32" "$tmp/ref.y" && "$bin" multiply "$tmp/$name-np$np.radz" "$tmp/x.f32" "$tmp/other.y" ||
      { echo "FAIL $name np $np: multiply"; fail=1; continue; }
    local sx; sx=$("$py" "$here/sx_compare.py" "$tmp/ref.y" "$tmp/other.y" 1e-6)
    if cmp -s "$tmp/$name-1.radz" "$tmp/$name-np$np.radz"; then
      echo "ok   $name np $np: $n patches, the single-process file byte for byte ($sx)"
    else
      local differ=""
      for tag in $("$bin" inspect "$tmp/$name-1.radz" | awk '/^  [A-Z0-9][A-Z0-9][A-Z0-9][A-Z0-9]  / { print $1 }'); do
        [ "$(crc_of "$tmp/$name-1.radz" $tag)" = "$(crc_of "$tmp/$name-np$np.radz" $tag)" ] || differ="$differ $tag"
      done
      echo "FAIL $name np $np: $n patches, not the single-process file (sections differing:${differ:- none, the bytes elsewhere}; $sx)"; fail=1
    fi
  done
}
opts=(--patches 1500 --seed 3)
same_file sphere "$samples/CornellBox-Sphere.obj" 1 2 3 4
# With patches of zero albedo (the light and the left wall's green): their rows of S come from
# another product (S_ZP = A_ZP (I + S_PP)), over several blocks.
opts=(--patches 1100)
same_file dark-blocks "$tmp/dark/$(basename "$scene")" 2 4
# The bounce polynomial (--bounces 4: S = A + A^2 + A^3, block products in float on both sides),
# over several blocks, the default order.
opts=(--patches 1100 --bounces 4)
same_file bounces4 "$scene" 2
opts=(--patches 300)

# The compression where S lives (dist::compress) against compress() of the same S gathered to one
# rank: bench precompute --check compares every stored array bit for bit, on the 1 x 2, 1 x 3 and
# 2 x 2 grids, with the similarity order (whose column projections are summed over the ranks), with
# the paper's preset (n / 15 outliers) and without outliers; its rounds of 16 KiB cross many round
# boundaries. At 200 patches the 2 x 2 grid's second process row holds no rows at all.
for np in 2 3 4; do
  for extra in "" "--preset paper" "--outliers 0"; do
    time_left_for "compression np $np ${extra:-default}"
    if timeout "$(step_limit 120)" "${run[@]}" -np $np "$bin" bench precompute "$scene" --counts 200,1100 --check $extra >"$tmp/log" 2>&1 &&
       [ "$(grep -c "^check: the distributed compression equals compress() of the gathered S, bit for bit" "$tmp/log")" -eq 2 ]; then
      echo "ok   compression np $np ${extra:-default}: equal to compress() bit for bit at 200 and 1100 patches"
    else
      echo "FAIL compression np $np ${extra:-default}:"; cat "$tmp/log"; fail=1
    fi
  done
done

# expect_job_error NAME PATTERN COMMAND...: non-zero status within 60 s, exactly one line of ours on
# stderr matching PATTERN (mpirun adds its own banner), nothing written.
expect_job_error() {
  local name=$1 pattern=$2; shift 2
  time_left_for "$name"
  rm -f "$tmp/bad.radz"
  timeout "$(step_limit 60)" "$@" >"$tmp/out" 2>"$tmp/err"; local rc=$?
  local ours; ours=$(grep -c "^radiosity: error:" "$tmp/err")
  if [ $rc -eq 0 ] || [ $rc -eq 124 ] || [ "$ours" -ne 1 ] || ! grep -q "^radiosity: error: .*$pattern" "$tmp/err" ||
     grep -qi "bad_alloc\|segmentation\|core dumped" "$tmp/err" || [ -e "$tmp/bad.radz" ]; then
    echo "FAIL $name: rc=$rc, $ours error line(s):"; cat "$tmp/err"; fail=1
  else
    echo "ok   $name: $(grep "^radiosity: error:" "$tmp/err")"
  fi
}
expect_job_error "a bad scene path on rank 1" "rank 1: .*missing.obj" \
  "${run[@]}" -np 1 "$bin" precompute "$scene" "$tmp/bad.radz" "${opts[@]}" : -np 1 "$bin" precompute "$tmp/missing.obj" "$tmp/bad.radz" "${opts[@]}"
expect_job_error "ranks reading different scenes" "scene files .*differ between ranks" \
  "${run[@]}" -np 1 "$bin" precompute "$scene" "$tmp/bad.radz" "${opts[@]}" : -np 1 "$bin" precompute "$samples/CornellBox-Sphere.obj" "$tmp/bad.radz" "${opts[@]}"
expect_job_error "ranks with different options" "precompute options differ between ranks" \
  "${run[@]}" -np 1 "$bin" precompute "$scene" "$tmp/bad.radz" --patches 300 : -np 1 "$bin" precompute "$scene" "$tmp/bad.radz" --patches 301
# A rank that fails mid-precompute (issue 32), made on purpose by RADIOSITY_TEST_FAIL=R:STAGE:KIND
# (distributed/distributed.hpp): rank R runs out of memory (oom: a failed allocation), faults
# (crash: SIGSEGV) or is killed (kill: SIGKILL, as the kernel's out-of-memory killer does) as it
# enters STAGE, while the other ranks are inside that stage's collectives. Each ends with non-zero
# status within 60 s, and leaves the .radz that was there before byte for byte, with no other file
# beside it. oom and crash: exactly one line of ours, naming the rank and the stage (mpirun adds its
# own banner). kill: no process can report its own SIGKILL, so no line of ours; mpirun's report
# names the rank.
time_left_for "the failure cases"
mkdir -p "$tmp/keep"
"$bin" precompute "$scene" "$tmp/keep/old.radz" --patches 100 >"$tmp/log" 2>&1 || { echo "FAIL: the single-process file for the failure cases"; cat "$tmp/log"; fail=1; }
cp "$tmp/keep/old.radz" "$tmp/old-copy.radz"
expect_rank_failure() {  # expect_rank_failure NP R:STAGE:KIND PATTERN (PATTERN empty: no line of ours, mpirun names rank R)
  local np=$1 inject=$2 pattern=$3 name="np $1, $2"
  time_left_for "$name"
  RADIOSITY_TEST_FAIL=$inject timeout "$(step_limit 60)" "${run[@]}" -x RADIOSITY_TEST_FAIL -np "$np" "$bin" precompute "$scene" "$tmp/keep/old.radz" --patches 100 >"$tmp/out" 2>"$tmp/err"
  local rc=$? ours; ours=$(grep -c "^radiosity: error:" "$tmp/err")
  local why=""
  { [ $rc -eq 0 ] || [ $rc -eq 124 ]; } && why="status $rc"
  cmp -s "$tmp/keep/old.radz" "$tmp/old-copy.radz" || why="$why; the old .radz changed"
  [ "$(ls "$tmp/keep" | wc -l)" -eq 1 ] || why="$why; files beside it: $(ls "$tmp/keep" | tr '\n' ' ')"
  if [ -n "$pattern" ]; then
    [ "$ours" -eq 1 ] && grep -q "^radiosity: error: $pattern" "$tmp/err" || why="$why; $ours line(s) of ours, none matching '$pattern'"
  else
    [ "$ours" -eq 0 ] || why="$why; $ours line(s) of ours"
    grep -qi "rank ${inject%%:*} .*signal 9" "$tmp/err" "$tmp/out" || why="$why; mpirun does not name rank ${inject%%:*}"
  fi
  if [ -n "$why" ]; then echo "FAIL $name: $why"; cat "$tmp/err"; fail=1
  else echo "ok   $name: $(grep "^radiosity: error:" "$tmp/err" || echo "mpirun: $(grep -i "signal 9" "$tmp/err" "$tmp/out" | head -1 | sed 's/^[^:]*://')")"; fi
}
expect_rank_failure 2 "1:the transport:oom" "rank 1: out of memory in the transport"
expect_rank_failure 3 "2:simplify:oom" "rank 2: out of memory in simplify"
expect_rank_failure 3 "1:the form factors:crash" "rank 1: SIGSEGV (a fault) in the form factors"
expect_rank_failure 2 "0:the receivers and writing:oom" "rank 0: out of memory in the receivers and writing"
expect_rank_failure 2 "1:the compression:kill" ""
expect_job_error "a malformed RADIOSITY_TEST_FAIL" "RADIOSITY_TEST_FAIL must be RANK:STAGE:KIND" \
  env RADIOSITY_TEST_FAIL=one "${run[@]}" -x RADIOSITY_TEST_FAIL -np 2 "$bin" precompute "$scene" "$tmp/bad.radz" --patches 100

if [ "$sanitized" = sanitized ]; then
  echo "skip the memory limits: a sanitizer build cannot run under ulimit -v"
  exit $fail
fi
# Out of memory: a 2 GB address-space limit on each rank against 12,000 patches (the transport's
# and the compression's 16 bytes per local element of 12,000^2 / 2, 1.1 GiB, on each of 2 ranks,
# beside the MPI library's mappings).
expect_job_error "a memory limit on every rank" "needs .* MiB .*use fewer --patches or more ranks" \
  "${run[@]}" -np 2 bash -c "ulimit -v 2000000; exec \"$bin\" precompute \"$scene\" \"$tmp/bad.radz\" --patches 12000"
expect_job_error "a memory limit on rank 1 alone" "rank 1: the distributed precompute needs .* MiB" \
  "${run[@]}" -np 1 "$bin" precompute "$scene" "$tmp/bad.radz" --patches 12000 : \
  -np 1 bash -c "ulimit -v 2000000; exec \"$bin\" precompute \"$scene\" \"$tmp/bad.radz\" --patches 12000"
expect_job_error "a memory limit on one process" "needs .* MiB .*use a smaller --patches, or more ranks" \
  bash -c "ulimit -v 2000000; exec \"$bin\" precompute \"$scene\" \"$tmp/bad.radz\" --patches 12000"
exit $fail

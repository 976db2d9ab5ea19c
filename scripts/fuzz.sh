#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, ASan + UBSan; build-fuzz/) and runs them on their seed corpora.
#
#   scripts/fuzz.sh [--seconds S | --cpu-seconds C] [--timeout T] [--jobs J] [--work DIR] [TARGET ...]
#
# TARGET: obj gltf radz cli (default: all). --seconds S (default 30, what CI runs): each target runs
# S seconds of wall time, J targets at a time (--jobs, default: the number of cores). --cpu-seconds C:
# each target, one at a time, runs until its process has used C seconds of CPU (the long runs recorded in RESULTS.md; a loaded machine takes longer).
# --timeout T (default 60): an input running T seconds of wall time is a finding (a hang); libFuzzer
# counts wall time, so long runs beside other work use a larger T.
# New inputs go to DIR/TARGET (default build-fuzz/work/TARGET), never into the seeds in
# tests/fuzz/corpus/; crashes to DIR/TARGET-crash-*. A finding fails the run (exit 1) and leaves the
# input that found it; libFuzzer's log is DIR/TARGET.log, its last lines are printed.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=30 cpu=0 timeout=60 jobs=$(nproc) work=build-fuzz/work
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --cpu-seconds) cpu=$2; shift 2 ;;
    --timeout) timeout=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --work) work=$2; shift 2 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) break ;;
  esac
done
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(obj gltf radz cli)

if ! command -v clang++ >/dev/null; then echo "fuzz.sh: clang++ not found (scripts/setup.sh installs it)" >&2; exit 1; fi
cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo -DRADIOSITY_FUZZ=ON >/dev/null
cmake --build build-fuzz -j "$(nproc)" -- --no-print-directory 2>&1 | grep -E "error|Error" || true
mkdir -p "$work"

# Per target: the largest input worth mutating (the seeds' sizes; an OBJ of 16 kB has ~500 faces).
declare -A max_len=([obj]=16384 [gltf]=8192 [radz]=32768 [cli]=512)
for t in "${targets[@]}"; do
  [ -x "build-fuzz/fuzz_$t" ] || { echo "fuzz.sh: no target '$t' (obj gltf radz cli)" >&2; exit 2; }
done

# One target: runs it, then writes its one-line verdict (and a finding's log tail) to $work/$t.verdict;
# exits non-zero on a finding.
run_target() {
  local t=$1 bin=build-fuzz/fuzz_$1 rc pid used tick
  rm -f "$work/$t.verdict"
  mkdir -p "$work/$t"
  args=(-dict=tests/fuzz/$t.dict -max_len="${max_len[$t]}" -timeout="$timeout" -rss_limit_mb=4096 -malloc_limit_mb=4096
        -report_slow_units=60 -print_final_stats=1 -artifact_prefix="$work/$t-" "$work/$t" "tests/fuzz/corpus/$t")
  if [ "$cpu" -gt 0 ]; then
    "$bin" "${args[@]}" >"$work/$t.log" 2>&1 &
    pid=$!
    # Stop at C CPU-seconds (utime + stime in clock ticks, /proc/PID/stat fields 14 and 15).
    tick=$(getconf CLK_TCK)
    while kill -0 "$pid" 2>/dev/null; do
      used=$(awk -v t="$tick" '{print int(($14 + $15) / t)}' "/proc/$pid/stat" 2>/dev/null || echo 0)
      [ "$used" -ge "$cpu" ] && { kill -INT "$pid"; break; }
      echo "$used" >"$work/$t.cpu-seconds"
      sleep 10
    done
    wait "$pid" && rc=0 || rc=$?
  else
    "$bin" "${args[@]}" -max_total_time="$seconds" >"$work/$t.log" 2>&1 && rc=0 || rc=$?
  fi
  # libFuzzer exits 0 at the time limit, 72 when interrupted (SIGINT); anything else is a finding.
  # Slow units (written as slow-unit-*) are not findings: a loaded machine makes them; hangs are
  # timeouts (--timeout, default 60: a niced run on a busy machine took 27 s for an input that takes 1.6 s).
  if grep -qE "^==[0-9]+==ERROR|^SUMMARY|deadly signal|fuzz: exception|Test unit written to .*-(crash|leak|timeout|oom)-" "$work/$t.log"; then
    { echo "fuzz $t: FINDING (log: $work/$t.log)"; tail -30 "$work/$t.log"; } >"$work/$t.verdict"; return 1
  elif [ "$rc" -ne 0 ] && [ "$rc" -ne 72 ]; then
    { echo "fuzz $t: exit status $rc (log: $work/$t.log)"; tail -30 "$work/$t.log"; } >"$work/$t.verdict"; return 1
  else
    last=$(grep -E "^#[0-9]+" "$work/$t.log" | tail -1)
    execs=$(grep -E "stat::number_of_executed_units" "$work/$t.log" | awk '{print $2}')
    echo "fuzz $t: ok, ${execs:-?} executions$([ "$cpu" -gt 0 ] && echo ", $(cat "$work/$t.cpu-seconds" 2>/dev/null) CPU-seconds"); last: $last" >"$work/$t.verdict"
  fi
}

# --seconds: J targets at a time (each libFuzzer process is one thread); --cpu-seconds: one at a time.
[ "$cpu" -gt 0 ] && jobs=1
status=0 running=()
for t in "${targets[@]}"; do
  run_target "$t" &
  running+=($!)
  if [ ${#running[@]} -ge "$jobs" ]; then
    wait "${running[0]}" || status=1
    running=("${running[@]:1}")
  fi
done
for pid in "${running[@]}"; do wait "$pid" || status=1; done
for t in "${targets[@]}"; do cat "$work/$t.verdict"; done
exit $status

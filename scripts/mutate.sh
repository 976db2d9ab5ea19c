#!/usr/bin/env bash
# scripts/mutate.sh [LIST] [BUILD] [ONLY] - the mutation run (issue 31): every test able to fail.
#
# LIST (default tests/mutations.txt) holds one mutant per record, records separated by blank lines,
# each of four lines (paths relative to the repository root, so a moved file is one line to change):
#   file:    radiosity.cpp
#   find:    e.full = den > 0.0 ? std::sqrt(num / den) : 0.0;
#   replace: e.full = 0.0;
#   test:    [metrics]                      (a Catch2 selector for build/radiosity_tests, or
#            ctest:REGEX                     ctest -R REGEX in the build folder)
# `find` must occur exactly once in `file` (the text after "find: " to the end of the line, taken
# literally). Lines starting with # are comments. For each mutant: apply the edit, rebuild
# radiosity_tests (which builds the binary too), run the selected tests, expect them to FAIL,
# restore the file. The file is always restored (trap on exit and interrupt); restored files get a
# new modification time, so the next build recompiles them. A mutant that does not compile is
# reported as "no build" (an invalid mutant, neither caught nor missed). ONLY, when given, runs the
# mutants whose number (1-based) is in that comma-separated list.
# Prints one line per mutant and "caught N of M"; exits 1 if any mutant was missed or invalid.
set -u
# glibc's huge-page tunable would advise the large blocks itself, and mutant 123 (cli/huge_pages.cpp
# advising nothing) would pass its test.
unset GLIBC_TUNABLES
root=$(cd "$(dirname "$0")/.." && pwd)
list=${1:-$root/tests/mutations.txt}
build=${2:-$root/build}
only=${3:-}
jobs=${MUTATE_JOBS:-2}
limit=${MUTATE_TIMEOUT:-900}  # seconds per mutant's tests
[ -f "$list" ] || { echo "mutate.sh: no list $list" >&2; exit 2; }
[ -d "$build" ] || { echo "mutate.sh: no build folder $build (make build first)" >&2; exit 2; }
log=$(mktemp -d)
backup=""
target=""
restore() {
  if [ -n "$backup" ] && [ -f "$backup" ]; then
    cat "$backup" >"$target"  # content back, fresh mtime: the next build recompiles it
    rm -f "$backup"
    backup=""
  fi
}
trap 'restore; rm -rf "$log"' EXIT
trap 'restore; rm -rf "$log"; echo "mutate.sh: interrupted, file restored" >&2; exit 130' INT TERM

# Parse the list into parallel arrays.
files=() finds=() repls=() tests=()
parse() {
  local f="" fi="" r="" t="" have=0 line
  flush() {
    if [ $have -eq 1 ]; then
      files+=("$f"); finds+=("$fi"); repls+=("$r"); tests+=("$t")
    fi
    f="" fi="" r="" t="" have=0
  }
  while IFS= read -r line || [ -n "$line" ]; do
    case "$line" in
      '#'*) ;;
      '') flush ;;
      file:*) f=${line#file:}; f=${f#"${f%%[! ]*}"}; have=1 ;;
      find:*) fi=${line#find: } ;;
      replace:*) r=${line#replace:}; r=${r# } ;;
      test:*) t=${line#test:}; t=${t#"${t%%[! ]*}"} ;;
      *) echo "mutate.sh: cannot read line: $line" >&2; exit 2 ;;
    esac
  done <"$list"
  flush
}
parse

caught=0 total=0 missed=() invalid=()
for k in "${!files[@]}"; do
  num=$((k + 1))
  if [ -n "$only" ] && [[ ",$only," != *",$num,"* ]]; then continue; fi
  total=$((total + 1))
  target=$root/${files[$k]}
  sel=${tests[$k]}
  label="#$num ${files[$k]}: '${finds[$k]:0:60}' -> '${repls[$k]:0:40}' [$sel]"
  if [ ! -f "$target" ]; then echo "INVALID $label (no such file)"; invalid+=("$num"); continue; fi
  backup=$log/backup
  cp "$target" "$backup"
  if ! FIND=${finds[$k]} REPL=${repls[$k]} python3 - "$target" <<'PY'
import os, sys
path = sys.argv[1]
text = open(path, encoding="utf-8").read()
find, repl = os.environ["FIND"], os.environ["REPL"]
count = text.count(find)
if count != 1:
    sys.exit("found %d times" % count)
open(path, "w", encoding="utf-8").write(text.replace(find, repl))
PY
  then
    echo "INVALID $label (the text is not there exactly once)"; invalid+=("$num"); restore; continue
  fi
  if ! cmake --build "$build" -j "$jobs" --target radiosity_tests >"$log/build.txt" 2>&1; then
    echo "NO BUILD $label"; tail -5 "$log/build.txt"; invalid+=("$num"); restore; continue
  fi
  start=$(date +%s)
  if [[ $sel == ctest:* ]]; then
    (cd "$build" && timeout "$limit" ctest -R "${sel#ctest:}" -j "$jobs" >"$log/test.txt" 2>&1)
  else
    (cd "$build" && timeout "$limit" ./radiosity_tests "$sel" >"$log/test.txt" 2>&1)
  fi
  rc=$?
  secs=$(($(date +%s) - start))
  # The selector must have run something: Catch2 says "No test cases matched", ctest "No tests were found".
  if grep -q -e "No test cases matched" -e "No tests were found" "$log/test.txt"; then
    echo "INVALID $label (the selector matches no test)"; invalid+=("$num")
  elif [ $rc -ne 0 ]; then
    caught=$((caught + 1)); echo "caught  $label (${secs} s, rc $rc)"
  else
    missed+=("$num"); echo "MISSED  $label (${secs} s)"
  fi
  restore
done
# Leave the build folder matching the sources again.
cmake --build "$build" -j "$jobs" --target radiosity_tests >"$log/build.txt" 2>&1 || echo "mutate.sh: the final rebuild failed" >&2
echo "caught $caught of $total${missed:+; missed: ${missed[*]}}${invalid:+; invalid: ${invalid[*]}}"
[ $caught -eq $total ]

# tests/cli_lib.sh - what the CLI test scripts share. Expects $tmp and $fail to be set.
# expect_error NAME PATTERN COMMAND...: the command must fail (not crash) with exactly one stderr line
# "radiosity: error: ..." matching PATTERN.
expect_error() {
  local name=$1 pattern=$2; shift 2
  "$@" >"$tmp/out" 2>"$tmp/err"; local rc=$?
  local lines; lines=$(wc -l <"$tmp/err")
  if [ $rc -eq 0 ] || [ $rc -ge 128 ] || [ "$lines" -ne 1 ] || ! grep -q "^radiosity: error: .*$pattern" "$tmp/err"; then
    echo "FAIL $name: rc=$rc, $lines stderr line(s):"; cat "$tmp/err"; fail=1
  else
    echo "ok   $name: $(cat "$tmp/err")"
  fi
}

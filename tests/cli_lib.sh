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

# unit_box MTL MATERIAL FACE...: an OBJ of the unit cube's 8 corners (1 = origin, 2 = +x, 3 = +x+y,
# 4 = +y, 5-8 the same at z = 1) on stdout, with material MATERIAL of MTL and the faces given (each
# "a b c d", in the winding that decides which way it faces).
unit_box() {
  local mtl=$1 material=$2; shift 2
  printf 'mtllib %s\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nusemtl %s\n' "$mtl" "$material"
  local f
  for f in "$@"; do printf 'f %s\n' "$f"; done
}

# grey_box DIR: DIR/box.obj and DIR/box.mtl, the closed unit box faces inward, albedo 0.5.
grey_box() {
  unit_box box.mtl grey "1 5 6 2" "4 3 7 8" "1 4 8 5" "2 6 7 3" "1 2 3 4" "5 8 7 6" >"$1/box.obj"
  printf 'newmtl grey\nKd 0.5 0.5 0.5\n' >"$1/box.mtl"
}

#!/usr/bin/env bash
# tests/radz_reader.sh RADIOSITY SAMPLES - the reference reader formats/radz.py (written from
# formats/RADZ.md) against the C++ writer and reader:
#  1. on files `radiosity precompute` writes with several settings (bounces 1, 3, inf; the paper
#     preset; every encoder and order; no outliers), radz.py's y = S x equals `radiosity multiply`
#     within float rounding, for a random x, with numpy and without;
#  2. its scene hash of the sample's files equals the fingerprint the C++ loader stored;
#  3. damaged copies (truncated, a flipped byte per section, version 1, trailing bytes, a reserved
#     field, a forged patch count with valid checksums) are refused by both readers, and the
#     undamaged file by neither.
set -u
export PYTHONDONTWRITEBYTECODE=1
bin=$1 samples=$2
here=$(cd "$(dirname "$0")" && pwd)
py=/usr/bin/python3
[ -x "$py" ] || py=python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0
obj=$samples/CornellBox-Original.obj
i=0
while read -r name args; do
  i=$((i + 1))
  f=$tmp/$name.radz
  # shellcheck disable=SC2086
  "$bin" precompute "$obj" "$f" $args >/dev/null 2>&1 || { echo "FAIL $name: precompute $args"; fail=1; continue; }
  "$py" "$here/radz_reader_check.py" "$bin" "$f" "$i" || fail=1
done <<'RUNS'
default --patches 300
bounces1 --patches 100 --bounces 1
bounces3-paper --patches 200 --bounces 3 --preset paper
inf-squish-none --patches 150 --bounces inf --encoder squish --order none
stb-morton-nooutliers --patches 120 --encoder stb --order morton --outliers 0
RUNS
"$py" "$here/radz_reader_check.py" --scene-hash "$bin" "$tmp/default.radz" "$obj" "${obj%.obj}.mtl" || fail=1
"$py" "$here/radz_reader_check.py" --damage "$bin" "$tmp/default.radz" || fail=1
exit $fail

#!/usr/bin/env bash
# tests/radz_value_rules.sh RADIOSITY SAMPLES - RADZ.md's value rules, each broken alone in a copy
# with valid checksums (radz_reader_check.py --damage-values: HEAD's channels, outlier rule,
# encoder and order ids, max, shift, outliers per row, sample count; PTCH's area, normal, albedo,
# emission and voxel order; EMIT's sign; SKYV's range; PERM; OUTL's row ranges and column order):
# both readers, radiosity's read_radz and formats/radz.py, refuse each for that rule's reason and
# accept the limits. On two files with a final gather: 65 patches at 1 outlier a row, 300 at 5.
set -u
export PYTHONDONTWRITEBYTECODE=1
bin=$1 samples=$2
here=$(cd "$(dirname "$0")" && pwd)
py=/usr/bin/python3
[ -x "$py" ] || py=python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0
while read -r name args; do
  # shellcheck disable=SC2086
  "$bin" precompute "$samples/CornellBox-Original.obj" "$tmp/$name.radz" $args >/dev/null 2>&1 || { echo "FAIL $name: precompute $args"; fail=1; continue; }
  "$py" "$here/radz_reader_check.py" --damage-values "$bin" "$tmp/$name.radz" || fail=1
done <<'RUNS'
small --patches 60 --gather-rays 64 --gather-subdivision 1 --gather-bounces 2 --gather-cells 15
default --patches 300 --gather-rays 64
RUNS
exit $fail

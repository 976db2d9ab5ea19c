#!/usr/bin/env bash
# tests/radz_reader.sh RADIOSITY SAMPLES - the reference reader formats/radz.py (written from
# formats/RADZ.md) against the C++ writer and reader:
#  1. on files `radiosity precompute` writes with several settings (bounces 1, 3, inf; the paper
#     preset; every encoder and order; no outliers; both transfer kinds, `--transfer gather` with
#     its options and `--transfer patches`, on three scenes), radz.py's y = S x equals `radiosity
#     multiply` within float rounding, for a random x, with numpy and without;
#  2. on each file, radz.py's lookup equals `radiosity lookup` on the 2000 points `radiosity points`
#     writes, on 600 of them moved by up to half a receiver cell and on 528 random off-surface and
#     far queries (same count and receivers, weights within 1e-5; the byte-identical count is printed),
#     and its receivers' light agrees with and without numpy;
#  3. end to end without lights, `radiosity render --bake` (per corner: emission + albedo / pi x the
#     transfer of E) equals radz.py's S x, receivers' light and lookup, with and without a sky, for
#     both kinds; and its scene hash of the sample's files equals the fingerprint the C++ loader
#     stored;
#  4. damaged copies (truncated, a flipped byte per section, version 1, trailing bytes, a reserved
#     field, a forged patch count with valid checksums) are refused by both readers, and the
#     undamaged file by neither;
#  5. copies that break one rule of version 3 with every checksum recomputed (version 2, FPRT,
#     RECV, TMAP, GATH of both kinds) are refused by both readers, and copies the format allows
#     (a TMAP with one triangle more, which only a renderer refuses; an unknown section; another
#     section order) accepted by both;
#  6. 1 and 2 again without numpy (RADZ_NO_NUMPY=1) on the two smallest files;
#  7. the scene hash rules of RADZ.md, one small scene each (map_Kd options, spaces, a subfolder, a
#     repeated map, an MTL in another folder, mtllib's names, percent-encoded glTF URIs): radz.py's
#     scene_files + scene_hash from the scene file alone equal the C++ loader's stored hash;
#  8. copies that break the layout (section offsets, padding, bytes after the end), the table (a tag
#     twice, another tag's checksum), HEAD's bounces, FPRT against HEAD, PTCH's sample normals,
#     SCAL's sign and the 2^24-voxel limit, refused by both readers (the limits themselves accepted),
#     and multiply's X of the wrong size or with non-finite values refused by both;
#  9. OUTL with 4-byte columns (n > 65,536) through radz.py's encoder and decoder, synthetic;
# 10. PRTT (PRT's transfer vectors, `precompute --method prt`): both readers accept the written file
#     and agree on its receivers' mean irradiance under a sky of 1, and refuse copies that break one
#     of its rules (checksums recomputed).
# The value rules of HEAD, PTCH, EMIT, SKYV, PERM and OUTL have their own, quicker test
# (tests/radz_value_rules.sh).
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
while read -r name scene args; do
  i=$((i + 1))
  f=$tmp/$name.radz
  # shellcheck disable=SC2086
  "$bin" precompute "$samples/$scene" "$f" $args >/dev/null 2>&1 || { echo "FAIL $name: precompute $args"; fail=1; continue; }
  "$py" "$here/radz_reader_check.py" "$bin" "$f" "$i" "$samples/$scene" || fail=1
done <<'RUNS'
default CornellBox-Original.obj --patches 300
bounces1 CornellBox-Original.obj --patches 100 --bounces 1 --transfer patches
bounces3-paper CornellBox-Original.obj --patches 200 --bounces 3 --preset paper
inf-squish-none CornellBox-Original.obj --patches 150 --bounces inf --encoder squish --order none --transfer patches
stb-morton-nooutliers CornellBox-Original.obj --patches 120 --encoder stb --order morton --outliers 0 --transfer patches
gather-small CornellBox-Original.obj --patches 60 --transfer gather --gather-rays 64 --gather-subdivision 1 --gather-bounces 2 --gather-cells 15
patches CornellBox-Original.obj --patches 100 --transfer patches
door-gather TwoRooms-door.obj --patches 150 --gather-rays 128 --gather-subdivision 3 --gather-bounces 1
rooms-patches TwoRooms.obj --patches 150 --transfer patches
sphere-patches CornellBox-Sphere.obj --patches 120 --transfer patches
RUNS
for run in "patches CornellBox-Original.obj" "gather-small CornellBox-Original.obj" "door-gather TwoRooms-door.obj" \
           "sphere-patches CornellBox-Sphere.obj"; do
  set -- $run
  [ -f "$tmp/$1.radz" ] && { "$py" "$here/radz_reader_check.py" --bake "$bin" "$tmp/$1.radz" "$samples/$2" || fail=1; }
done
check() {  # check FILE ARGS...: radz_reader_check.py ARGS if FILE was written (else precompute failed)
  [ -f "$1" ] || return 0
  shift
  "$py" "$here/radz_reader_check.py" "$@" || fail=1
}
check "$tmp/default.radz" --scene-hash "$bin" "$tmp/default.radz" "$obj" "${obj%.obj}.mtl"
"$py" "$here/radz_reader_check.py" --scene-hash-cases "$bin" "$samples" || fail=1
"$py" "$here/radz_reader_check.py" --outl || fail=1
"$bin" precompute "$samples/CornellBox-Daylight.obj" "$tmp/prt.radz" --patches 60 --gather-rays 64 --method prt --prt-bounces 2 >/dev/null 2>&1 ||
  { echo "FAIL prt: precompute --method prt"; fail=1; }
check "$tmp/prt.radz" --prt "$bin" "$tmp/prt.radz"
check "$tmp/gather-small.radz" --damage-rules "$bin" "$tmp/gather-small.radz"
check "$tmp/default.radz" --damage-rules "$bin" "$tmp/default.radz"
check "$tmp/patches.radz" --damage-rules "$bin" "$tmp/patches.radz"
check "$tmp/gather-small.radz" --damage "$bin" "$tmp/gather-small.radz"
check "$tmp/gather-small.radz" --damage-transfer "$bin" "$tmp/gather-small.radz"
check "$tmp/patches.radz" --damage-transfer "$bin" "$tmp/patches.radz" kind-only
for name in patches gather-small; do
  RADZ_NO_NUMPY=1 check "$tmp/$name.radz" "$bin" "$tmp/$name.radz" 99 "$obj"
done
exit $fail

#!/usr/bin/env bash
# Every bad input to the CLI gives exactly one error line on stderr, a non-zero exit, and no output file.
set -u
bin=$1; samples=$2
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
source "$(dirname "$0")/cli_lib.sh"
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n' >"$tmp/bad-index.obj"
printf 'v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n' >"$tmp/nan.obj"
printf '{"asset": {"version": "2.0"}, "nodes": [' >"$tmp/broken.gltf"
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n' >"$tmp/ok.obj"
cp "$tmp/ok.obj" "$tmp/x.stl"
expect_error missing-file "no such file" "$bin" patches "$tmp/none.obj" "$tmp/p1.obj"
expect_error unknown-ext "unknown scene format" "$bin" patches "$tmp/x.stl" "$tmp/p2.obj"
expect_error bad-index "bad-index.obj:4: vertex index 7 out of range" "$bin" patches "$tmp/bad-index.obj" "$tmp/p3.obj"
expect_error nan "nan.obj:2: non-finite" "$bin" patches "$tmp/nan.obj" "$tmp/p4.obj"
expect_error broken-gltf "broken.gltf" "$bin" info "$tmp/broken.gltf"
expect_error bad-patches "--patches must be a whole number" "$bin" patches "$tmp/ok.obj" "$tmp/p5.obj" --patches -3
expect_error bad-patches-text "--patches must be a whole number" "$bin" patches "$tmp/ok.obj" "$tmp/p6.obj" --patches many
expect_error unknown-option "unknown option '--fast'" "$bin" patches "$tmp/ok.obj" "$tmp/p7.obj" --fast
expect_error missing-value "needs a value" "$bin" bench formfactors "$tmp/ok.obj" --rays
expect_error unknown-command "unknown command" "$bin" frobnicate
expect_error unwritable "cannot write" "$bin" patches "$tmp/ok.obj" "$tmp/no/such/dir/p.obj"
# .radz files: a good one, then damaged copies.
"$bin" precompute "$samples/CornellBox-Original.obj" "$tmp/good.radz" --patches 100 >/dev/null 2>&1 || { echo "FAIL: precompute"; fail=1; }
head -c 1000 "$tmp/good.radz" >"$tmp/truncated.radz"
cp "$tmp/good.radz" "$tmp/flipped.radz"; printf '\xff' | dd of="$tmp/flipped.radz" bs=1 seek=5000 conv=notrunc 2>/dev/null
printf 'not a radz file at all, just text\n' >"$tmp/text.radz"
expect_error truncated-radz "truncated" "$bin" inspect "$tmp/truncated.radz"
expect_error corrupt-radz "checksum mismatch" "$bin" inspect "$tmp/flipped.radz"
expect_error not-radz "wrong magic" "$bin" export-dds "$tmp/text.radz" "$tmp/p8.dds"
expect_error missing-radz "cannot open" "$bin" inspect "$tmp/none.radz"
expect_error radz-extension "must end in .radz" "$bin" precompute "$tmp/ok.obj" "$tmp/p9.txt"
expect_error bad-bounces "--bounces must be a whole number" "$bin" precompute "$tmp/ok.obj" "$tmp/p10.radz" --bounces 0
expect_error bad-shift "--shift must be" "$bin" precompute "$tmp/ok.obj" "$tmp/p11.radz" --shift -2
expect_error bad-order "--order must be" "$bin" precompute "$tmp/ok.obj" "$tmp/p12.radz" --order random
expect_error bad-sky "--sky radiance must not be negative" "$bin" "$tmp/ok.obj" "$tmp/p13.png" --sky 1,-1,1
expect_error bad-sky-count "--sky needs 3" "$bin" "$tmp/ok.obj" "$tmp/p14.png" --sky 1,1
# The transfer's options and the lookup's files.
expect_error bad-transfer "--transfer must be gather or patches" "$bin" precompute "$tmp/ok.obj" "$tmp/p16.radz" --transfer voxel
expect_error bad-gather-rays "--gather-rays must be a whole number" "$bin" precompute "$tmp/ok.obj" "$tmp/p17.radz" --gather-rays 0
expect_error bad-gather-bounces "--gather-bounces must be a whole number" "$bin" precompute "$tmp/ok.obj" "$tmp/p18.radz" --gather-bounces 17
expect_error gather-option-alone "need --transfer gather" "$bin" precompute "$tmp/ok.obj" "$tmp/p19.radz" --transfer patches --gather-rays 64
expect_error bad-gather-cells "--gather-cells must be a whole number" "$bin" precompute "$tmp/ok.obj" "$tmp/p25.radz" --gather-cells 0
expect_error gather-grid-too-big "more than the .radz limit" "$bin" precompute "$samples/CornellBox-Original-fixed.obj" "$tmp/p28.radz" \
  --patches 50 --gather-cells 1000
expect_error bad-image "--image must be cpu, gl or auto" "$bin" "$tmp/ok.obj" "$tmp/p20.png" --image vulkan
expect_error bad-direct "--direct must be cpu, gl or auto" "$bin" "$tmp/ok.obj" "$tmp/p21.png" --direct gpu
expect_error bad-gather-near "--gather-near needs a distance in receiver cells >= 0" "$bin" "$tmp/ok.obj" "$tmp/p21b.png" --gather-near -1
expect_error nan-gather-near "--gather-near: .nan. is not a number" "$bin" "$tmp/ok.obj" "$tmp/p21c.png" --gather-near nan
head -c 27 /dev/zero >"$tmp/short.q"
expect_error lookup-partial "whole 28-byte queries" "$bin" lookup "$tmp/good.radz" "$tmp/short.q" "$tmp/p22.w"
printf '\377\377\377\377\000\000\000\000\000\000\000\000\000\000\000\000\000\000\000\000\000\000\200\077\000\000\000\000' >"$tmp/far.q"  # triangle 0xFFFFFFFF, normal (0, 1, 0)
expect_error lookup-triangle "names triangle" "$bin" lookup "$tmp/good.radz" "$tmp/far.q" "$tmp/p23.w"
# multiply's X (RADZ.md): exactly n x 3 floats, every one finite. n is HEAD's first field; HEAD is the
# first section, right after the 13-entry table (offset 32 + 13 x 24 = 344).
n=$(od -An -tu4 -j344 -N4 "$tmp/good.radz" | tr -d ' ')
head -c $((12 * n - 4)) /dev/zero >"$tmp/short.x"
head -c $((12 * n)) /dev/zero | tr '\000' '\377' >"$tmp/nan.x"  # 0xFFFFFFFF: NaN
expect_error multiply-size "must hold exactly" "$bin" multiply "$tmp/good.radz" "$tmp/short.x" "$tmp/p26.y"
expect_error multiply-nan "non-finite" "$bin" multiply "$tmp/good.radz" "$tmp/nan.x" "$tmp/p27.y"
expect_error points-count "COUNT must be a whole number" "$bin" points "$tmp/ok.obj" 0 "$tmp/p24.q"
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\rf 1 2 4\n' >"$tmp/cr.obj"
expect_error lone-cr "cr.obj:4: vertex index 4 out of range" "$bin" info "$tmp/cr.obj"
printf 'v 0 0 0\nv 1 0 0\000\nv 0 1 0\nf 1 2 3\n' >"$tmp/nul.obj"
expect_error nul-byte "nul.obj:2: NUL byte" "$bin" info "$tmp/nul.obj"
printf 'v 0 0 0\nv 3e38 0 0\nv 0 3e38 0\nf 1 2 3\n' >"$tmp/fmax.obj"
expect_error huge-coordinates "beyond 1e18" "$bin" "$tmp/fmax.obj" "$tmp/p15.png"
# --method prt: its options' ranges, distant light only.
expect_error bad-sh-order "--sh-order must be a whole number in \[1, 4\]" "$bin" "$tmp/ok.obj" "$tmp/p29.png" --method prt --sh-order 0
expect_error huge-sh-order "--sh-order must be a whole number" "$bin" "$tmp/ok.obj" "$tmp/p30.png" --method prt --sh-order 99999999999999999999
expect_error bad-prt-bounces "--prt-bounces must be a whole number" "$bin" "$tmp/ok.obj" "$tmp/p31.png" --method prt --prt-bounces 100000
expect_error bad-prt-direct "--prt-direct must be shadow or sh" "$bin" "$tmp/ok.obj" "$tmp/p32.png" --method prt --prt-direct both
expect_error sh-order-elsewhere "--sh-order does not apply to --method radiosity" "$bin" "$tmp/ok.obj" "$tmp/p33.png" --sh-order 3
expect_error prt-emitters "emissive triangles" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/p34.png" --method prt --size 8x8
expect_error prt-point-light "not directional" "$bin" "$samples/CornellBox-Daylight.obj" "$tmp/p35.png" --method prt --size 8x8 \
  --patches 50 --light point:0,1,0:1,1,1
expect_error bad-vct-grid "--vct-grid must be a whole number in \[2, 256\]" "$bin" "$tmp/ok.obj" "$tmp/p36.png" --method vct --vct-grid 1
expect_error huge-vct-grid "--vct-grid must be a whole number in \[2, 256\]" "$bin" "$tmp/ok.obj" "$tmp/p37.png" --method vct --vct-grid 100000
expect_error vct-grid-elsewhere "--vct-grid does not apply to --method lpv" "$bin" "$tmp/ok.obj" "$tmp/p38.png" --method lpv --vct-grid 32
expect_error bad-vct-bounces "--vct-bounces must be a whole number in \[0, 64\]" "$bin" "$tmp/ok.obj" "$tmp/p38b.png" --method vct --vct-bounces 65
# PRT from a .radz (section PRTT): what precompute --method prt refuses, and render's checks.
day=$samples/CornellBox-Daylight.obj
"$bin" precompute "$day" "$tmp/prt.radz" --patches 60 --method prt --gather-rays 64 --prt-bounces 2 >/dev/null 2>&1 || { echo "FAIL: precompute --method prt"; fail=1; }
"$bin" precompute "$day" "$tmp/plain.radz" --patches 60 --gather-rays 64 >/dev/null 2>&1 || { echo "FAIL: precompute"; fail=1; }
size=$(stat -c %s "$tmp/prt.radz")
cp "$tmp/prt.radz" "$tmp/prt-flipped.radz"; printf '\x55' | dd of="$tmp/prt-flipped.radz" bs=1 seek=$((size - 9)) conv=notrunc 2>/dev/null
expect_error precompute-method "precompute --method must be radiosity or prt" "$bin" precompute "$day" "$tmp/p40.radz" --method vct
expect_error sh-order-no-prt "are for precompute --method prt" "$bin" precompute "$day" "$tmp/p41.radz" --sh-order 3
expect_error prt-patches-transfer "needs the final gather's receivers" "$bin" precompute "$day" "$tmp/p42.radz" --method prt --transfer patches
expect_error prt-precompute-emitters "emissive triangles" "$bin" precompute "$samples/CornellBox-Original-fixed.obj" "$tmp/p43.radz" --method prt --patches 50
expect_error precompute-sh-order "--sh-order must be a whole number in \[1, 4\]" "$bin" precompute "$day" "$tmp/p44.radz" --method prt --sh-order 5
expect_error render-prt-no-section "has no PRT transfer vectors (section PRTT)" "$bin" render "$day" "$tmp/plain.radz" "$tmp/p45.png" --method prt
expect_error render-prt-order "holds SH order 3 transfer vectors, not --sh-order 4" "$bin" render "$day" "$tmp/prt.radz" "$tmp/p46.png" --method prt --sh-order 4
expect_error render-prt-bounces "holds transfer vectors of 2 bounces" "$bin" render "$day" "$tmp/prt.radz" "$tmp/p47.png" --method prt --prt-bounces 16
expect_error render-prt-corrupt "section PRTT checksum mismatch" "$bin" render "$day" "$tmp/prt-flipped.radz" "$tmp/p48.png" --method prt
expect_error render-prt-scene "another scene" "$bin" render "$samples/CornellBox-Original-fixed.obj" "$tmp/prt.radz" "$tmp/p49.png" --method prt
# A PRTT breaking a rule of its own with valid checksums (receiver 0's band-0 T0 set to -1, RADZ.md
# "Which tool applies which steps"): inspect and render --method prt refuse it (step 8), render of
# the radiosity method reads the file (steps 1-7 check PRTT by its checksum only).
py=/usr/bin/python3; [ -x "$py" ] || py=python3
PYTHONDONTWRITEBYTECODE=1 "$py" -c "
import struct, sys
sys.path.insert(0, '$(dirname "$0")')
import radz_reader_check as r
data = open('$tmp/prt.radz', 'rb').read()
open('$tmp/prt-rule.radz', 'wb').write(r.edited(data, 'PRTT', lambda b: struct.pack_into('<f', b, 24, -1.0)))
" || { echo "FAIL: editing PRTT"; fail=1; }
expect_error inspect-prtt-rule "band-0 shadowed transfer outside" "$bin" inspect "$tmp/prt-rule.radz"
expect_error render-prtt-rule "band-0 shadowed transfer outside" "$bin" render "$day" "$tmp/prt-rule.radz" "$tmp/p52.png" --method prt
"$bin" render "$day" "$tmp/prt-rule.radz" "$tmp/p53.png" --sky 1,1,1 --size 8x8 --quiet 2>"$tmp/err" &&
  echo "ok   render-prtt-checksum-only: the radiosity method reads the file" ||
  { echo "FAIL render-prtt-checksum-only: $(cat "$tmp/err")"; fail=1; }
expect_error bad-pt-bounces "--pt-bounces must be a whole number in \[1, 63\]" "$bin" "$tmp/ok.obj" "$tmp/p50.png" --method pathtrace --pt-bounces 0
expect_error pt-bounces-elsewhere "--pt-bounces does not apply to --method vct" "$bin" "$tmp/ok.obj" "$tmp/p51.png" --method vct --pt-bounces 1
for k in 45 46 47 48 49 50 51 52; do [ -e "$tmp/p$k.png" ] && { echo "FAIL: p$k.png was written"; fail=1; }; done
for k in 40 41 42 43 44; do [ -e "$tmp/p$k.radz" ] && { echo "FAIL: p$k.radz was written"; fail=1; }; done
for k in 29 30 31 32 33 34 35 36 37 38; do [ -e "$tmp/p$k.png" ] && { echo "FAIL: p$k.png was written"; fail=1; }; done
for k in 13 14 15 20 21; do [ -e "$tmp/p$k.png" ] && { echo "FAIL: p$k.png was written"; fail=1; }; done
# A missing output folder, for every output, is refused before any precompute (issue 34): nothing
# on stdout (a precompute prints its "precompute: N patches" line before any output is written).
for out in "x.png" "--bake nodir/x.glb" "--stats nodir/x.json" "--radz nodir/x.radz"; do
  if [ "$out" = "x.png" ]; then set -- "$tmp/nodir/x.png"; else set -- "$tmp/y.png" ${out%% *} "$tmp/${out#* }"; fi
  expect_error "missing-folder-${out%% *}" "cannot write: no folder" "$bin" "$samples/CornellBox-Original-fixed.obj" "$@" --patches 100
  [ -s "$tmp/out" ] && { echo "FAIL: missing folder for $out refused after work was done: $(head -1 "$tmp/out")"; fail=1; }
done
expect_error missing-folder-precompute "cannot write: no folder" "$bin" precompute "$samples/CornellBox-Original-fixed.obj" "$tmp/nodir/x.radz"
[ -e "$tmp/y.png" ] && { echo "FAIL: y.png was written"; fail=1; }

expect_error bake-not-glb "must end in .glb" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --bake "$tmp/z.gltf"
expect_error lightmap-density-zero "--lightmap-density must be a positive" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --bake "$tmp/z.glb" --lightmap-density 0
expect_error lightmap-density-nan "--lightmap-density: .nan. is not a number" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --bake "$tmp/z.glb" --lightmap-density nan
expect_error lightmap-texels-small "--lightmap-texels" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --bake "$tmp/z.glb" --lightmap-texels 10
# A density no atlas holds: refused before the precompute (under a second), nothing written.
start=$(date +%s.%N)
expect_error lightmap-density-huge "more than a 8192 x 8192 atlas holds" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/zz.png" --bake "$tmp/zz.glb" --lightmap-density 1e20
expect_error lightmap-density-large "more than a 8192 x 8192 atlas holds" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/zz.png" --bake "$tmp/zz.glb" --lightmap-density 1e5
took=$(echo "$(date +%s.%N) - $start" | bc)
[ "$(echo "$took < 2" | bc)" = 1 ] || { echo "FAIL: the too large lightmaps took $took s to refuse (want under a second each)"; fail=1; }
for f in zz.png zz.glb zz-lightmap.exr zz-unlit.glb; do [ -e "$tmp/$f" ] && { echo "FAIL: a refused bake left $f"; fail=1; }; done
expect_error bake-name-collision "which is also an output" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/zz-lightmap.exr" --bake "$tmp/zz.glb"
expect_error lightmap-both "give one" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/zz.png" --bake "$tmp/zz.glb" --lightmap-density 8 --lightmap-texels 4096
expect_error lightmap-without-bake "need --bake" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --lightmap-density 8
expect_error tone-unknown "--tone must be linear or reinhard" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --tone filmic
expect_error exposure-huge "--exposure must be within" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/z.png" --exposure 1e9
[ -e "$tmp/z.glb" ] || [ -e "$tmp/z-unlit.glb" ] || [ -e "$tmp/z-lightmap.exr" ] && { echo "FAIL: a refused bake wrote a file"; fail=1; }
[ -e "$tmp/z.png" ] || [ -e "$tmp/z.gltf" ] && { echo "FAIL: z.png or z.gltf was written"; fail=1; }

# Light beyond 32-bit floats (issue 32): refused as given, or where its products overflow, before
# any image is written.
expect_error light-beyond-float "beyond a 32-bit float's range" "$bin" "$samples/CornellBox-Original.obj" "$tmp/huge1.png" --size 8x8 \
  --patches 50 --light point:0,1,0:1,1,1e40
expect_error light-overflow "not finite (NaN or infinity)" "$bin" "$samples/CornellBox-Original-fixed.obj" "$tmp/huge2.exr" --size 8x8 \
  --patches 50 --light point:0,1,0:1,1,1e38 --bake "$tmp/huge2.glb"
for f in huge1.png huge2.exr huge2.glb; do [ -e "$tmp/$f" ] && { echo "FAIL: $f was written"; fail=1; }; done
for f in p16.radz p17.radz p18.radz p19.radz p25.radz p28.radz p22.w p23.w p24.q p26.y p27.y; do [ -e "$tmp/$f" ] && { echo "FAIL: $f was written"; fail=1; }; done
for k in 8 9 10 11 12; do [ -e "$tmp/p$k.dds" ] || [ -e "$tmp/p$k.radz" ] && { echo "FAIL: output $k was written"; fail=1; }; done
for k in 1 2 3 4 5 6 7; do [ -e "$tmp/p$k.obj" ] && { echo "FAIL: p$k.obj was written"; fail=1; }; done
ls "$tmp" | grep -q '\.tmp$' && { echo "FAIL: temporary file left behind"; fail=1; }
exit $fail

#!/usr/bin/env bash
# The one-shot CLI on the bundled sample: readable PNG and EXR, a reusable .radz, a stale .radz
# detected, and bad render options refused with one error line.
set -u
bin=$1; samples=$2
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
source "$(dirname "$0")/cli_lib.sh"
scene="$samples/CornellBox-Original-fixed.obj"   # the copy without duplicate faces: no warning lines
view=(--camera 0,1,6.8,0,1,0 --fov 19.5 --size 64x64 --patches 300)
"$bin" "$scene" "$tmp/a.png" "${view[@]}" --radz "$tmp/a.radz" --quiet || { echo "FAIL: one-shot PNG"; fail=1; }
"$bin" "$scene" "$tmp/a.exr" "${view[@]}" --radz "$tmp/a.radz" --light point:0,1.5,0.5:2,2,2 --bake "$tmp/a.glb" \
  --stats "$tmp/a.json" >"$tmp/log" || { echo "FAIL: one-shot EXR"; fail=1; }
"$bin" info "$tmp/a.glb" | grep -q "triangles  36" || { echo "FAIL: the baked glTF does not load with 36 triangles"; fail=1; }
grep -q '"matvec_cpu"' "$tmp/a.json" || { echo "FAIL: --stats lacks the stage times"; fail=1; }
grep -q "reusing" "$tmp/log" || { echo "FAIL: --radz was not reused"; fail=1; }
# One frame and no --radz: S is not formed (its series summed for the frame's light instead), and
# the image is the compressed S's within the compression's error (1% in blocks here); --frames 2
# forms it again.
"$bin" "$scene" "$tmp/series.exr" "${view[@]}" --light point:0,1.5,0.5:2,2,2 --stats "$tmp/series.json" >"$tmp/log" 2>&1 ||
  { echo "FAIL: one-shot without --radz"; cat "$tmp/log"; fail=1; }
grep -q "S not formed" "$tmp/log" && grep -q '"series_cpu"' "$tmp/series.json" && ! grep -q '"matvec_cpu"' "$tmp/series.json" ||
  { echo "FAIL: the one-shot without --radz formed S (or did not say it did not)"; cat "$tmp/log"; fail=1; }
"$bin" diff "$tmp/series.exr" "$tmp/a.exr" | awk '/blocks/ { b = $NF + 0 } END { exit !(b > 0 && b < 0.01) }' ||
  { echo "FAIL: the series' image is not the compressed S's within 1% (blocks): $("$bin" diff "$tmp/series.exr" "$tmp/a.exr" | head -1)"; fail=1; }
"$bin" "$scene" "$tmp/two_%d.exr" "${view[@]}" --frames 2 >"$tmp/log" 2>&1 && grep -q "bits per matrix element" "$tmp/log" ||
  { echo "FAIL: --frames 2 did not form S"; cat "$tmp/log"; fail=1; }
"$bin" "$scene" "$tmp/shift.exr" "${view[@]}" --shift 20 >"$tmp/log" 2>&1 && grep -q "bits per matrix element" "$tmp/log" ||
  { echo "FAIL: a compression option (--shift) did not form the compressed S"; cat "$tmp/log"; fail=1; }
# Past the series' term limit the one-shot forms the dense S: a closed box of albedo 0.99 (about
# 1,400 terms to 1e-6 against the limit of 256 at 150 patches), its frame time named dense_cpu, and
# its image the compressed S's within 1% in blocks.
mkdir -p "$tmp/hi"
unit_box hi.mtl white "1 5 6 2" "4 3 7 8" "1 4 8 5" "2 6 7 3" "1 2 3 4" "5 8 7 6" >"$tmp/hi/hi.obj"
printf 'newmtl white\nKd 0.99 0.99 0.99\n' >"$tmp/hi/hi.mtl"
hi=(--camera 0.5,0.5,0.95,0.5,0.45,0 --fov 60 --size 32x24 --patches 150 --light point:0.5,0.8,0.5:1,1,1)
"$bin" "$tmp/hi/hi.obj" "$tmp/hi/dense.exr" "${hi[@]}" --stats "$tmp/hi/dense.json" >"$tmp/log" 2>&1 && grep -q '"dense_cpu"' "$tmp/hi/dense.json" ||
  { echo "FAIL: past the term limit the one-shot did not form the dense S"; cat "$tmp/log"; fail=1; }
"$bin" "$tmp/hi/hi.obj" "$tmp/hi/radz.exr" "${hi[@]}" --radz "$tmp/hi/hi.radz" --quiet &&
  "$bin" diff "$tmp/hi/dense.exr" "$tmp/hi/radz.exr" | awk '/blocks/ { b = $NF + 0 } END { exit !(b < 0.01) }' ||
  { echo "FAIL: the dense S's image is not the compressed S's within 1%: $("$bin" diff "$tmp/hi/dense.exr" "$tmp/hi/radz.exr" | head -1)"; fail=1; }
for f in a.png a.exr; do
  info=$(oiiotool --info "$tmp/$f" 2>&1) || { echo "FAIL: $f unreadable: $info"; fail=1; }
  echo "$info" | grep -q "64 x   64" || { echo "FAIL: $f has the wrong size: $info"; fail=1; }
done
# The image is not black: mean of the EXR above 0.05.
mean=$(oiiotool "$tmp/a.exr" --printstats 2>/dev/null | sed -n 's/.*Stats Avg: *\([0-9.e+-]*\).*/\1/p' | head -1)
awk -v m="${mean:-0}" 'BEGIN { exit !(m > 0.05) }' || { echo "FAIL: image mean ${mean:-?} too dark"; fail=1; }
# diff and compare: the path tracer against itself is exact; compare writes its table, chart and sheet.
"$bin" "$scene" "$tmp/pt.exr" --camera 0,1,6.8,0,1,0 --fov 19.5 --size 32x32 --method pathtrace --spp 4 --quiet || { echo "FAIL: pathtrace"; fail=1; }
"$bin" diff "$tmp/pt.exr" "$tmp/pt.exr" | grep -q "full resolution 0.0000, 8x8 blocks (capped at 1) 0.0000" || { echo "FAIL: diff of an image with itself"; fail=1; }
"$bin" compare "$scene" --out "$tmp/cmp" --camera 0,1,6.8,0,1,0 --fov 19.5 --size 32x32 --max-spp 8 --counts 100 --baselines 0 --quiet || { echo "FAIL: compare"; fail=1; }
rows=$(($(wc -l <"$tmp/cmp/results.csv") - 1))
[ "$rows" -eq 15 ] || { echo "FAIL: compare wrote $rows rows, expected 3 path tracer + 8 classic + dense + 2 compressed + 1 with the patch transfer"; fail=1; }
for f in chart.svg sheet.svg reference.exr; do [ -s "$tmp/cmp/$f" ] || { echo "FAIL: compare did not write $f"; fail=1; }; done
# With the per-frame baselines: 4 VCT, 9 LPV and 4 VPL rows more, and the Fig. 7 sheet.
"$bin" compare "$scene" --out "$tmp/cmp2" --camera 0,1,6.8,0,1,0 --fov 19.5 --size 16x16 --max-spp 8 --counts 50 --quiet || { echo "FAIL: compare with baselines"; fail=1; }
rows=$(($(wc -l <"$tmp/cmp2/results.csv") - 1))
[ "$rows" -eq 32 ] || { echo "FAIL: compare with baselines wrote $rows rows, expected 15 + 4 VCT + 9 LPV + 4 VPL"; fail=1; }
[ "$(grep -c '^vct,' "$tmp/cmp2/results.csv")" -eq 4 ] || { echo "FAIL: compare lacks the VCT rows"; fail=1; }
[ "$(grep -c '^prt,' "$tmp/cmp2/results.csv")" -eq 0 ] || { echo "FAIL: compare drew PRT rows for a scene with emitters"; fail=1; }
[ "$(grep -c '^lpv,' "$tmp/cmp2/results.csv")" -eq 9 ] || { echo "FAIL: compare lacks the LPV rows"; fail=1; }
[ "$(grep -c '^vpl,' "$tmp/cmp2/results.csv")" -eq 4 ] || { echo "FAIL: compare lacks the VPL rows"; fail=1; }
[ -s "$tmp/cmp2/fig7.svg" ] || { echo "FAIL: compare did not write fig7.svg"; fail=1; }
# The contact sheets' labels (issue 34, point 7): a header says what the figures under the images
# are, each figure is named, and no label runs into the next cell's (widths at 0.62 em a character
# of the 11 px font, DejaVu Sans's widest digits and lower case; cells in a row are left-aligned).
for sheet in "$tmp/cmp2/sheet.svg" "$tmp/cmp2/fig7.svg"; do
  /usr/bin/python3 - "$sheet" <<'PY' || fail=1
import math, re, sys
svg = open(sys.argv[1]).read()
texts = [(float(x), float(y), t) for x, y, t in re.findall(r"<text x='([0-9.]+)' y='([0-9.]+)'>([^<]*)</text>", svg)]
header = [t for x, y, t in texts if "8 x 8 blocks and at full resolution, time per frame" in t]
cells = [(x, y, t) for x, y, t in texts if not header or t != header[0]]
overlaps = []
for x, y, t in cells:
    right = x + math.ceil(len(t) * 11 * 0.62)
    nxt = [x2 for x2, y2, _ in cells if y2 == y and x2 > x]
    if nxt and right > min(nxt): overlaps.append(t)
unlabelled = [t for x, y, t in cells if re.match(r"err [0-9]", t)]
named = [t for x, y, t in cells if re.match(r"blocks [0-9.]+%, full [0-9.]+%, ", t)]
ok = header and not overlaps and not unlabelled and named
print("%s compare sheet %s: header %s, %d labelled figures, overlapping labels %s" % ("ok  " if ok else "FAIL", sys.argv[1].split("/")[-1], bool(header), len(named), overlaps[:3]))
sys.exit(0 if ok else 1)
PY
done
# The per-frame baselines render non-black images with their own options.
for m in "lpv --lpv-grid 8 --lpv-iterations 8 --lpv-rsm 8 --emitter-samples 4" "vpl --vpls 32 --vpl-clamp 0.05 --spp 2" \
         "vct --vct-grid 16 --emitter-samples 4"; do
  # shellcheck disable=SC2086
  "$bin" "$scene" "$tmp/base.exr" --camera 0,1,6.8,0,1,0 --fov 19.5 --size 32x32 --method $m --quiet || { echo "FAIL: --method $m"; fail=1; }
  mean=$(oiiotool "$tmp/base.exr" --printstats 2>/dev/null | sed -n 's/.*Stats Avg: *\([0-9.e+-]*\).*/\1/p' | head -1)
  awk -v m="${mean:-0}" 'BEGIN { exit !(m > 0.05) }' || { echo "FAIL: --method $m: image mean ${mean:-?} too dark"; fail=1; }
  rm -f "$tmp/base.exr"
done
# The distant-light method on the lampless box: both forms render a non-black image under sun and sky.
for m in "prt --sh-order 3" "prt --sh-order 4 --prt-direct sh --prt-bounces 4"; do
  # shellcheck disable=SC2086
  "$bin" "$samples/CornellBox-Daylight.obj" "$tmp/prt.exr" --camera 0,1,6.8,0,1,0 --fov 19.5 --size 32x32 --patches 100 --sky 0.5,0.6,0.8 \
    --light directional:0.3,-0.5,-1:3,3,3 --method $m --quiet || { echo "FAIL: --method $m"; fail=1; }
  mean=$(oiiotool "$tmp/prt.exr" --printstats 2>/dev/null | sed -n 's/.*Stats Avg: *\([0-9.e+-]*\).*/\1/p' | head -1)
  awk -v m="${mean:-0}" 'BEGIN { exit !(m > 0.05) }' || { echo "FAIL: --method $m: image mean ${mean:-?} too dark"; fail=1; }
  rm -f "$tmp/prt.exr"
done
# Every method of the table (the binary lists them with their options): --help names it, and it
# renders the lampless box under sun and sky (the light every method draws), small settings for the
# options it takes.
help=$("$bin" --help)
while read -r m options; do
  echo "$help" | grep -qE -- "--method ([^ ]*\|)?$m[| ]" && echo "$help" | grep -q "^ *$m:" || { echo "FAIL: --help lacks --method $m"; fail=1; }
  extra=()
  for o in $options; do
    case $o in
      patches) extra+=(--patches 50) ;; bounces) extra+=(--bounces 2) ;; gather-rays) extra+=(--gather-rays 16) ;; spp) extra+=(--spp 1) ;;
      vct-grid) extra+=(--vct-grid 8) ;; lpv-grid) extra+=(--lpv-grid 8) ;; vpls) extra+=(--vpls 16) ;; emitter-samples) extra+=(--emitter-samples 4) ;;
    esac
  done
  "$bin" "$samples/CornellBox-Daylight.obj" "$tmp/every.exr" --size 8x8 --sky 0.5,0.6,0.8 --light directional:0.3,-0.5,-1:3,3,3 \
    --method "$m" "${extra[@]}" --quiet && [ -s "$tmp/every.exr" ] || { echo "FAIL: --method $m ${extra[*]}"; fail=1; }
  rm -f "$tmp/every.exr"
done < <("$bin" methods)
[ "$("$bin" methods | wc -l)" -ge 8 ] || { echo "FAIL: radiosity methods lists $("$bin" methods | wc -l) methods"; fail=1; }
expect_error lpv-grid "--lpv-grid" "$bin" "$scene" "$tmp/j.png" --method lpv --lpv-grid 1
expect_error lpv-samples "--emitter-samples" "$bin" "$scene" "$tmp/j.png" --method lpv --emitter-samples 65
expect_error vpl-clamp "--vpl-clamp" "$bin" "$scene" "$tmp/j.png" --method vpl --vpl-clamp -1
expect_error vpl-paths "--vpls" "$bin" "$scene" "$tmp/j.png" --method vpl --vpls 0
expect_error vpl-bake "does not apply" "$bin" "$scene" "$tmp/j.png" --method vpl --bake "$tmp/j.glb"
expect_error bad-method "--method must be" "$bin" "$scene" "$tmp/m.png" --method magic
expect_error classic-needs-bounces "needs --bounces" "$bin" "$scene" "$tmp/m.png" --method classic
expect_error diff-sizes "differ in size" "$bin" diff "$tmp/a.png" "$tmp/pt.exr"
expect_error stale-settings "other settings (--patches 300 in the file, 200 here)" "$bin" "$scene" "$tmp/b.png" --patches 200 --radz "$tmp/a.radz"
# Every precompute and compression setting is checked against the stored file (issue 25): each one
# changed in turn from a.radz's (defaults at --patches 300) is refused, never a silent reuse.
for opt in "--outliers 0" "--shift 20" "--order none" "--encoder stb" "--preset paper" "--rays 64" "--seed 2" \
           "--bounces 3" "--transfer patches" "--gather-rays 64" "--gather-cells 20" "--gather-bounces 2" "--gather-subdivision 1"; do
  # shellcheck disable=SC2086
  # ... naming the option (issue 34: the message says which setting differs).
  expect_error "stale ${opt// /=}" "other settings (.*${opt%% *}" "$bin" "$scene" "$tmp/b.png" "${view[@]}" --radz "$tmp/a.radz" $opt
done
# The same settings spelled out (5 outliers = round(300 / 64); the automatic ray counts, 1024 per
# patch behind the gather and 256 per receiver for its one bounce) reuse the file.
"$bin" "$scene" "$tmp/same.png" "${view[@]}" --radz "$tmp/a.radz" --outliers 5 --seed 1 --order similarity --rays 1024 --gather-rays 256 >"$tmp/log" 2>&1 &&
  grep -q reusing "$tmp/log" || { echo "FAIL: the same settings spelled out were not reused"; cat "$tmp/log"; fail=1; }
expect_error classic-inf "finite --bounces" "$bin" "$scene" "$tmp/b.png" --method classic --bounces inf
expect_error unused-option "does not apply to --method radiosity" "$bin" "$scene" "$tmp/b.png" --lpv-grid 8
expect_error unused-spp "does not apply to --method radiosity" "$bin" "$scene" "$tmp/b.png" --spp 4
# render takes --seed, as its options list says.
"$bin" render "$scene" "$tmp/a.radz" "$tmp/s1.exr" "${view[@]:0:6}" --seed 3 --quiet || { echo "FAIL: render --seed"; fail=1; }
expect_error stale-scene "another scene" "$bin" render "$samples/CornellBox-Sphere.obj" "$tmp/a.radz" "$tmp/c.png" --quiet
expect_error bad-light "--light" "$bin" render "$scene" "$tmp/a.radz" "$tmp/d.png" --light lamp:1,2,3
expect_error bad-light-number "not a number" "$bin" render "$scene" "$tmp/a.radz" "$tmp/e.png" --light point:1,x,3:1,1,1
expect_error bad-size "--size" "$bin" render "$scene" "$tmp/a.radz" "$tmp/f.png" --size 0x10
expect_error bad-gl "--gl must be" "$bin" render "$scene" "$tmp/a.radz" "$tmp/g.png" --gl vulkan
expect_error bad-ext "must end in .png or .exr" "$bin" render "$scene" "$tmp/a.radz" "$tmp/h.jpg"
expect_error bad-camera "eye and target" "$bin" render "$scene" "$tmp/a.radz" "$tmp/i.png" --camera 1,1,1,1,1,1
# --frames: the lights orbit; with %d in the name every frame is written, the frame times in --stats.
"$bin" render "$scene" "$tmp/a.radz" "$tmp/fr_%d.png" "${view[@]:0:6}" --light point:0.5,1.5,0.3:1,1,1 --frames 3 \
  --stats "$tmp/fr.json" --quiet || { echo "FAIL: --frames"; fail=1; }
for k in 0 1 2; do [ -s "$tmp/fr_$k.png" ] || { echo "FAIL: --frames did not write frame $k"; fail=1; }; done
grep -q '"frame_median"' "$tmp/fr.json" || { echo "FAIL: --frames lacks frame_median in --stats"; fail=1; }
cmp -s "$tmp/fr_0.png" "$tmp/fr_1.png" && { echo "FAIL: the light did not move between frames"; fail=1; }
expect_error bad-frames "--frames" "$bin" render "$scene" "$tmp/a.radz" "$tmp/k.png" --frames 0
# PRT from a .radz: `render --method prt` lights the frame from the file's transfer vectors, the
# same image as the one-shot form that makes them (the same receivers and rays); VCT needs no file
# but `render` takes it (it voxelises the scene), as the path tracer does.
day=$samples/CornellBox-Daylight.obj
dlight=(--size 24x24 --sky 0.5,0.6,0.8 --light directional:0.3,-0.5,-1:3,3,3 --quiet)
"$bin" precompute "$day" "$tmp/prt.radz" --patches 60 --method prt --gather-rays 64 --prt-bounces 2 >/dev/null || { echo "FAIL: precompute --method prt"; fail=1; }
"$bin" render "$day" "$tmp/prt.radz" "$tmp/prt-file.exr" --method prt "${dlight[@]}" || { echo "FAIL: render --method prt"; fail=1; }
"$bin" "$day" "$tmp/prt-oneshot.exr" --method prt --patches 60 --gather-rays 64 --prt-bounces 2 "${dlight[@]}" || { echo "FAIL: one-shot prt"; fail=1; }
"$bin" diff "$tmp/prt-file.exr" "$tmp/prt-oneshot.exr" | grep -q "full resolution 0.0000, 8x8 blocks (capped at 1) 0.0000" ||
  { echo "FAIL: render --method prt from the file differs from the one-shot PRT"; "$bin" diff "$tmp/prt-file.exr" "$tmp/prt-oneshot.exr"; fail=1; }
"$bin" render "$day" "$tmp/prt.radz" "$tmp/vct-file.png" --method vct --vct-grid 8 "${dlight[@]}" && [ -s "$tmp/vct-file.png" ] ||
  { echo "FAIL: render --method vct"; fail=1; }
for f in b.png c.png d.png e.png f.png g.png h.jpg i.png j.png j.glb k.png; do [ -e "$tmp/$f" ] && { echo "FAIL: $f was written"; fail=1; }; done
exit $fail

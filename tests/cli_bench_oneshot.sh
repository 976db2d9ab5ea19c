#!/usr/bin/env bash
# tests/cli_bench_oneshot.sh RADIOSITY - `bench oneshot` (issue 36) on a closed box (1 x 1 x 1,
# faces inward, albedo 0.5) lit by a point light, 32 x 24:
#  1. against its own reference (the highest count): every stage, the frame and the three counts are
#     reported, the highest marked as the reference, the path tracer's error falls as its count
#     grows (noise ~ 1 / sqrt(spp)), and both errors get a path-tracer time and a verdict; the relit
#     frame takes the first frame's kept surface and gather paths and gives its image; both frames
#     are set against the 1-spp path-traced one; the one-shot as typed (S not formed, its series
#     summed) is timed beside it;
#  2. against --ref (a 64-spp image of the same view from the one-shot command): no count is the
#     reference;
#  3. a --ref of another size, an unlit view (a black reference) and --counts 0: one error line, a
#     non-zero exit.
set -u
bin=$1
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
source "$(dirname "$0")/cli_lib.sh"
grey_box "$tmp"
view=(--light point:0.5,0.8,0.5:1,1,1 --camera 0.5,0.5,0.95,0.5,0.45,0 --fov 60 --size 32x24)
common=("${view[@]}" --patches 150 --frames 1)
if ! out=$("$bin" bench oneshot "$tmp/box.obj" "${common[@]}" --counts 1,4,16 2>&1); then
  echo "FAIL: bench oneshot"; echo "$out"; fail=1
else
  for want in "^precompute [0-9.]+ s: simplify" "^frame \(CPU, per-pixel gather 256 rays every 2 pixels\): first" \
              "^the relit frames take the first frame's surface and gather paths \([0-9.]+ MB kept, [0-9.]+ MB of it the surface\), the same image" \
              "^a frame against the path tracer's 1-spp image: first [0-9.]+x, relit [0-9.]+x" \
              "^the one-shot as typed \(one frame, no --radz; S not formed, its series summed in [1-9][0-9]* terms\): precompute [0-9.]+ s, frame [0-9.]+ s" \
              "the path tracer needs about [0-9]+ spp, [0-9.]+ s \(the one-shot as typed [0-9.]+x it\)" \
              "^path tracer +1 spp" "^path tracer +4 spp" "^path tracer +16 spp: .*\(the reference\)" \
              "^to the frame's full-resolution error .* the path tracer needs about" "^to the frame's block error .* the path tracer needs about"; do
    echo "$out" | grep -qE "$want" || { echo "FAIL: bench oneshot printed no line matching '$want'"; echo "$out"; fail=1; }
  done
  e1=$(echo "$out" | sed -En 's/^path tracer +1 spp:.*full ([0-9.]+)%.*/\1/p')
  e4=$(echo "$out" | sed -En 's/^path tracer +4 spp:.*full ([0-9.]+)%.*/\1/p')
  awk -v a="$e1" -v b="$e4" 'BEGIN { exit !(a > b && b > 0) }' || { echo "FAIL: the path tracer's error did not fall from 1 to 4 spp ($e1% -> $e4%)"; fail=1; }
  echo "$out" | grep -qE "break-even after [0-9.]+ frames|never pays for itself" || { echo "FAIL: no break-even verdict"; echo "$out"; fail=1; }
fi
"$bin" "$tmp/box.obj" "$tmp/ref.exr" "${view[@]}" --method pathtrace --spp 64 --quiet || { echo "FAIL: the reference image"; fail=1; }
if ! out=$("$bin" bench oneshot "$tmp/box.obj" "${common[@]}" --counts 1,4 --ref "$tmp/ref.exr" 2>&1); then
  echo "FAIL: bench oneshot --ref"; echo "$out"; fail=1
else
  echo "$out" | grep -q "reference: $tmp/ref.exr" || { echo "FAIL: --ref not named as the reference"; echo "$out"; fail=1; }
  echo "$out" | grep -q "(the reference)" && { echo "FAIL: a count marked as the reference beside --ref"; echo "$out"; fail=1; }
fi
expect_error oneshot-ref-size "is 32x24, the view is 16x16" "$bin" bench oneshot "$tmp/box.obj" --light point:0.5,0.8,0.5:1,1,1 --size 16x16 --ref "$tmp/ref.exr"
expect_error oneshot-black "the reference image is black" "$bin" bench oneshot "$tmp/box.obj" --size 16x12 --patches 100 --frames 1 --counts 1,4
expect_error oneshot-counts "--counts needs whole numbers" "$bin" bench oneshot "$tmp/box.obj" --counts 0,4
[ $fail = 0 ] && echo "cli_bench_oneshot: ok"
exit $fail

#!/usr/bin/env bash
# tests/cli_views.sh RADIOSITY - bench views' view sampler (issue 37) on a closed box (1 x 1 x 1,
# faces inward, albedo 0.5), where every eye the geometry allows is in open space that sees front
# faces:
#  1. with no light and no emitter, no path finds light, so the sampler's light check refuses every
#     eye: the run fails naming it (before the check, such eyes were kept and their views black);
#  2. with a point light inside, the same eyes are lit: a random view and a named one (--cameras)
#     are measured, and the summary counts both.
set -u
bin=$1
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
source "$(dirname "$0")/cli_lib.sh"
grey_box "$tmp"
common=(--views 1 --spp 16 --size 32x24 --radz "$tmp/box.radz")
if out=$("$bin" bench views "$tmp/box.obj" "${common[@]}" 2>&1); then
  echo "FAIL: bench views kept an eye in a box no light reaches"; echo "$out"; fail=1
elif ! echo "$out" | grep -q "no open place that light reaches"; then
  echo "FAIL: bench views failed in the unlit box for another reason"; echo "$out"; fail=1
fi
if ! out=$("$bin" bench views "$tmp/box.obj" "${common[@]}" --light point:0.5,0.8,0.5:1,1,1 --cameras 0.3,0.5,0.3,0.7,0.4,0.7 2>&1); then
  echo "FAIL: bench views in the lit box"; echo "$out"; fail=1
else
  echo "$out" | grep -qE '^ +0 ' || { echo "FAIL: no random view in the lit box"; echo "$out"; fail=1; }
  echo "$out" | grep -qE '^ +c0 ' || { echo "FAIL: no named view in the lit box"; echo "$out"; fail=1; }
  echo "$out" | grep -q "block error over 2 views (0 more near black)" || { echo "FAIL: the summary does not count both views"; echo "$out"; fail=1; }
fi
[ $fail = 0 ] && echo "cli_views: ok"
exit $fail

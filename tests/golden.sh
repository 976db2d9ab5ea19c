#!/usr/bin/env bash
# tests/golden.sh BIN SAMPLES - golden checksums: a small precompute's .radz (bytes) and two images
# (pixels, iinfo --hash: the EXR's own DateTime differs from run to run) must be the ones recorded in
# tests/golden.txt, so that an unintended change to the output fails a test. A change that is meant
# updates the file (RADIOSITY_GOLDEN_RECORD=1 prints the new line) with a line in RESULTS.md saying why.
#
# The results are deterministic for a build whatever the thread count, but the dense algebra takes
# OpenBLAS's kernel for the CPU and Embree its ISA, whose float rounding differ: each line is keyed by
# both (OpenBLAS's "Core:" line and whether the CPU has AVX-512). A machine with no line fails, naming
# its key, rather than passing untested.
set -u
bin=$1; samples=$2
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
core=$(OPENBLAS_VERBOSE=2 "$bin" info "$samples/CornellBox-Sphere.obj" 2>&1 | sed -n 's/^Core: //p' | head -1)
isa=$(grep -q -m1 avx512f /proc/cpuinfo && echo avx512 || echo no-avx512)
key="${core:-unknown}/$isa"
view=(--camera 0,1,6.8,0,1,0 --fov 19.5 --size 48x48 --quiet)
"$bin" "$samples/CornellBox-Sphere.obj" "$tmp/a.exr" "${view[@]}" --patches 300 --bounces 4 --radz "$tmp/a.radz" >"$tmp/log" 2>&1 ||
  { echo "FAIL golden: the one-shot run failed"; cat "$tmp/log"; exit 1; }
"$bin" render "$samples/CornellBox-Sphere.obj" "$tmp/a.radz" "$tmp/b.exr" "${view[@]}" --light point:0,1.5,0.5:2,2,2 >"$tmp/log" 2>&1 ||
  { echo "FAIL golden: render failed"; cat "$tmp/log"; exit 1; }
radz=$(sha256sum "$tmp/a.radz" | cut -c1-16)
pix() { iinfo --hash "$1" | sed -n 's/.*SHA-1: //p' | cut -c1-16; }
line="$key radz $radz image $(pix "$tmp/a.exr") relit $(pix "$tmp/b.exr")"
if [ "${RADIOSITY_GOLDEN_RECORD:-0}" = 1 ]; then echo "$line"; exit 0; fi
want=$(grep -v '^#' "$here/golden.txt" | grep "^$key " || true)
if [ -z "$want" ]; then
  echo "FAIL golden: tests/golden.txt has no line for this machine ($key); this run gives:"; echo "  $line"
  echo "  (add it once the output is checked, e.g. with scripts/same_output.sh against the last commit)"; exit 1
fi
if [ "$want" != "$line" ]; then
  echo "FAIL golden: the output changed"; echo "  recorded: $want"; echo "  now:      $line"; exit 1
fi
echo "ok   golden: $line"
echo "1 passed, 0 failed"

#!/bin/bash
# The figures of RESULTS.md's "Huge pages" that the bench files do not hold. BEFORE and AFTER are
# the two binaries (f314921 and the tree with cli/huge_pages.cpp); run from the repository root.
#   bash results/speed36i/measure.sh BEFORE AFTER
set -u
before=$1 after=$2 out=results/speed36i tmp=$(mktemp -d)
sponza=../shared/scenes/sponza/Sponza.gltf
g++ -O2 $out/thp.cpp -o $tmp/thp && $tmp/thp > $out/thp.txt
{ echo "shared libraries: $(ldd "$after" | wc -l)"
  perf stat -e task-clock,page-faults "$after" 2>&1 >/dev/null | grep -E 'task-clock|page-faults|elapsed'; } > $out/startup.txt
{ for b in "$before" "$after"; do
    echo "== $b"
    perf stat -e page-faults "$b" precompute $sponza $tmp/$(basename $b).radz 2>&1 | grep -E 'seconds:|page-faults|elapsed'
  done
  cmp $tmp/$(basename $before).radz $tmp/$(basename $after).radz && echo "the two .radz files are equal"
  echo "== $before with GLIBC_TUNABLES=glibc.malloc.hugetlb=1"
  GLIBC_TUNABLES=glibc.malloc.hugetlb=1 perf stat -e page-faults "$before" precompute $sponza $tmp/t.radz 2>&1 | grep -E 'seconds:|page-faults|elapsed'
} > $out/precompute-faults.txt
"$after" precompute samples/CornellBox-Original.obj $tmp/cb.radz > /dev/null
{ for e in "" "glibc.malloc.hugetlb=1"; do
    echo "== $before, GLIBC_TUNABLES=$e: render 512 x 512 lookup"
    GLIBC_TUNABLES=$e "$before" samples/CornellBox-Original.obj $tmp/cb.png --radz $tmp/cb.radz --size 512x512 --pixel-gather 0 2>&1 | grep -E 'final_image|frame '
  done; } > $out/tunable-frame.txt
{ for i in 1 2 3; do for b in "$before" "$after"; do
    echo "== $b"
    "$b" bench oneshot samples/CornellBox-Original.obj --size 512x512 --counts 1,4 --pixel-gather 0 2>&1 | grep -E 'precompute|frame \('
  done; done; } > $out/oneshot-cb512-lookup-3runs.txt
rm -rf $tmp

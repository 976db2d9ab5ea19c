#!/bin/bash
# Views 1 and 4 of cams.txt (the two dim ones) again: the one-shot without --radz against the path
# tracer at 2,048 spp (seed 7), and the 512-spp reference of run.sh (seed 1) against it, into noise.txt.
cd "$(dirname "$0")"
BIN=${1:-/tmp/rad_new}
SP=/work/shared/scenes/sponza/Sponza.gltf
for i in 1 4; do
  c=$(sed -n "${i}p" cams.txt | cut -d' ' -f2)
  V="--camera $c --fov 60 --size 128x96 --light directional:0.25,-1,0.12:10,10,10 --sky 0.3,0.4,0.6 --quiet"
  $BIN $SP series$i.exr $V
  $BIN $SP pt$i.exr $V --method pathtrace --spp 512
  $BIN $SP ptL$i.exr $V --method pathtrace --spp 2048 --seed 7
  echo "== $i $c"
  echo "series vs pt 2048: $($BIN diff series$i.exr ptL$i.exr | tr '\n' ' ')"
  echo "pt 512 vs pt 2048: $($BIN diff pt$i.exr ptL$i.exr | tr '\n' ' ')"
done > noise.txt 2>&1
rm -f *.exr

#!/bin/bash
# The one-shot without --radz (S not formed, its series summed) and the compressed S (render from a
# .radz) against the path tracer at 512 spp, from cameras drawn afresh (random.Random(251227),
# cams.txt; Sponza: eye in x -9..9, y 1..7, z -3.5..3.5; the rooms: one camera in each room), into
# summary.txt. BIN is this tree's build/radiosity (copied aside).
cd "$(dirname "$0")"
BIN=${1:-/tmp/rad_new}
SP=/work/shared/scenes/sponza/Sponza.gltf; RM=/work/main/samples/TwoRooms-door.obj
$BIN precompute $RM rooms.radz > /dev/null 2>&1
$BIN precompute $SP sponza.radz > /dev/null 2>&1
i=0
while read kind c; do
  i=$((i+1))
  if [ $kind = sponza ]; then
    L="--light directional:0.25,-1,0.12:10,10,10 --sky 0.3,0.4,0.6"; S=128x96; SC=$SP; RZ=sponza.radz
  else
    L="--light point:1.0,1.7,1.0:1,1,1"; S=96x72; SC=$RM; RZ=rooms.radz
  fi
  V="--camera $c --fov 60 --size $S $L --quiet"
  $BIN $SC series$i.exr $V
  $BIN render $SC $RZ radz$i.exr $V
  $BIN $SC pt$i.exr $V --method pathtrace --spp 512
  for f in series radz pt; do oiiotool $f$i.exr --powc 0.4545 -o $f$i.png; done
  oiiotool series$i.png radz$i.png pt$i.png --mosaic 3x1 -o side$i.png
  rm -f series$i.png radz$i.png pt$i.png
  echo "== $i $kind $c"
  echo "series vs pt: $($BIN diff series$i.exr pt$i.exr | tr '\n' ' ')"
  echo "radz vs pt:   $($BIN diff radz$i.exr pt$i.exr | tr '\n' ' ')"
  echo "series vs radz: $($BIN diff series$i.exr radz$i.exr | head -1)"
done < cams.txt > summary.txt 2>&1
rm -f rooms.radz sponza.radz *.exr

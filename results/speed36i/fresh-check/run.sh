#!/bin/bash
# The final tree's default image against the path tracer from cameras drawn afresh (random.Random(251226), cams.txt).
cd "$(dirname "$0")"  # (run where it lies; it writes its images beside it)
# /tmp/radR was this tree's build/radiosity (d87d5ca plus the read-again commit).
SP=/work/shared/scenes/sponza/Sponza.gltf; RM=/work/main/samples/TwoRooms-door.obj
/tmp/radR precompute $RM rooms.radz > /dev/null 2>&1
/tmp/radR precompute $SP sponza.radz > /dev/null 2>&1
i=0
while read kind c; do
  i=$((i+1))
  if [ $kind = sponza ]; then
    L="--light directional:0.25,-1,0.12:10,10,10 --sky 0.3,0.4,0.6"; S=128x96; SC=$SP; RZ=sponza.radz
  else
    L="--light point:1.0,1.7,1.0:1,1,1"; S=96x72; SC=$RM; RZ=rooms.radz
  fi
  /tmp/radR render $SC $RZ new$i.png --camera $c --fov 60 --size $S $L --quiet --exposure 0 --tone linear
  /tmp/radR render $SC $RZ new$i.exr --camera $c --fov 60 --size $S $L --quiet
  /tmp/radR $SC pt$i.exr --camera $c --fov 60 --size $S $L --method pathtrace --spp 512 --quiet
  /tmp/radR $SC pt$i.png --camera $c --fov 60 --size $S $L --method pathtrace --spp 512 --quiet --exposure 0 --tone linear
  echo "== $i $kind $c"
  echo "default vs pt: $(/tmp/radR diff new$i.exr pt$i.exr | tr '\n' ' ')"
done < cams.txt > summary.txt 2>&1
echo done > finished

#!/bin/bash
cd /tmp/s9/fc
SP=/work/shared/scenes/sponza/Sponza.gltf; RM=/work/main/samples/TwoRooms-door.obj
/tmp/radN precompute $RM rooms.radz > /dev/null 2>&1
i=0
while read kind c; do
  i=$((i+1))
  if [ $kind = sponza ]; then
    L="--light directional:0.25,-1,0.12:10,10,10 --sky 0.3,0.4,0.6"; S=128x96; SC=$SP; RZ=/tmp/sp_K.radz
  else
    L="--light point:1.0,1.7,1.0:1,1,1"; S=96x72; SC=$RM; RZ=rooms.radz
  fi
  /tmp/radN render $SC $RZ new$i.exr --camera $c --fov 60 --size $S $L --quiet
  /tmp/radN render $SC $RZ exact$i.exr --camera $c --fov 60 --size $S $L --gather-near 1e30 --quiet
  /tmp/radN $SC pt$i.exr --camera $c --fov 60 --size $S $L --method pathtrace --spp 512 --quiet
  echo "== $i $kind $c"
  echo "new vs pt: $(/tmp/radN diff new$i.exr pt$i.exr | tr '\n' ' ')"
  echo "every hit a ray vs pt: $(/tmp/radN diff exact$i.exr pt$i.exr | tr '\n' ' ')"
done < cams.txt > summary.txt 2>&1
echo done > finished

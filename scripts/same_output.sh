#!/usr/bin/env bash
# Behaviour unchanged, shown: builds an earlier commit (default HEAD~1) beside the working tree, runs
# both binaries on a stated set of scenes and commands, and compares what they write: every .radz
# byte for byte, every .exr and .png pixel for pixel (idiff with a threshold of 0: the files' own
# DateTime attribute differs from run to run). CSV and JSON files hold timings: not compared.
#
#   scripts/same_output.sh [BASE_REF] [--new BINARY] [--keep DIR] [--only NAME]
#
# The set: the Cornell Original, Sphere and Daylight boxes, the two rooms with the door, Sponza at
# 1,000 patches (from ../shared, when present), `--method prt` and `--method vct`, `compare` on a small
# box, and an `mpirun -np 2` precompute (when the binary has MPI). Exit 0 when every file is equal,
# 1 otherwise, with one line per case.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
base_ref=HEAD~1 new_bin=$root/build/radiosity keep="" only=""
while [ $# -gt 0 ]; do
  case $1 in
    --new) new_bin=$(realpath "$2"); shift 2 ;;
    --keep) keep=$2; shift 2 ;;
    --only) only=$2; shift 2 ;;
    -*) echo "same_output: unknown option $1" >&2; exit 2 ;;
    *) base_ref=$1; shift ;;
  esac
done
[ -x "$new_bin" ] || { echo "same_output: $new_bin missing: run make build first" >&2; exit 2; }
base_sha=$(git rev-parse --verify "$base_ref^{commit}")
work=${keep:-$(mktemp -d)}
mkdir -p "$work"
[ -n "$keep" ] || trap 'git -C "$root" worktree remove --force "$work/src" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT

# The base binary, built once per commit (cached under --keep DIR).
if [ ! -x "$work/src/build/radiosity" ] || [ "$(git -C "$work/src" rev-parse HEAD 2>/dev/null)" != "$base_sha" ]; then
  git worktree remove --force "$work/src" >/dev/null 2>&1 || rm -rf "$work/src"
  git worktree add --detach "$work/src" "$base_sha" >/dev/null
  echo "same_output: building $base_ref ($(git rev-parse --short "$base_sha")) in $work/src"
  cmake -S "$work/src" -B "$work/src/build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$work/src/build" -j "$(nproc)" --target radiosity >/dev/null
fi
base_bin=$work/src/build/radiosity

s=$root/samples
sponza=$root/../shared/scenes/sponza/Sponza.gltf
cornell_view=(--camera 0,1,6.8,0,1,0 --fov 19.5 --size 128x128)
sponza_view=(--camera -11,1.5,-0.5,8,4.5,0.8 --fov 60 --size 128x72 --light directional:0.25,-1,0.12:10,10,10 --sky 0.3,0.35,0.4)
# NAME | arguments (OUT/ is the case's output folder; precompute options kept small for time)
cases=(
  "original|$s/CornellBox-Original.obj OUT/img.exr ${cornell_view[*]} --patches 600 --radz OUT/a.radz"
  "sphere|$s/CornellBox-Sphere.obj OUT/img.exr ${cornell_view[*]} --patches 600 --bounces 4 --radz OUT/a.radz"
  "daylight|$s/CornellBox-Daylight.obj OUT/img.exr ${cornell_view[*]} --patches 600 --sky 0.5,0.6,0.8 --light directional:-0.3,-1,-0.4:3,3,3 --radz OUT/a.radz"
  "tworooms-door|$s/TwoRooms-door.obj OUT/img.exr --size 128x96 --patches 800 --light point:1,1.5,1:4,4,4 --radz OUT/a.radz"
  "render-reuse|render $s/CornellBox-Original.obj OUT/../original/a.radz OUT/img.exr ${cornell_view[*]} --quiet"
  "prt|$s/CornellBox-Daylight.obj OUT/img.exr ${cornell_view[*]} --method prt --patches 400 --sky 0.5,0.6,0.8 --light directional:-0.3,-1,-0.4:3,3,3"
  "prt-radz|precompute $s/CornellBox-Daylight.obj OUT/a.radz --method prt --patches 400"
  "vct|$s/CornellBox-Original.obj OUT/img.exr ${cornell_view[*]} --method vct --vct-grid 32"
  "compare|compare $s/CornellBox-Original.obj --out OUT/cmp --camera 0,1,6.8,0,1,0 --fov 19.5 --size 64x64 --counts 300 --max-spp 16"
)
[ -f "$sponza" ] && cases+=("sponza-1k|$sponza OUT/img.exr ${sponza_view[*]} --patches 1000 --radz OUT/a.radz")
if [ "$(ldd "$new_bin" | grep -c libmpi)" -gt 0 ] && command -v mpirun >/dev/null; then
  cases+=("mpi-np2|MPIRUN precompute $s/CornellBox-Sphere.obj OUT/a.radz --patches 700")
fi

run_case() {  # run_case BIN OUTDIR ARGS...
  local bin=$1 out=$2; shift 2
  mkdir -p "$out"
  local args=() mpi=0
  for a in "$@"; do
    if [ "$a" = MPIRUN ]; then mpi=1; continue; fi
    args+=("${a//OUT/$out}")
  done
  if [ $mpi = 1 ]; then
    mpirun --allow-run-as-root --oversubscribe -np 2 "$bin" "${args[@]}" >"$out/log" 2>&1
  else
    "$bin" "${args[@]}" >"$out/log" 2>&1
  fi
}

# compare's chart, Fig. 7 and contact sheet plot times: not compared.
timed='/chart.png$\|/fig7.png$\|/sheet.png$'
fail=0
for c in "${cases[@]}"; do
  name=${c%%|*} args=${c#*|}
  [ -z "$only" ] || [ "$only" = "$name" ] || continue
  # shellcheck disable=SC2086
  read -r -a argv <<<"$args"
  for side in base new; do
    bin=$base_bin; [ $side = new ] && bin=$new_bin
    rm -rf "$work/$side/$name"
    if ! run_case "$bin" "$work/$side/$name" "${argv[@]}"; then
      echo "FAIL $name: the $side binary failed:"; tail -3 "$work/$side/$name/log"; fail=1; continue 2
    fi
  done
  files=$(cd "$work/base/$name" && find . -name '*.radz' -o -name '*.exr' -o -name '*.png' | grep -v "$timed" | sort)
  newfiles=$(cd "$work/new/$name" && find . -name '*.radz' -o -name '*.exr' -o -name '*.png' | grep -v "$timed" | sort)
  if [ -z "$files" ] || [ "$files" != "$newfiles" ]; then
    echo "FAIL $name: different files written (base: $(echo $files), new: $(echo $newfiles))"; fail=1; continue
  fi
  diffs=""
  for f in $files; do
    if [ "${f%.radz}" != "$f" ]; then same=(cmp -s); else same=(idiff -q -fail 0 -failpercent 0 -warn 0); fi
    "${same[@]}" "$work/base/$name/$f" "$work/new/$name/$f" >/dev/null 2>&1 || diffs="$diffs ${f#./}"
  done
  if [ -n "$diffs" ]; then echo "FAIL $name: differ:$diffs"; fail=1
  else echo "same $name: $(echo $files | wc -w) file(s)"; fi
done
exit $fail

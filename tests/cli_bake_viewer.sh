#!/usr/bin/env bash
# tests/cli_bake_viewer.sh RADIOSITY SAMPLES [SPONZA.gltf] - the bake as another tool sees it (issue 33):
# `--bake OUT.glb` loaded by three.js's GLTFLoader and drawn by its renderer in headless Chromium
# (tests/viewer/render.mjs, WebGL on SwiftShader), not by any code of ours, from the view the tool
# rendered, and compared with the tool's own image of the same frame (8 x 8 blocks, `radiosity diff`):
#  1. OUT.glb with its lightmap (OUT-lightmap.exr as three.js's lightMap on TEXCOORD_1, the glTF
#     materials as loaded) against the tool's EXR: block error <= 5%;
#  2. OUT-unlit.glb as loaded (KHR_materials_unlit) against the tool's PNG (the same exposure): <= 5%;
#  3. the glb itself: TEXCOORD_1 and COLOR_0 on every primitive, the scene's materials, and the RGBM
#     lightmap its asset.extras names, decoded by RADZ.md's formula, within 1% (full resolution) of
#     OUT-lightmap.exr.
# At the default lightmap budget (4,194,304 texels: Cornell 376 texels per unit, Sponza 13.3), on the
# Cornell box (the standard view) and on Sponza's sun view when ../shared has it (its precompute at
# 1,000 patches and 64 gather rays to keep the test short: the check compares the bake with the
# tool's image of the same precompute). The tool's images here are its lookup's (--pixel-gather 0): the
# lightmap's texels carry the receivers' light, not the per-pixel gather of the default image.
set -u
bin=$1; samples=$2; sponza=${3:-}
here=$(cd "$(dirname "$0")" && pwd)
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
py=/usr/bin/python3
[ -x "$py" ] || py=python3
viewer="$here/viewer"
if [ ! -f "$viewer/node_modules/three/package.json" ] || [ ! -f "$viewer/node_modules/playwright-core/package.json" ]; then
  echo "FAIL: tests/viewer's npm packages are missing (bash scripts/setup.sh installs them)"; exit 1
fi
command -v node >/dev/null || { echo "FAIL: node is missing"; exit 1; }
[ -x "${CHROMIUM:-/usr/bin/chromium}" ] || { echo "FAIL: chromium is missing (bash scripts/setup.sh installs it)"; exit 1; }

blocks() { "$bin" diff "$1" "$2" | sed -n 's/.*8x8 blocks (capped at 1) \([0-9.e-]*\).*/\1/p'; }
full() { "$bin" diff "$1" "$2" | sed -n 's/.*full resolution \([0-9.e-]*\),.*/\1/p'; }
at_most() { "$py" -c "import sys; sys.exit(0 if '$1' and float('$1') <= $2 else 1)"; }

# check NAME SCENE CAMERA FOV SIZE DIAGONAL [OPTIONS...]
check() {
  local name=$1 scene=$2 camera=$3 fov=$4 size=$5 diagonal=$6; shift 6
  # The bake holds the receivers' light through the lookup at every texel (a view-independent
  # lightmap: no per-pixel gather), so the tool's images to compare with are drawn the same way.
  local view=(--camera "$camera" --fov "$fov" --size "$size" --pixel-gather 0)
  "$bin" "$scene" "$tmp/$name.exr" "${view[@]}" "$@" --radz "$tmp/$name.radz" --bake "$tmp/$name.glb" --quiet ||
    { echo "FAIL $name: the bake (EXR)"; fail=1; return; }
  "$bin" "$scene" "$tmp/$name.png" "${view[@]}" "$@" --radz "$tmp/$name.radz" --bake "$tmp/$name-png.glb" >"$tmp/$name.log" 2>&1 ||
    { echo "FAIL $name: the bake (PNG)"; cat "$tmp/$name.log"; fail=1; return; }
  node "$viewer/render.mjs" "$tmp/$name.glb" "$tmp/$name-lit.pfm" "${view[@]}" --lightmap "$tmp/$name-lightmap.exr" --diagonal "$diagonal" ||
    { echo "FAIL $name: three.js on the lightmapped glb"; fail=1; return; }
  node "$viewer/render.mjs" "$tmp/$name-png-unlit.glb" "$tmp/$name-unlit.pfm" "${view[@]}" --diagonal "$diagonal" ||
    { echo "FAIL $name: three.js on the unlit glb"; fail=1; return; }
  local lit unlit lit_full unlit_full
  lit=$(blocks "$tmp/$name-lit.pfm" "$tmp/$name.exr"); lit_full=$(full "$tmp/$name-lit.pfm" "$tmp/$name.exr")
  unlit=$(blocks "$tmp/$name-unlit.pfm" "$tmp/$name.png"); unlit_full=$(full "$tmp/$name-unlit.pfm" "$tmp/$name.png")
  local baked; baked=$(sed -n 's/^  baked .*: \(.*\)$/\1/p' "$tmp/$name.log")
  if at_most "$lit" 0.05; then echo "ok   $name: three.js with the lightmap against the tool's EXR: $lit (blocks), $lit_full (full); $baked"
  else echo "FAIL $name: three.js with the lightmap against the tool's EXR: '$lit' (blocks), want <= 0.05"; "$bin" diff "$tmp/$name-lit.pfm" "$tmp/$name.exr"; fail=1; fi
  if at_most "$unlit" 0.05; then echo "ok   $name: three.js on the unlit glb against the tool's PNG: $unlit (blocks), $unlit_full (full)"
  else echo "FAIL $name: three.js on the unlit glb against the tool's PNG: '$unlit' (blocks), want <= 0.05"; "$bin" diff "$tmp/$name-unlit.pfm" "$tmp/$name.png"; fail=1; fi
  # The glb's own structure, and its RGBM lightmap decoded as RADZ.md says.
  local range
  range=$("$py" - "$tmp/$name.glb" "$tmp/$name-rgbm.png" <<'PY'
import json, struct, sys
d = open(sys.argv[1], "rb").read()
n = struct.unpack_from("<I", d, 12)[0]
j = json.loads(d[20:20 + n])
blob = d[20 + n + 8:]
info = j["asset"]["extras"]["radiosity_lightmap"]
prims = j["meshes"][0]["primitives"]
ok = all("TEXCOORD_1" in p["attributes"] and "COLOR_0" in p["attributes"] for p in prims) and info["texCoord"] == 1
ok = ok and all(m.get("extras", {}).get("radiosity_lightmap", {}).get("texture") == info["texture"] for m in j["materials"])
img = j["images"][j["textures"][info["texture"]]["source"]]
view = j["bufferViews"][img["bufferView"]]
open(sys.argv[2], "wb").write(blob[view.get("byteOffset", 0):view.get("byteOffset", 0) + view["byteLength"]])
sys.stderr.write("%s glb: %d primitives with TEXCOORD_1 and COLOR_0, %d materials naming the lightmap, range %g\n"
                 % ("ok  " if ok else "FAIL", len(prims), len(j["materials"]), info["range"]))
print(info["range"] if ok else "")
PY
)
  [ -n "$range" ] || fail=1
  # RADZ.md's decode: value = (R, G, B) / 255 x A / 255 x range (oiiotool reads 8-bit codes / 255,
  # as stored when told that the alpha is not premultiplied).
  local raw=(--iconfig oiio:UnassociatedAlpha 1 "$tmp/$name-rgbm.png")
  oiiotool "${raw[@]}" --ch R,G,B "${raw[@]}" --ch A,A,A --mul --mulc "${range:-1}" -d float -o "$tmp/$name-rgbm.exr" ||
    { echo "FAIL $name: oiiotool could not decode the RGBM lightmap"; fail=1; }
  local rgbm; rgbm=$(full "$tmp/$name-rgbm.exr" "$tmp/$name-lightmap.exr")
  if at_most "$rgbm" 0.01; then echo "ok   $name: the glb's RGBM lightmap against OUT-lightmap.exr: $rgbm (full resolution)"
  else echo "FAIL $name: the glb's RGBM lightmap against OUT-lightmap.exr: '$rgbm', want <= 0.01"; fail=1; fi
}

check cornell "$samples/CornellBox-Original-fixed.obj" 0,1,6.8,0,1,0 19.5 128x128 3 --patches 300
if [ -n "$sponza" ] && [ -f "$sponza" ]; then
  check sponza "$sponza" 10,2.5,0,-10,4,0 60 256x192 40 --patches 1000 --gather-rays 64 --light directional:0.25,-1,0.12:10,10,10
else
  echo "skip sponza: no Sponza.gltf given or found (../shared/scenes/sponza)"
fi
exit $fail

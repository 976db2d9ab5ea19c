#!/usr/bin/env bash
# tests/cli_values.sh RADIOSITY - the command line's outputs against values worked out by hand
# (issue 31, point 7), on scenes written here:
#  1. a flat emitter of radiance 0.1 (albedo 0) filling the view: every pixel is its emission, with
#     the radiosity method and the path tracer. EXR holds scene-linear half floats: 0.1 to half
#     precision (2^-11 relative). PNG is sRGB8 of 2^EV x L, clipped (formats/image.cpp): EV 0 gives
#     sRGB8(0.1) = round(88.96) = 89, EV 1 sRGB8(0.2) = round(123.55) = 124, EV 4 1.6 -> clipped 255;
#  2. a furnace (a closed box, every wall albedo 0.5 and emission 1) seen from inside by the path
#     tracer: with --pt-bounces K, paths of the camera's hit and K bounces, whose last vertex still
#     takes the emitters' direct light (next-event estimation, as it takes the punctual lights'),
#     so K indirect bounces after the direct light: L = Ke sum_{i=0..K+1} rho^i
#     = Ke (1 - rho^(K+2)) / (1 - rho) (the classic method's K, VCT's one-bounce reference at K = 1);
#     without it, all bounces: Ke / (1 - rho) = 2. Tolerance 1%: the image mean of 32 x 32 pixels
#     x 64 paths, whose relative noise is a few 1e-3 here;
#  3. --bake with a point light over a lone floor: each baked corner is albedo / pi x I cos / d^2
#     times 2^EV (no emitter, no sky, nothing to bounce from), within 1e-4 (float rounding and the
#     corner taken 1e-6 of the way towards the centroid).
set -u
bin=$1
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
py=/usr/bin/python3
[ -x "$py" ] || py=python3

# ---- 1. PNG and EXR values of a flat emitter ----
cat >"$tmp/flat.obj" <<'EOF'
mtllib flat.mtl
v -10 -10 0
v 10 -10 0
v 10 10 0
v -10 10 0
usemtl glow
f 1 2 3 4
EOF
printf 'newmtl glow\nKd 0 0 0\nKe 0.1 0.1 0.1\n' >"$tmp/flat.mtl"
# Seen away from the quad's diagonal (x = -y): a ray through the exact shared edge of its two triangles
# may miss (Embree without its robust mode, visibility.cpp), and the CPU final image's regular sample
# grid hits it when the camera faces the centre: such a pixel reads 7/8 or 15/16 of the value (reported).
view=(--camera 5,5,3,5,5,0 --fov 40 --size 16x16 --quiet)
# png_values FILE: the distinct 8-bit values of an RGB PNG (a small decoder: zlib + the five filters).
png_values() {
  "$py" - "$1" <<'PY'
import struct, sys, zlib
d = open(sys.argv[1], "rb").read()
assert d[:8] == b"\x89PNG\r\n\x1a\n"
pos, idat, w = 8, b"", 0
while pos < len(d):
    n, kind = struct.unpack(">I4s", d[pos:pos + 8])
    body = d[pos + 8:pos + 8 + n]
    if kind == b"IHDR":
        w, h, depth, colour = struct.unpack(">IIBB", body[:10])
        assert depth == 8 and colour == 2, (depth, colour)
    elif kind == b"IDAT":
        idat += body
    pos += 12 + n
raw, bpp, stride = zlib.decompress(idat), 3, 3 * w
prev, values, k = bytearray(stride), set(), 0
while k < len(raw):
    f, line = raw[k], bytearray(raw[k + 1:k + 1 + stride])
    k += 1 + stride
    for i in range(stride):
        a = line[i - bpp] if i >= bpp else 0
        b, c = prev[i], prev[i - bpp] if i >= bpp else 0
        if f == 1: line[i] = (line[i] + a) & 255
        elif f == 2: line[i] = (line[i] + b) & 255
        elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
        elif f == 4:
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
    values |= set(line)
    prev = line
print(" ".join(str(v) for v in sorted(values)))
PY
}
# exr_range FILE: "min max" over all pixels and channels (oiiotool's statistics).
exr_range() {
  local s; s=$(oiiotool "$1" --printstats 2>/dev/null)
  echo "$(echo "$s" | sed -n 's/.*Stats Min: *\([0-9.e+-]*\).*/\1/p' | head -1) $(echo "$s" | sed -n 's/.*Stats Max: *\([0-9.e+-]*\).*/\1/p' | head -1)"
}
for method in "radiosity --patches 16" "pathtrace --spp 1"; do
  # shellcheck disable=SC2086
  for ev in "0 89" "1 124" "4 255"; do
    set -- $ev
    "$bin" "$tmp/flat.obj" "$tmp/flat.png" "${view[@]}" --method $method --exposure "$1" || { echo "FAIL: flat emitter, --method $method"; fail=1; continue; }
    got=$(png_values "$tmp/flat.png")
    if [ "$got" = "$2" ]; then echo "ok   flat L = 0.1, --method ${method%% *}, --exposure $1: PNG value $got"
    else echo "FAIL flat L = 0.1, --method ${method%% *}, --exposure $1: PNG values '$got', expected $2"; fail=1; fi
  done
  # shellcheck disable=SC2086
  "$bin" "$tmp/flat.obj" "$tmp/flat.exr" "${view[@]}" --method $method --exposure 3 || { echo "FAIL: flat emitter EXR"; fail=1; continue; }
  read -r lo hi <<<"$(exr_range "$tmp/flat.exr")"
  if awk -v a="${lo:-0}" -v b="${hi:-0}" 'BEGIN { exit !(a >= 0.1 * (1 - 1/2048) && b <= 0.1 * (1 + 1/2048)) }'; then
    echo "ok   flat L = 0.1, --method ${method%% *}: EXR in [$lo, $hi] (linear, exposure not applied)"
  else echo "FAIL flat L = 0.1, --method ${method%% *}: EXR in [$lo, $hi], expected 0.1 within half precision"; fail=1; fi
done

# ---- 2. a furnace seen by the path tracer with --pt-bounces K ----
cat >"$tmp/furnace.obj" <<'EOF'
mtllib furnace.mtl
v -1 -1 -1
v 1 -1 -1
v 1 1 -1
v -1 1 -1
v -1 -1 1
v 1 -1 1
v 1 1 1
v -1 1 1
usemtl wall
f 1 2 3 4
f 5 8 7 6
f 1 5 6 2
f 4 3 7 8
f 1 4 8 5
f 2 6 7 3
EOF
printf 'newmtl wall\nKd 0.5 0.5 0.5\nKe 1 1 1\n' >"$tmp/furnace.mtl"
for k in 1 2 0; do
  if [ "$k" = 0 ]; then opt=(); want=2.0; else opt=(--pt-bounces "$k"); want=$(awk -v k="$k" 'BEGIN { print (1 - 0.5 ^ (k + 2)) / 0.5 }'); fi
  "$bin" "$tmp/furnace.obj" "$tmp/furnace.exr" --camera 0,0,0,0,0,-1 --fov 60 --size 32x32 --method pathtrace --spp 64 "${opt[@]}" --quiet ||
    { echo "FAIL: furnace --pt-bounces $k"; fail=1; continue; }
  mean=$(oiiotool "$tmp/furnace.exr" --printstats 2>/dev/null | sed -n 's/.*Stats Avg: *\([0-9.e+-]*\).*/\1/p' | head -1)
  if awk -v m="${mean:-0}" -v w="$want" 'BEGIN { exit !(m > 0.99 * w && m < 1.01 * w) }'; then
    echo "ok   furnace rho 0.5, Ke 1, ${opt[*]:-all bounces}: mean radiance $mean, expected $want"
  else echo "FAIL furnace rho 0.5, Ke 1, ${opt[*]:-all bounces}: mean radiance ${mean:-?}, expected $want within 1%"; fail=1; fi
done

# ---- 3. --bake with a point light ----
cat >"$tmp/floor.obj" <<'EOF'
mtllib floor.mtl
v -1 0 2
v 3 0 2
v 3 0 -1
v -1 0 -1
usemtl floor
f 1 2 3 4
EOF
printf 'newmtl floor\nKd 0.5 0.25 0.125\n' >"$tmp/floor.mtl"
"$bin" "$tmp/floor.obj" "$tmp/floor.png" --camera 0,3,3,0,0,0 --size 16x16 --patches 16 --light point:0.5,1,0.25:2,3,4 --exposure 1 \
  --bake "$tmp/floor.glb" --quiet || { echo "FAIL: --bake with a light"; fail=1; }
"$py" - "$tmp/floor.glb" <<'PY' || fail=1
import json, math, struct, sys
d = open(sys.argv[1], "rb").read()
jl = struct.unpack_from("<I", d, 12)[0]
j = json.loads(d[20:20 + jl])
bin0 = 20 + jl + 8
def accessor(i):
    a = j["accessors"][i]
    bv = j["bufferViews"][a["bufferView"]]
    off = bin0 + bv.get("byteOffset", 0) + a.get("byteOffset", 0)
    return [struct.unpack_from("<3f", d, off + 12 * k) for k in range(a["count"])]
prim = j["meshes"][0]["primitives"][0]["attributes"]
pos, col = accessor(prim["POSITION"]), accessor(prim["COLOR_0"])
light, intensity, albedo, scale = (0.5, 1.0, 0.25), (2.0, 3.0, 4.0), (0.5, 0.25, 0.125), 2.0
worst = 0.0
for p, c in zip(pos, col):
    v = [light[a] - p[a] for a in range(3)]
    d2 = sum(x * x for x in v)
    cos = v[1] / math.sqrt(d2)  # the floor's normal is +y
    for ch in range(3):
        want = albedo[ch] / math.pi * intensity[ch] * cos / d2 * scale
        worst = max(worst, abs(c[ch] - want) / want)
ok = len(pos) == 6 and worst < 1e-4
print("%s --bake with a point light: %d corners, worst relative error %.2e against albedo / pi x I cos / d^2 x 2^EV"
      % ("ok  " if ok else "FAIL", len(pos), worst))
sys.exit(0 if ok else 1)
PY
exit $fail

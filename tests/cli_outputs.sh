#!/usr/bin/env bash
# tests/cli_outputs.sh RADIOSITY - what `radiosity patches` and `radiosity export-dds` write, checked
# against what they must hold (issue 31, "also untested"):
#  1. patches: a closed unit box (inward, albedo 0.2 0.4 0.6): one square per patch (the count the
#     command prints), each square facing its patch's normal, into the box, its vertex colour the
#     albedo, and the squares' areas summing to the box's 6 (exact clipping; 1e-4, the file's six
#     significant digits);
#  2. export-dds: a standard DXT1 DDS of the .radz's texture: "DDS ", a 124-byte header, width =
#     height = P (the padded size `inspect` reports), the DDPF_FOURCC flag with "DXT1", one mip
#     level, then exactly the BC1B section's bytes;
#  3. --version: one line, "radiosity" and the project's version from CMakeLists.txt (issue 34);
#  4. no silent black image (issue 34): one warning line each for nothing emitting light, the camera
#     inside closed geometry (a box whose normals face out, seen from inside), a view of back faces
#     (an inward box seen from outside) and a black image nothing else explains (a lamp outside a
#     closed room: at --exposure 0 black, and the automatic exposure would need more than +12 EV
#     to show its leak), a light inside solid geometry (a lamp in a box whose normals face out);
#     none for the Cornell box as shipped; an 8-bit image more than two stops from
#     middle grey, or a tenth clipped, names the exposure that would fix it (not an EXR).
set -u
bin=$1
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
fail=0
py=/usr/bin/python3
[ -x "$py" ] || py=python3
source "$(dirname "$0")/cli_lib.sh"
unit_box box.mtl wall "1 2 3 4" "5 8 7 6" "1 5 6 2" "4 3 7 8" "1 4 8 5" "2 6 7 3" >"$tmp/box.obj"
printf 'newmtl wall\nKd 0.2 0.4 0.6\n' >"$tmp/box.mtl"
out=$("$bin" patches "$tmp/box.obj" "$tmp/patches.obj" --patches 96) || { echo "FAIL: radiosity patches"; fail=1; }
count=$(echo "$out" | sed -n 's/^patches \([0-9]*\) .*/\1/p')
"$py" - "$tmp/patches.obj" "${count:-0}" <<'PY' || fail=1
import math, sys
verts, faces = [], []
for line in open(sys.argv[1]):
    p = line.split()
    if p and p[0] == "v":
        verts.append([float(x) for x in p[1:7]])
    elif p and p[0] == "f":
        faces.append([int(x) - 1 for x in p[1:]])
count = int(sys.argv[2])
area, worst_colour, inward = 0.0, 0.0, 0
for f in faces:
    a, b, c, d = (verts[k] for k in f)
    e1 = [b[i] - a[i] for i in range(3)]
    e2 = [d[i] - a[i] for i in range(3)]
    n = (e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0])
    area += math.sqrt(sum(x * x for x in n))  # a square: |e1 x e2| is its area
    centre = [sum(v[i] for v in (a, b, c, d)) / 4 for i in range(3)]
    inward += sum(n[i] * (0.5 - centre[i]) for i in range(3)) > 0
    for v in (a, b, c, d):
        worst_colour = max(worst_colour, max(abs(v[3 + i] - w) for i, w in enumerate((0.2, 0.4, 0.6))))
ok = count > 0 and len(faces) == count and len(verts) == 4 * count and abs(area - 6.0) <= 6e-4 and inward == count and worst_colour < 1e-5
print("%s patches: %d squares (printed %d), area %.6f (box 6), %d facing into the box, colour off by %.1e"
      % ("ok  " if ok else "FAIL", len(faces), count, area, inward, worst_colour))
sys.exit(0 if ok else 1)
PY
"$bin" precompute "$tmp/box.obj" "$tmp/box.radz" --patches 60 --transfer patches >/dev/null 2>&1 || { echo "FAIL: precompute"; fail=1; }
"$bin" export-dds "$tmp/box.radz" "$tmp/box.dds" >/dev/null || { echo "FAIL: export-dds"; fail=1; }
padded=$("$bin" inspect "$tmp/box.radz" | sed -n 's/^patches *[0-9]* (texture \([0-9]*\) x.*/\1/p')
"$py" - "$tmp/box.radz" "$tmp/box.dds" "${padded:-0}" <<'PY' || fail=1
import struct, sys
radz, dds, P = open(sys.argv[1], "rb").read(), open(sys.argv[2], "rb").read(), int(sys.argv[3])
count = struct.unpack_from("<I", radz, 12)[0]
blocks = None
for k in range(count):
    tag, crc, off, size = struct.unpack_from("<4sIQQ", radz, 32 + 24 * k)
    if tag == b"BC1B":
        blocks = radz[off:off + size]
size, flags, height, width, pitch, depth, mips = struct.unpack_from("<7I", dds, 4)
pf_size, pf_flags, fourcc = struct.unpack_from("<II4s", dds, 76)
ok = (dds[:4] == b"DDS " and size == 124 and pf_size == 32 and pf_flags & 4 and fourcc == b"DXT1" and width == P and height == P
      and P > 0 and P % 4 == 0 and mips in (0, 1) and blocks is not None and len(blocks) == (P // 4) ** 2 * 8 and dds[128:] == blocks)
print("%s export-dds: %d x %d DXT1 (P %d), %d bytes of blocks, equal to BC1B: %s"
      % ("ok  " if ok else "FAIL", width, height, P, len(dds) - 128, blocks is not None and dds[128:] == blocks))
sys.exit(0 if ok else 1)
PY
# The runtime's bytes part by part (issue 36): `render --stats` names the receivers' five parts, a
# gather's records 60 bytes each as in RECV, its sample points 24 bytes each, its rows 4 bytes a
# begin and 4 an entry (a 2-byte receiver, R <= 65,536, and a 2-byte count, as GATH stores them), and
# `inspect` prints the same parts.
"$bin" precompute "$tmp/box.obj" "$tmp/gather.radz" --patches 60 >/dev/null 2>&1 || { echo "FAIL: precompute (gather)"; fail=1; }
ins=$("$bin" inspect "$tmp/gather.radz")
echo "$ins" | grep -qE "^runtime +compressed S [0-9.]+ MB; receivers: records [0-9.]+, sample points [0-9.]+, lookup [0-9.]+, neighbours [0-9.]+, gather rows [0-9.]+ MB$" ||
  { echo "FAIL: inspect printed no runtime line"; echo "$ins"; fail=1; }
nr=$(echo "$ins" | sed -n 's/^transfer *gather: \([0-9]*\) receivers.*/\1/p')
ns=$(echo "$ins" | sed -n 's/^transfer .* \([0-9]*\) samples and .*/\1/p')
nz=$(echo "$ins" | sed -n 's/^transfer .* over \([0-9]*\) row entries.*/\1/p')
"$bin" render "$tmp/box.obj" "$tmp/gather.radz" "$tmp/g.png" --size 16x16 --light point:0.5,0.8,0.5:1,1,1 --stats "$tmp/g.json" --quiet 2>/dev/null ||
  { echo "FAIL: render --stats"; fail=1; }
"$py" - "$tmp/g.json" "${nr:-0}" "${ns:-0}" "${nz:-0}" <<'PY' || fail=1
import json, sys
b = json.load(open(sys.argv[1]))["bytes"]
nr, ns, nz = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
parts = ["receivers_records", "receivers_samples", "receivers_lookup", "receivers_neighbours", "receivers_rows"]
missing = [p for p in parts if p not in b]
if missing or nr == 0 or b["receivers_records"] != 60 * nr or b["receivers_samples"] != 24 * nr * ns or nz == 0 or b["receivers_rows"] != 4 * (nr + 1) + 4 * nz:
    print("FAIL: --stats receivers parts %s (missing %s) for %d receivers of %d samples, %d row entries"
          % ({p: b.get(p) for p in parts}, missing, nr, ns, nz))
    sys.exit(1)
PY
# 3. --version: the version CMakeLists.txt gives the project.
want=$(sed -n 's/^project(radiosity VERSION \([0-9.]*\).*/\1/p' "$(dirname "$0")/../CMakeLists.txt")
got=$("$bin" --version)
case "$got" in "radiosity $want "*) ;; *) echo "FAIL: --version printed '$got', want 'radiosity $want ...'"; fail=1;; esac
[ "$(printf '%s\n' "$got" | wc -l)" = 1 ] || { echo "FAIL: --version printed more than one line"; fail=1; }
# 4. The warnings for a black image, each one line on stderr, the image written (exit 0).
printf 'newmtl w\nKd 0.7 0.7 0.7\n' >"$tmp/w.mtl"
unit_box w.mtl w "1 2 3 4" "5 8 7 6" "1 5 6 2" "4 3 7 8" "1 4 8 5" "2 6 7 3" >"$tmp/inward.obj"
unit_box w.mtl w "4 3 2 1" "6 7 8 5" "2 6 5 1" "8 7 3 4" "5 8 4 1" "3 7 6 2" >"$tmp/outward.obj"
warns() {  # NAME WANT(regex, or "" for none) ARGS...: stderr's warning lines, exactly one matching WANT (or none)
  local name=$1 want=$2; shift 2
  "$bin" "$@" --patches 30 --size 16x16 >/dev/null 2>"$tmp/err" || { echo "FAIL warn $name: exit $?"; fail=1; return; }
  local lines; lines=$(grep -c "warning" "$tmp/err")
  if [ -z "$want" ]; then [ "$lines" = 0 ] && echo "ok   warn $name: none" || { echo "FAIL warn $name: $(cat "$tmp/err")"; fail=1; }
  elif [ "$lines" = 1 ] && grep -q -- "$want" "$tmp/err"; then echo "ok   warn $name: $(cat "$tmp/err")"
  else echo "FAIL warn $name: want one line matching '$want', got: $(cat "$tmp/err")"; fail=1; fi
}
here=$(cd "$(dirname "$0")" && pwd)
warns no-light "nothing emits light" "$tmp/inward.obj" "$tmp/a.png" --camera 0.5,0.5,0.9,0.5,0.5,0
warns inside "inside closed geometry" "$tmp/outward.obj" "$tmp/b.png" --camera 0.5,0.5,0.9,0.5,0.5,0 --sky 1,1,1
warns back-faces "of the view sees the backs of surfaces" "$tmp/inward.obj" "$tmp/c.png" --camera 0.5,0.5,4,0.5,0.5,0 --sky 1,1,1
warns black "the image is black" "$tmp/inward.obj" "$tmp/d.png" --camera 0.5,0.5,0.9,0.5,0.5,0 --light point:0.5,0.5,3:1,1,1 --exposure 0
warns nearly-black "the image is nearly black: .*would take EV +[0-9.]*, beyond the automatic exposure's +12" "$tmp/inward.obj" "$tmp/d.png" --camera 0.5,0.5,0.9,0.5,0.5,0 --light point:0.5,0.5,3:1,1,1
# A lamp inside a closed box (normals out), seen from outside: inside solid geometry, it lights nothing (issue 32).
warns enclosed-light "light 0 is inside solid geometry (256 of 256 directions" "$tmp/outward.obj" "$tmp/i.png" --camera 0.5,0.5,4,0.5,0.5,0 --light point:0.5,0.5,0.5:1,1,1
warns cornell "" "$here/../samples/CornellBox-Original-fixed.obj" "$tmp/e.png"
warns dark-png "at --exposure -4: mean .*--exposure 0\.[0-9] puts the mean at middle grey" "$here/../samples/CornellBox-Original-fixed.obj" "$tmp/f.png" --exposure -4
warns bright-png "clipped to white; --exposure" "$here/../samples/CornellBox-Original-fixed.obj" "$tmp/g.png" --exposure 4
warns dark-exr "" "$here/../samples/CornellBox-Original-fixed.obj" "$tmp/h.exr" --exposure -4
exit $fail

#!/usr/bin/env python3
"""Helper of tests/radz_reader.sh: compares formats/radz.py with the radiosity binary on one file.

  radz_reader_check.py BIN FILE.radz SEED          S x: radz.py (numpy and plain) vs `BIN multiply`
  radz_reader_check.py --scene-hash BIN FILE.radz SCENE_FILES...
  radz_reader_check.py --damage BIN FILE.radz      damaged copies refused by both readers

Tolerance for S x: |y_py - y_cpp| <= 1e-5 (|S| |x|)_i per channel, |S| |x| computed by radz.py in
double precision; the C++ product sums in single precision (relative rounding ~n 2^-24 at worst,
1.8e-5 at n = 300 for sums of like-signed terms; measured 4e-7).
"""
import os
import random
import struct
import subprocess
import sys
import tempfile
import zlib

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "formats"))
import radz  # noqa: E402


def cpp_multiply(binary, path, x, tmp):
    xf, yf = os.path.join(tmp, "x.f32"), os.path.join(tmp, "y.f32")
    with open(xf, "wb") as f:
        f.write(struct.pack("<%df" % (3 * len(x)), *[v for row in x for v in row]))
    subprocess.run([binary, "multiply", path, xf, yf], check=True)
    v = struct.unpack("<%df" % (3 * len(x)), open(yf, "rb").read())
    return [v[3 * i:3 * i + 3] for i in range(len(x))]


def check_multiply(binary, path, seed):
    name = os.path.basename(path)
    r = radz.read(path)
    rng = random.Random(int(seed))
    # x in single precision, as the file's consumers hold it.
    x = [struct.unpack("<3f", struct.pack("<3f", *(rng.uniform(0, 10) for _ in range(3)))) for _ in range(r.n)]
    with tempfile.TemporaryDirectory() as tmp:
        y_cpp = cpp_multiply(binary, path, x, tmp)
    modes = [("numpy", radz.np)] if radz.np is not None else []
    modes.append(("plain", None))
    ok = True
    for mode, np in modes:
        radz.np = np
        S = r.matrix()
        y = r.multiply(x)
        worst = 0.0
        for i in range(r.n):
            for c in range(3):
                bound = sum(abs(S[c][i][j]) * x[j][c] for j in range(r.n)) if np is None else float(abs(S[c][i]) @ [x[j][c] for j in range(r.n)])
                err = abs(y[i][c] - y_cpp[i][c])
                worst = max(worst, err / bound if bound > 0 else (0.0 if err == 0 else float("inf")))
        status = "ok  " if worst <= 1e-5 else "FAIL"
        ok &= worst <= 1e-5
        print("%s radz.py (%s) S x on %s (n %d, bounces %s, K %d): max |dy| / (|S| x) = %.2e"
              % (status, mode, name, r.n, r.bounces or "inf", r.outliers, worst))
    radz.np = modes[0][1]
    return ok


def check_scene_hash(binary, path, files):
    r = radz.read(path)
    h = radz.scene_hash(files)
    ok = h == r.scene_hash
    print("%s scene hash of %s: radz.py %016x, stored by the C++ loader %016x"
          % ("ok  " if ok else "FAIL", " + ".join(os.path.basename(f) for f in files), h, r.scene_hash))
    return ok


def refused_by_cpp(binary, path):
    p = subprocess.run([binary, "inspect", path], capture_output=True, text=True)
    lines = p.stderr.strip().split("\n")
    return p.returncode == 1 and len(lines) == 1 and lines[0].startswith("radiosity: error:"), lines[0]


def refused_by_py(path):
    try:
        radz.read(path)
        return False, "accepted"
    except radz.RadzError as e:
        return True, str(e)


def check_damage(binary, path):
    good = open(path, "rb").read()
    count = struct.unpack_from("<I", good, 12)[0]
    table = {}
    for k in range(count):
        tag, crc, off, size = struct.unpack_from("<4sIQQ", good, 32 + 24 * k)
        table[tag.decode()] = (k, off, size)
    copies = {}
    for cut in (0, 20, 31, 100, len(good) // 2, len(good) - 1):
        copies["truncated at %d" % cut] = good[:cut]
    for tag, (k, off, size) in table.items():
        b = bytearray(good)
        b[off + size // 2] ^= 0x10
        copies["flipped byte in " + tag] = bytes(b)
    b = bytearray(good)
    b[8:12] = struct.pack("<I", 1)
    copies["version 1"] = bytes(b)
    copies["trailing byte"] = good + b"\0"
    b = bytearray(good)
    b[28] = 1
    copies["reserved field 1"] = bytes(b)
    # A forged patch count with every checksum recomputed: only the size checks can catch it.
    b = bytearray(good)
    k, off, size = table["HEAD"]
    n = (1 << 20)
    struct.pack_into("<II", b, off, n, n)
    struct.pack_into("<I", b, off + 56, 4)
    struct.pack_into("<I", b, 32 + 24 * k + 4, zlib.crc32(bytes(b[off:off + size])))
    struct.pack_into("<I", b, 24, zlib.crc32(bytes(b[32:32 + 24 * count])))
    copies["forged n = 2^20, valid checksums"] = bytes(b)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for what, data in [("undamaged", good)] + list(copies.items()):
            f = os.path.join(tmp, "copy.radz")
            open(f, "wb").write(data)
            c_ref, c_msg = refused_by_cpp(binary, f)
            p_ref, p_msg = refused_by_py(f)
            want = what != "undamaged"
            good_case = c_ref == want and p_ref == want
            ok &= good_case
            print("%s %-34s C++ %-8s radz.py %-8s | %s" % ("ok  " if good_case else "FAIL", what,
                  "refuses" if c_ref else "accepts", "refuses" if p_ref else "accepts", p_msg if p_ref else c_msg))
    return ok


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[0] == "--scene-hash":
        ok = check_scene_hash(a[1], a[2], a[3:])
    elif a[0] == "--damage":
        ok = check_damage(a[1], a[2])
    else:
        ok = check_multiply(a[0], a[1], a[2])
    sys.exit(0 if ok else 1)

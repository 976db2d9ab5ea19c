#!/usr/bin/env python3
"""Helper of tests/radz_reader.sh: compares formats/radz.py with the radiosity binary on one file.

  radz_reader_check.py BIN FILE.radz SEED [SCENE]  S x: radz.py (numpy and plain) vs `BIN multiply`;
                                                   with SCENE also the lookup vs `BIN lookup` and the
                                                   receivers' light (numpy vs plain)
  radz_reader_check.py --scene-hash BIN FILE.radz SCENE_FILES...
  radz_reader_check.py --damage-rules BIN FILE.radz  copies that break the layout, table, HEAD/FPRT, PTCH,
                                                   SCAL and voxel-limit rules; multiply's bad X
  radz_reader_check.py --damage-values BIN FILE.radz HEAD, PTCH, EMIT, SKYV, PERM and OUTL value rules
                                                   broken one at a time (valid checksums): both refuse
  radz_reader_check.py --scene-hash-cases BIN SAMPLES
                                                   RADZ.md's scene hash rules, one small scene each
  radz_reader_check.py --outl                      OUTL with 4-byte columns on a synthetic section
  radz_reader_check.py --prt BIN FILE.radz         PRTT (PRT's transfer vectors): both readers agree on
                                                   a written file and refuse copies that break a rule
  radz_reader_check.py --bake BIN FILE.radz SCENE.obj
                                                   receivers' light + lookup vs `BIN render --bake`
  radz_reader_check.py --damage BIN FILE.radz      damaged copies refused by both readers
  radz_reader_check.py --damage-transfer BIN FILE.radz [kind-only]
                                                   damaged RECV, TMAP, GATH, FPRT and version, with
                                                   valid checksums, refused by both; and copies the
                                                   format allows (one triangle more, an unknown
                                                   section, another section order) accepted by both

Tolerance for S x: |y_py - y_cpp| <= 1e-5 (|S| |x|)_i per channel, |S| |x| computed by radz.py in
double precision; the C++ product sums in single precision (relative rounding ~n 2^-24 at worst,
1.8e-5 at n = 300 for sums of like-signed terms; measured 4e-7).

The lookup: on the queries `BIN points SCENE 2000` writes (points on the scene's triangles), on 600
of them moved by up to half a receiver cell per axis, and on 500 random queries around the
receivers' grid (any triangle, off its surface, any unit normal: the nearest-voxel fallback, the
clamp, corners outside the grid) plus 28 far away (up to 3.4e38), both lookups give the same count
and receivers per query (in corner order) and weights within 1e-5; radz.py evaluates RADZ.md's
arithmetic in IEEE single precision, so the records are expected to be byte-identical, and the
number that are is printed.

The bake (no lights, so the lights' direct light d is 0): `BIN render --bake` writes per triangle
corner, in the scene's triangle order, emission + albedo / pi x (sum w_k E_k); radz.py computes E
from its own S x with x = EMIT + pi L_sky SKYV and its receivers' light, and the corner's lookup
with the triangle's geometric normal; relative difference <= 1e-4 (floored at 1e-3 of the largest
corner value), for a plain OBJ + MTL scene (Kd, Ke; no textures).
"""
import json
import math
import os
import random
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib
from concurrent.futures import ThreadPoolExecutor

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
    """radz.read; its error must be one line naming the file."""
    try:
        radz.read(path)
        return False, "accepted"
    except radz.RadzError as e:
        msg = str(e)
        return "\n" not in msg and msg.startswith(path + ": "), msg


def sections(data):
    """[tag, bytes] per table entry, in table order."""
    count = struct.unpack_from("<I", data, 12)[0]
    out = []
    for k in range(count):
        tag, crc, off, size = struct.unpack_from("<4sIQQ", data, 32 + 24 * k)
        out.append([tag.decode("latin-1"), bytes(data[off:off + size])])
    return out


def build(secs, version=4):
    """A file from [tag, bytes] in table order, laid out as RADZ.md says (sections at multiples of 8,
    zero padding), every checksum and the file size computed: only the rules can refuse it."""
    pos = 32 + 24 * len(secs)
    table, body = b"", bytearray()
    for tag, b in secs:
        pad = (-pos) % 8
        body += b"\0" * pad
        pos += pad
        table += struct.pack("<4sIQQ", tag.encode("latin-1"), zlib.crc32(b), pos, len(b))
        body += b
        pos += len(b)
    return b"RADZ\r\n\x1a\n" + struct.pack("<IIQII", version, len(secs), pos, zlib.crc32(table), 0) + table + bytes(body)


def edited(data, tag, fn, packed=False):
    """data with section tag's bytes passed through fn (which edits a bytearray in place or returns
    new bytes), rebuilt with valid checksums. RECV, TMAP and GATH are stored packed (RADZ.md, Packed
    sections): fn edits their plain bytes, packed again as the writer packs them (R from RECV's
    header), unless packed is True (fn edits the stored bytes)."""
    secs = sections(data)
    R = struct.unpack_from("<I", dict(secs)["RECV"], 4)[0]
    for s in secs:
        if s[0] == tag:
            plain = tag in radz.PLAIN_HEADER and not packed
            b = bytearray(radz.unpack_section("edited", tag, s[1], R) if plain else s[1])
            res = fn(b)
            b = bytes(b if res is None else res)
            s[1] = radz.pack_section(tag, b, R) if plain else b
    return build(secs, struct.unpack_from("<I", data, 8)[0])


def judge(binary, cases, tmp):
    """cases: [(what, data, want_refused, py_message_must_contain)]; both readers on each copy (the
    C++ ones in a thread pool, radz.py in this process meanwhile)."""
    files = []
    for k, (what, data, want, needle) in enumerate(cases):
        f = os.path.join(tmp, "copy%d.radz" % k)
        with open(f, "wb") as fh:
            fh.write(data)
        files.append(f)
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        cpp = [pool.submit(refused_by_cpp, binary, f) for f in files]
        py = [refused_by_py(f) for f in files]
        cpp = [c.result() for c in cpp]
    ok = True
    for (what, data, want, needle), (c_ref, c_msg), (p_ref, p_msg) in zip(cases, cpp, py):
        good_case = c_ref == want and p_ref == want and (not want or needle is None or needle in p_msg)
        ok &= good_case
        print("%s %-52s C++ %-8s radz.py %-8s | %s%s" % ("ok  " if good_case else "FAIL", what,
              "refuses" if c_ref else "accepts", "refuses" if p_ref else "accepts", p_msg if p_ref else c_msg,
              "" if not c_ref else "  [C++: %s]" % c_msg.replace("radiosity: error: ", "")))
    return ok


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
    cases = [("undamaged", good, False, None)] + [(w, d, True, None) for w, d in copies.items()]
    with tempfile.TemporaryDirectory() as tmp:
        return judge(binary, cases, tmp)


def fnv_rehash(b):
    """FPRT's settings hash recomputed over bytes 16.. as stored."""
    struct.pack_into("<Q", b, 8, radz.fnv1a64(bytes(b[16:])))


def check_damage_transfer(binary, path, kind_only=False):
    """Copies that break one rule of RADZ.md's validation step 6 (and version, FPRT), each rebuilt
    with valid checksums so that the rule itself must refuse it; and copies the format allows.
    kind_only: the version-2 copy and the cases of the file's own transfer kind only (RECV's kind
    rules, GATH), for a second file of the other kind (the C++ binary takes ~0.4 s to start)."""
    good = open(path, "rb").read()
    r = radz.read(path)
    n, R, kind = r.n, r.receivers, r.recv_kind
    T, E, C, P, N = r.triangles, len(r.tmap_entries), len(r.tmap_cuts), len(r.tmap_planes), len(r.neighbours)
    eo = 20 + 4 * (T + 1)          # TMAP: entries
    co = eo + 12 * E               # cut records
    po = co + 12 * C               # planes
    bo = po + 16 * P               # neighbour begin
    no = bo + 4 * (R + 1)          # neighbours
    rec = lambda i: 52 + 60 * i    # RECV: receiver record i
    cases = [("undamaged (kind %d, R %d, T %d)" % (kind, R, T), good, False, None)]

    def add(what, data, want, needle, common):
        if not (kind_only and common):
            cases.append((what, data, want, needle))

    def bad(what, tag, fn, needle=None, common=True, packed=False):
        """Section tag edited by fn (its plain bytes; packed: as stored), every checksum recomputed:
        refused, radz.py naming needle."""
        add(what, edited(good, tag, fn, packed), True, needle or "section " + tag, common)

    def kb(what, tag, fn, needle=None):  # a case of this file's kind
        bad(what, tag, fn, needle, common=False)

    def put(fmt, at, *v):
        return lambda b: struct.pack_into(fmt, b, at, *v)

    def rehashed(fn):
        return lambda b: (fn(b), fnv_rehash(b)) and None

    # Version and FPRT.
    b = bytearray(good)
    b[8:12] = struct.pack("<I", 3)
    add("version 3 (version field patched)", bytes(b), True, "version 3", False)
    b[8:12] = struct.pack("<I", 5)
    add("version 5", bytes(b), True, "version 5", True)
    bad("FPRT of version 2's 104 bytes, rehashed", "FPRT", rehashed(lambda b: b.__delitem__(slice(104, None))))
    bad("FPRT gather rays changed, hash not", "FPRT", put("<I", 100, 12345), "settings hash")
    bad("FPRT cells per diagonal NaN, rehashed", "FPRT", rehashed(put("<f", 92, math.nan)), "non-finite")
    add("RECV missing", build([s for s in sections(good) if s[0] != "RECV"]), True, "section RECV", True)
    add("GATH missing", build([s for s in sections(good) if s[0] != "GATH"]), True, "section GATH", True)
    # Across sections: FPRT's transfer kind against RECV's, the patches as receivers against PTCH.
    bad("FPRT transfer kind %d, RECV %d (rehashed)" % (1 - kind, kind), "FPRT", rehashed(put("<I", 84, 1 - kind)), "transfer kind")
    if kind == 0:
        kb("FPRT gather rays 16 with kind 0 (rehashed)", "FPRT", rehashed(put("<I", 100, 16)), "gather settings")
        kb("RECV kind 0, receiver 0's centre off its patch's", "RECV", put("<f", rec(0), r.center[0][0] + 1.0), "differs from the patches")
    # RECV.
    bad("RECV kind 2", "RECV", put("<I", 0, 2))
    bad("RECV R = 2^24 + 1", "RECV", put("<I", 4, (1 << 24) + 1))
    if kind == 0:
        kb("RECV kind 0 with R = n + 1", "RECV", put("<I", 4, n + 1))
        kb("RECV kind 0 with M = 1", "RECV", put("<I", 8, 1))
        kb("RECV kind 0 with rays = 16", "RECV", put("<I", 12, 16))
        kb("RECV kind 0 with bounces = 1", "RECV", put("<I", 16, 1))
        kb("RECV kind 0, receiver 1 names patch 0", "RECV", put("<I", rec(1) + 40, 0))
        kb("RECV kind 0 made kind 1 (M 1, rays 16, bounces 1)", "RECV", put("<5I", 0, 1, R, 1, 16, 1), "needs")
    else:
        kb("RECV kind 1 with M = 0", "RECV", put("<I", 8, 0))
        kb("RECV kind 1 with rays = 65536", "RECV", put("<I", 12, 65536))
        kb("RECV kind 1 with bounces = 17", "RECV", put("<I", 16, 17))
        kb("RECV kind 1 with R = n != receivers (size)", "RECV", put("<I", 4, n), "needs")
        kb("RECV kind 1, receiver 0 names patch n", "RECV", put("<I", rec(0) + 40, n))
        kb("RECV a sample point NaN", "RECV", put("<f", rec(R) + 24 * (R // 2), math.nan))
        kb("RECV a sample normal (0, 0, 0)", "RECV", put("<3f", rec(R) + 24 * (R // 2) + 12, 0, 0, 0))
        kb("RECV one sample point short", "RECV", lambda b: b.__delitem__(slice(len(b) - 24, None)), "needs")
    bad("RECV cos_max 1.5", "RECV", put("<f", 20, 1.5))
    bad("RECV cell 0", "RECV", put("<f", 36, 0.0))
    bad("RECV dims 65536^3 (2^48 voxels)", "RECV", put("<3I", 40, 65536, 65536, 65536))
    bad("RECV receiver 0 normal (0, 2, 0)", "RECV", put("<3f", rec(0) + 12, 0, 2, 0))
    bad("RECV receiver 0 albedo 1.5", "RECV", put("<f", rec(0) + 24, 1.5))
    bad("RECV receiver 0 emitter -1", "RECV", put("<f", rec(0) + 44, -1.0))
    bad("RECV receiver 0 sky 1.5", "RECV", put("<f", rec(0) + 56, 1.5))
    bad("RECV last receiver's voxel = the grid's count", "RECV", put("<I", rec(R - 1) + 36, r.recv_cells))
    last = max(i for i in range(R) if r.recv_voxel[i] > 0)
    bad("RECV voxels decreasing (receiver %d's to 0)" % last, "RECV", put("<I", rec(last) + 36, 0))
    # TMAP.
    bad("TMAP entry receiver = R (out of range)", "TMAP", put("<I", eo + 4, R))
    bad("TMAP entry voxel = the grid's count", "TMAP", put("<I", eo, r.recv_cells))
    bad("TMAP entry cut = C (out of range)", "TMAP", put("<I", eo + 8, C))
    multi = [t for t in range(T) if r.tmap_begin[t + 1] - r.tmap_begin[t] >= 2
             and r.tmap_entries[r.tmap_begin[t + 1] - 1][0] > r.tmap_entries[r.tmap_begin[t]][0]]
    if multi:  # the triangle's first entry becomes a copy of its last (a larger voxel)
        t = multi[0]
        e, e2 = eo + 12 * r.tmap_begin[t], eo + 12 * (r.tmap_begin[t + 1] - 1)
        bad("TMAP triangle %d's entries not sorted by voxel" % t, "TMAP",
            lambda b: b.__setitem__(slice(e, e + 12), bytes(b[e2:e2 + 12])))
    bad("TMAP begin[T] != E", "TMAP", put("<I", 20 + 4 * T, E - 1))
    td = next((t for t in range(T - 1) if r.tmap_begin[t + 2] < E), None)
    if td is not None:
        bad("TMAP begin decreasing (begin[%d] > begin[%d])" % (td + 1, td + 2), "TMAP",
            put("<I", 20 + 4 * (td + 1), r.tmap_begin[td + 2] + 1), "bad entry range")
    bad("TMAP one entry more in its count (size)", "TMAP", put("<I", 4, E + 1), "need")
    if C:
        bad("TMAP cut record count 33", "TMAP", put("<I", co + 4, 33))
        c0 = r.tmap_cuts[0]
        if c0[1] < 32:
            bad("TMAP cut record side bit at its count", "TMAP", put("<I", co + 8, c0[2] | 1 << c0[1]))
        bad("TMAP cut record planes beyond P", "TMAP", put("<I", co, P - c0[1] + 1))
        bad("TMAP cut plane normal (0, 0, 0.5)", "TMAP", put("<3f", po, 0, 0, 0.5))
    i0 = next(i for i in range(R) if r.nb_begin[i + 1] - r.nb_begin[i] >= 2)
    q0 = r.nb_begin[i0]
    bad("TMAP receiver %d its own neighbour" % i0, "TMAP", put("<I", no + 4 * q0, i0))
    bad("TMAP receiver %d's neighbours not increasing" % i0, "TMAP",
        put("<2I", no + 4 * q0, r.neighbours[q0 + 1], r.neighbours[q0]))
    bad("TMAP a neighbour = R", "TMAP", put("<I", no + 4 * (N - 1), R))
    # GATH.
    if kind == 0:
        kb("GATH of kind 0 with nnz 1", "GATH", put("<I", 0, 1))
        kb("GATH of kind 0 with width 2", "GATH", put("<I", 4, 2))
        kb("GATH of kind 0 with 4 bytes more", "GATH", lambda b: bytes(b) + bytes(4))
    else:
        nnz, w = r.gather_entries, r.gather_width
        ro = 8 + 4 * (R + 1)
        ko = ro + w * nnz
        fmt = "H" if w == 2 else "I"
        g0 = next(i for i in range(R) if r.gather_begin[i + 1] - r.gather_begin[i] >= 2)
        q = r.gather_begin[g0]
        kb("GATH a count of 0", "GATH", put("<H", ko + 2 * q, 0))
        kb("GATH row %d unsorted (two receivers swapped)" % g0, "GATH",
           put("<2" + fmt, ro + w * q, r.gather_receiver[q + 1], r.gather_receiver[q]))
        kb("GATH a receiver = R", "GATH", put("<" + fmt, ro + w * (nnz - 1), R))
        kb("GATH row %d counts more rays than cast" % g0, "GATH", put("<H", ko + 2 * q, r.gather_rays))
        kb("GATH width 4 for R <= 65536", "GATH", put("<I", 4, 4))
        kb("GATH nnz 0 (size)", "GATH", put("<I", 0, 0), "need")
        kb("GATH begin[R] != nnz", "GATH", put("<I", 8 + 4 * R, nnz - 1))
        kb("GATH of a kind-1 file empty (nnz = width = 0)", "GATH", lambda b: bytes(8))
    # The packing itself (RADZ.md, Packed sections), every checksum valid: a stream cut short, a byte
    # after it, a plain size one more or less than the stream gives, a damaged stream, a section too
    # short for its plain size.
    for tag in ("RECV", "TMAP", "GATH"):
        h = radz.PLAIN_HEADER[tag]
        bad("%s packed stream cut short by 1 byte" % tag, tag, lambda b: bytes(b[:-1]), "ends early", packed=True)
        bad("%s packed stream with a byte after it" % tag, tag, lambda b: bytes(b) + b"\0", "after its zlib stream", packed=True)
        size = struct.unpack_from("<Q", dict(sections(good))[tag], h)[0]
        bad("%s plain size stated 1 more" % tag, tag, put("<Q", h, size + 1), "it states", packed=True)
        bad("%s plain size stated 1 less" % tag, tag, put("<Q", h, size - 1), "more than", packed=True)
        bad("%s plain size less than its header" % tag, tag, put("<Q", h, h - 1), "less than its header", packed=True)
        bad("%s plain size 2^40 (more than deflate gives)" % tag, tag, put("<Q", h, 1 << 40), "stream can hold", packed=True)
        bad("%s plain size 2^64 - 1" % tag, tag, put("<Q", h, (1 << 64) - 1), "stream can hold", packed=True)
        bad("%s zlib header damaged" % tag, tag, put("<B", h + 8, 0x79), "zlib stream", packed=True)
        bad("%s only its header" % tag, tag, lambda b: bytes(b[:h]), "shorter than", packed=True)
    # What the format allows: both readers accept. A TMAP with one triangle more (T + 1, an empty
    # one) is not a reader error: only a renderer checks T against its scene's triangle count.
    def one_more_triangle(b):
        struct.pack_into("<I", b, 0, T + 1)
        return bytes(b[:20 + 4 * (T + 1)]) + struct.pack("<I", E) + bytes(b[20 + 4 * (T + 1):])
    tplus = edited(good, "TMAP", one_more_triangle)
    add("TMAP T + 1 (an empty triangle): no reader error", tplus, False, None, True)
    add("an unknown section XTRA", build(sections(good) + [["XTRA", b"not read"]]), False, None, True)
    add("sections in reverse table order", build(sections(good)[::-1]), False, None, True)
    with tempfile.TemporaryDirectory() as tmp:
        ok = judge(binary, cases, tmp)
        if not kind_only:
            # Both lookups on the T + 1 copy: its new triangle has no entry (count 0), the others as before.
            f, qf, wf = os.path.join(tmp, "t1.radz"), os.path.join(tmp, "q.bin"), os.path.join(tmp, "w.bin")
            open(f, "wb").write(tplus)
            t0 = next(t for t in range(T) if r.tmap_begin[t + 1] > r.tmap_begin[t])
            c = r.recv_center[r.tmap_entries[r.tmap_begin[t0]][1]]
            nrm = r.recv_normal[r.tmap_entries[r.tmap_begin[t0]][1]]
            open(qf, "wb").write(struct.pack("<I6f", T, *c, *nrm) + struct.pack("<I6f", t0, *c, *nrm))
            subprocess.run([binary, "lookup", f, qf, wf], check=True)
            cpp = open(wf, "rb").read()
            py = radz.lookup_records(radz.read(f), radz.read_queries(qf))
            good_t = cpp == py and struct.unpack_from("<I", cpp, 0)[0] == 0 and struct.unpack_from("<I", cpp, 68)[0] >= 1
            ok &= good_t
            print("%s lookup on the T + 1 copy: triangle %d (new, no entry) count %d, triangle %d count %d, C++ and radz.py %s"
                  % ("ok  " if good_t else "FAIL", T, struct.unpack_from("<I", cpp, 0)[0], t0,
                     struct.unpack_from("<I", cpp, 68)[0], "byte-identical" if cpp == py else "DIFFER"))
    return ok


def check_damage_rules(binary, path):
    """Copies that break one of the rules both readers now enforce (RADZ.md: Layout, the table,
    HEAD's bounces, FPRT against HEAD, PTCH's sample normals, SCAL's sign, GRID's and RECV's voxel
    limit, a section of another tag), each with valid checksums; the limits' boundary cases accepted;
    and multiply's X of the wrong size or with a NaN refused by both."""
    good = open(path, "rb").read()
    r = radz.read(path)
    n, m, K, kind = r.n, r.samples, r.outliers, r.recv_kind
    secs = sections(good)
    off = {tag: struct.unpack_from("<Q", good, 32 + 24 * k + 8)[0] for k, (tag, _) in enumerate(secs)}
    cases = [("undamaged (n %d, K %d, kind %d)" % (n, K, kind), good, False, None)]

    def bad(what, data, needle):
        cases.append((what, data, True, needle))

    def ok(what, data):
        cases.append((what, data, False, None))

    def put(fmt, at, *v):
        return lambda b: struct.pack_into(fmt, b, at, *v)

    def retable(b):
        """The table's checksum recomputed after an edit of the table."""
        struct.pack_into("<I", b, 24, zlib.crc32(bytes(b[32:32 + 24 * len(secs)])))
        return bytes(b)

    # 4. Layout: sections at the first multiple of 8 after the one before, zero bytes between, none after.
    pos, body, table = 32 + 24 * len(secs), bytearray(), b""
    for k, (tag, data) in enumerate(secs):
        pad = (-pos) % 8 + (8 if k == 3 else 0)  # the fourth section 8 bytes late, zeros before it
        body += bytes(pad)
        pos += pad
        table += struct.pack("<4sIQQ", tag.encode("latin-1"), zlib.crc32(data), pos, len(data))
        body += data
        pos += len(data)
    late = b"RADZ\r\n\x1a\n" + struct.pack("<IIQII", radz.VERSION, len(secs), pos, zlib.crc32(table), 0) + table + bytes(body)
    bad("%s 8 bytes after where Layout puts it (zeros between)" % secs[3][0], late, "not at")
    head_end = off["HEAD"] + len(secs[0][1])
    assert secs[0][0] == "HEAD" and head_end % 8
    b = bytearray(good)
    b[head_end] = 1  # the padding after HEAD's 68 bytes: under no checksum
    bad("a non-zero padding byte after HEAD", bytes(b), "padding")
    b = bytearray(good + bytes(8))
    struct.pack_into("<Q", b, 16, len(b))
    bad("8 zero bytes after the last section, file_size updated", bytes(b), "after its last section")
    b = bytearray(good)
    struct.pack_into("<Q", b, 32 + 24 * 0 + 8, 32)
    bad("HEAD's offset inside the table (table checksum updated)", retable(b), "overlaps")
    # OUTL's zero padding exists when its columns are 2 bytes and K is odd: make K odd if it is not
    # (one outlier less, HEAD updated), check that copy is valid, then break its padding.
    begin, cols, vals = list(r.outlier_begin), list(r.outlier_col), list(r.outlier_value)
    odd = [list(s) for s in secs]
    if K % 2 == 0 and K > 0:
        i = max(i for i in range(n) if begin[i + 1] > begin[i])
        del cols[begin[i + 1] - 1], vals[begin[i + 1] - 1]
        begin = begin[:i + 1] + [x - 1 for x in begin[i + 1:]]
        for s in odd:
            if s[0] == "HEAD":
                hb = bytearray(s[1])
                struct.pack_into("<I", hb, 64, K - 1)
                s[1] = bytes(hb)
    if len(cols) % 2 == 1:
        outl = radz.encode_outl(begin, cols, vals, 2)
        for s in odd:
            if s[0] == "OUTL":
                s[1] = outl
        ok("OUTL with K = %d (odd): 2 padding bytes, zero" % len(cols), build(odd))
        pad_at = 4 * (n + 1) + 2 * len(cols)
        for s in odd:
            if s[0] == "OUTL":
                ob = bytearray(outl)
                ob[pad_at] = 7
                s[1] = bytes(ob)
        bad("OUTL's padding byte 7 (K = %d)" % len(cols), build(odd), "section OUTL")
    # 5. The sample points' normals, not only the patches'.
    bad("PTCH sample point 1's normal (0, 0, 0)", edited(good, "PTCH", put("<3f", 56 * n + 24 + 12, 0, 0, 0)), "sample point")
    bad("PTCH sample point 0's normal (0, 2, 0)", edited(good, "PTCH", put("<3f", 56 * n + 12, 0, 2, 0)), "sample point")
    # 6. Another tag: no tag twice, its checksum checked.
    bad("an unknown section XTRA twice", build(secs + [["XTRA", b"one"], ["XTRA", b"two"]]), "appears twice")
    x = bytearray(build(secs + [["XTRA", b"not read"]]))
    x[-1] ^= 1
    bad("an unknown section XTRA with a wrong checksum", bytes(x), "section XTRA checksum")
    # 7. The order of the steps: a missing section is found before HEAD's rules.
    nohead = [list(s) for s in secs if s[0] != "GATH"]
    for s in nohead:
        if s[0] == "HEAD":
            s[1] = struct.pack("<I", 0) + s[1][4:]
    bad("GATH missing and HEAD's n = 0: the missing section first", build(nohead), "section GATH is missing")
    # 8. HEAD against FPRT, the bounces' range, k = 1 without outliers, SCAL's sign, GRID's origin.
    def both_bounces(k):
        s2 = [list(s) for s in secs]
        for s in s2:
            hb = bytearray(s[1])
            if s[0] == "HEAD":
                struct.pack_into("<I", hb, 8, k)
            elif s[0] == "FPRT":
                struct.pack_into("<I", hb, 28, k)
                fnv_rehash(hb)
            s[1] = bytes(hb)
        return build(s2)
    bad("FPRT bounces %d, HEAD %d (rehashed)" % (r.fp_bounces + 1, r.bounces),
        edited(good, "FPRT", lambda b: (struct.pack_into("<I", b, 28, r.fp_bounces + 1), fnv_rehash(b)) and None), "disagrees with HEAD")
    bad("FPRT outliers per row + 1 (rehashed)",
        edited(good, "FPRT", lambda b: (struct.pack_into("<I", b, 44, r.fp_outliers_per_row + 1), fnv_rehash(b)) and None), "disagrees with HEAD")
    bad("HEAD and FPRT bounces 65537", both_bounces(65537), "bounces")
    if r.bounces != 1:
        ok("HEAD and FPRT bounces 65536 (the limit)", both_bounces(65536))
    if K > 0:
        bad("HEAD and FPRT bounces 1 with K = %d outliers" % K, both_bounces(1), "outliers")
    bad("SCAL a row factor -1", edited(good, "SCAL", put("<f", 0, -1.0)), "negative factor")
    bad("SCAL a column factor -0.5", edited(good, "SCAL", put("<f", 12 * n + 4, -0.5)), "negative factor")
    bad("GRID origin x NaN", edited(good, "GRID", put("<f", 0, math.nan)), "non-finite")
    # 10. The voxel limit, 2^24 per grid, at read time; exactly 2^24 is valid where nothing else depends on it.
    bad("GRID dims 4097 x 4096 x 1 (2^24 + 4096 voxels)", edited(good, "GRID", put("<3I", 16, 4097, 4096, 1)), "voxels, more than")
    bad("RECV dims 4097 x 4096 x 1", edited(good, "RECV", put("<3I", 40, 4097, 4096, 1)), "voxels, more than")
    if kind == 1 and max(r.voxel) < 1 << 24 and max(r.recv_voxel) < 1 << 24 and max(e[0] for e in r.tmap_entries) < 1 << 24:
        ok("GRID dims 4096 x 4096 x 1 (2^24 voxels)", edited(good, "GRID", put("<3I", 16, 4096, 4096, 1)))
        ok("RECV dims 4096 x 4096 x 1 (2^24 voxels)", edited(good, "RECV", put("<3I", 40, 4096, 4096, 1)))
    with tempfile.TemporaryDirectory() as tmp:
        good_ok = judge(binary, cases, tmp)
        # 11. multiply's X: exactly 12 n bytes, every value finite; both refuse anything else.
        xs = {"X of 12 n - 4 bytes": struct.pack("<%df" % (3 * n - 1), *([1.0] * (3 * n - 1))),
              "X of 12 n + 12 bytes": struct.pack("<%df" % (3 * n + 3), *([1.0] * (3 * n + 3))),
              "X with a NaN": struct.pack("<%df" % (3 * n), *([1.0] * (3 * n - 1) + [math.nan])),
              "X with an infinity": struct.pack("<%df" % (3 * n), *([math.inf] + [1.0] * (3 * n - 1)))}
        for what, data in xs.items():
            xf, yf = os.path.join(tmp, "x.f32"), os.path.join(tmp, "y.f32")
            open(xf, "wb").write(data)
            c = subprocess.run([binary, "multiply", path, xf, yf], capture_output=True, text=True)
            p = subprocess.run([sys.executable, os.path.join(os.path.dirname(radz.__file__), "radz.py"), "multiply", path, xf, yf],
                               capture_output=True, text=True)
            both = c.returncode == 1 and p.returncode == 1 and len(c.stderr.strip().split("\n")) == 1 and len(p.stderr.strip().split("\n")) == 1
            good_ok &= both
            print("%s multiply with %-44s C++ %s, radz.py %s | %s" % ("ok  " if both else "FAIL", what, "refuses" if c.returncode else "accepts",
                  "refuses" if p.returncode else "accepts", p.stderr.strip()))
    return good_ok


def check_damage_values(binary, path):
    """RADZ.md's value rules (radz.cpp's read_radz, radz.py's read: HEAD's channels, outlier rule,
    encoder and order ids, max and shift, outliers per row, sample count; PTCH's area, normal,
    albedo, emission and voxel order; EMIT's sign; SKYV's range; PERM; OUTL's row ranges and column
    order), each broken alone in a copy with every checksum recomputed (and FPRT rehashed where
    it repeats a HEAD field, so that only the rule under test can refuse it): both readers must
    refuse each, for the rule's own reason (the message names it, in both readers), and accept the
    boundary values the rules allow. The file must have a final gather (RECV kind 1): with kind 0,
    RECV repeats PTCH, EMIT and SKYV and its own check would refuse those copies first."""
    good = open(path, "rb").read()
    r = radz.read(path)
    n, m, K, opr = r.n, r.samples, r.outliers, r.outliers_per_row
    assert r.recv_kind == 1, "needs a file with a final gather"
    cases = [("undamaged (n %d, K %d, %d outliers per row)" % (n, K, opr), good, False, None)]

    def bad(what, data, needle):
        cases.append((what, data, True, needle))

    def ok(what, data):
        cases.append((what, data, False, None))

    def put(fmt, at, *v):
        return lambda b: struct.pack_into(fmt, b, at, *v)

    def head_and_fprt(head_at, fprt_at, v):
        """HEAD's u32 at head_at and FPRT's at fprt_at both v, FPRT rehashed."""
        secs = sections(good)
        for sec in secs:
            b = bytearray(sec[1])
            if sec[0] == "HEAD":
                struct.pack_into("<I", b, head_at, v)
            elif sec[0] == "FPRT":
                struct.pack_into("<I", b, fprt_at, v)
                fnv_rehash(b)
            sec[1] = bytes(b)
        return build(secs)

    # HEAD (RADZ.md, HEAD): channels 3; outlier rule 2; encoder and order ids 0..2; max_c > 0;
    # 0 < shift_c <= 100; outliers per row <= n; 1 <= m <= 4096.
    bad("HEAD channels 4", edited(good, "HEAD", put("<I", 12, 4)), "3 channels")
    bad("HEAD outlier rule 1 (version 1's)", edited(good, "HEAD", put("<I", 40, 1)), "outlier rule 1 (version 4 has rule 2 only)")
    bad("HEAD outlier rule 3", edited(good, "HEAD", put("<I", 40, 3)), "outlier rule 3")
    bad("HEAD and FPRT encoder 3", head_and_fprt(48, 52, 3), "unknown encoder or order")
    bad("HEAD and FPRT order 3", head_and_fprt(52, 48, 3), "unknown encoder or order")
    ok("HEAD and FPRT encoder 2 (informative)", head_and_fprt(48, 52, 2))
    ok("HEAD and FPRT order 0 (informative)", head_and_fprt(52, 48, 0))
    bad("HEAD max_g 0", edited(good, "HEAD", put("<f", 20, 0.0)), "non-positive scale")
    bad("HEAD max_r -1", edited(good, "HEAD", put("<f", 16, -1.0)), "non-positive scale")
    bad("HEAD shift_b 0", edited(good, "HEAD", put("<f", 36, 0.0)), "non-positive scale")
    bad("HEAD shift_r 100.01", edited(good, "HEAD", put("<f", 28, 100.01)), "non-positive scale")
    ok("HEAD shift_r 100 (the limit)", edited(good, "HEAD", put("<f", 28, 100.0)))
    bad("HEAD max_b NaN", edited(good, "HEAD", put("<f", 24, math.nan)), "non-finite")
    bad("HEAD and FPRT outliers per row n + 1", head_and_fprt(44, 44, n + 1), "exceeds its rule")
    if K > 0:
        bad("HEAD and FPRT outliers per row 0 with K = %d" % K, head_and_fprt(44, 44, 0), "exceeds its rule")
    bad("HEAD sample count 0", edited(good, "HEAD", put("<I", 60, 0)), "impossible sample count")
    bad("HEAD sample count 4097", edited(good, "HEAD", put("<I", 60, 4097)), "impossible sample count")
    bad("HEAD K + 1 (OUTL's size no longer fits)", edited(good, "HEAD", put("<I", 64, K + 1)), "section OUTL is")
    # PTCH, 56 bytes per patch: centre, normal, area at 24, albedo at 28, emission at 40, voxel at 52.
    bad("PTCH patch 2's area 0", edited(good, "PTCH", put("<f", 56 * 2 + 24, 0.0)), "bad area or normal")
    bad("PTCH patch 0's area -1", edited(good, "PTCH", put("<f", 24, -1.0)), "bad area or normal")
    bad("PTCH patch 1's normal (0, 2, 0)", edited(good, "PTCH", put("<3f", 56 + 12, 0.0, 2.0, 0.0)), "bad area or normal")
    bad("PTCH patch 3's albedo r 1.001", edited(good, "PTCH", put("<f", 56 * 3 + 28, 1.001)), "albedo outside [0, 1]")
    bad("PTCH patch 0's albedo g -0.01", edited(good, "PTCH", put("<f", 28 + 4, -0.01)), "albedo outside [0, 1]")
    bad("PTCH patch 4's emission b -0.5", edited(good, "PTCH", put("<f", 56 * 4 + 48, -0.5)), "negative emission")
    ok("PTCH patch 3's albedo (1, 0, 1) (the limits)", edited(good, "PTCH", put("<3f", 56 * 3 + 28, 1.0, 0.0, 1.0)))
    last = n - 1
    bad("PTCH last patch's voxel below the one before",
        edited(good, "PTCH", put("<I", 56 * last + 52, r.voxel[last - 1] - 1 if r.voxel[last - 1] > 0 else 0)) if r.voxel[last - 1] > 0 else
        edited(good, "PTCH", put("<I", 52, r.voxel[1] + 1)), "bad voxel index")
    # EMIT: irradiance >= 0; SKYV: visibility in [0, 1]; PERM a permutation.
    bad("EMIT patch 5's irradiance g -1e-3", edited(good, "EMIT", put("<f", 12 * 5 + 4, -1e-3)), "negative irradiance")
    bad("SKYV patch 2's visibility 1.0001", edited(good, "SKYV", put("<f", 8, 1.0001)), "sky visibility outside [0, 1]")
    bad("SKYV patch 0's visibility -0.25", edited(good, "SKYV", put("<f", 0, -0.25)), "sky visibility outside [0, 1]")
    ok("SKYV visibilities 0 and 1 (the limits)", edited(good, "SKYV", lambda b: struct.pack_into("<2f", b, 0, 0.0, 1.0)))
    bad("PERM entry 1 equal to entry 0", edited(good, "PERM", put("<I", 4, r.perm[0])), "not a permutation")
    bad("PERM entry 0 = n", edited(good, "PERM", put("<I", 0, n)), "not a permutation")
    # OUTL: (n + 1) u32 row index, K u16 columns strictly increasing within a row.
    rows2 = [i for i in range(n) if r.outlier_begin[i + 1] - r.outlier_begin[i] >= 2]
    if rows2:
        i = rows2[0]
        q = r.outlier_begin[i]
        a, b2 = r.outlier_col[q], r.outlier_col[q + 1]
        col = 4 * (n + 1)
        bad("OUTL row %d's first two columns swapped" % i,
            edited(good, "OUTL", lambda b: struct.pack_into("<2H", b, col + 2 * q, b2, a)), "out of range or out of order")
        bad("OUTL row %d's second column equal to its first" % i,
            edited(good, "OUTL", lambda b: struct.pack_into("<H", b, col + 2 * (q + 1), a)), "out of range or out of order")
        bad("OUTL row %d's first column n" % i,
            edited(good, "OUTL", lambda b: struct.pack_into("<H", b, col + 2 * q, n)), "out of range or out of order")
        # Row i one outlier shorter, row i - 1 (or i + 1) one longer: sizes still fit HEAD's K.
        j = i + 1 if i + 1 < n else i - 1
        lo = min(i, j)
        bad("OUTL rows %d and %d: an index out of order" % (lo, lo + 1),
            edited(good, "OUTL", lambda b: struct.pack_into("<I", b, 4 * (lo + 1), r.outlier_begin[lo + 2] + 1)), "bad outlier range")
    full = [i for i in range(n) if r.outlier_begin[i + 1] - r.outlier_begin[i] == opr]
    if full and opr > 0:
        i = full[0]
        # Row i takes the next row's first outlier: opr + 1 in one row (begin[i + 1] one later).
        if i + 1 < n and r.outlier_begin[i + 2] > r.outlier_begin[i + 1]:
            bad("OUTL row %d with %d outliers (per row %d)" % (i, opr + 1, opr),
                edited(good, "OUTL", lambda b: struct.pack_into("<I", b, 4 * (i + 1), r.outlier_begin[i + 1] + 1)), "bad outlier range")
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for k, (what, data, want, needle) in enumerate(cases):
            f = os.path.join(tmp, "copy%d.radz" % k)
            with open(f, "wb") as fh:
                fh.write(data)
            files.append(f)
        with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
            cpp = [pool.submit(refused_by_cpp, binary, f) for f in files]
            py = [refused_by_py(f) for f in files]
            cpp = [c.result() for c in cpp]
        all_ok = True
        for (what, data, want, needle), (c_ref, c_msg), (p_ref, p_msg) in zip(cases, cpp, py):
            good_case = c_ref == want and p_ref == want and (not want or (needle in p_msg and needle in c_msg))
            all_ok &= good_case
            print("%s %-56s C++ %-8s radz.py %-8s | %s%s" % ("ok  " if good_case else "FAIL", what, "refuses" if c_ref else "accepts",
                  "refuses" if p_ref else "accepts", p_msg if p_ref else "", "" if not c_ref else "  [C++: %s]" % c_msg.replace("radiosity: error: ", "")))
    return all_ok


def png(rgba):
    """A 2 x 2 RGBA PNG of one colour (stored zlib stream, CRCs as PNG says)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    raw = b"".join(b"\0" + bytes(rgba) * 2 for _ in range(2))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 8, 6, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def check_scene_hash_cases(binary, samples):
    """RADZ.md's scene hash rules, one scene per rule: radz.py's scene_files + scene_hash on the scene
    file alone equals the hash the C++ loader stored by `radiosity precompute`, and the files it
    lists are the ones the rule names (so a rule read wrongly fails here, not only a hash)."""
    lines = open(os.path.join(samples, "CornellBox-Original.obj"), "rb").read().split(b"\n")
    geometry = b"\n".join(l for l in lines if not l.startswith(b"mtllib")) + b"\n"
    mtl = open(os.path.join(samples, "CornellBox-Original.mtl"), "rb").read().rstrip(b"\n") + b"\n"
    colour = iter(range(1, 200))

    def image():
        c = next(colour)
        return png((c, 255 - c, 7 * c % 256, 255))
    # name: (files {path: bytes}, the scene file, the files the rule says are hashed, in order)
    cases = {
        "map_Kd with options -s 1 1 1 -bm 0.5 -clamp on": (
            {"a.obj": b"mtllib a.mtl\n" + geometry, "a.mtl": mtl + b"map_Kd -s 1 1 1 -bm 0.5 -clamp on wood.png\n",
             "wood.png": image(), "1": image()}, "a.obj", ["a.obj", "a.mtl", "wood.png"]),
        "map_Kd name with spaces, trailing blanks, tab separator": (
            {"a.obj": b"mtllib a.mtl\n" + geometry, "a.mtl": mtl + b"map_Kd\tmy wood.png \t \r\n",
             "my wood.png": image(), "my": image()}, "a.obj", ["a.obj", "a.mtl", "my wood.png"]),
        "map_Kd in a subfolder, map_d with options only names its rest": (
            {"a.obj": b"mtllib a.mtl\n" + geometry, "a.mtl": mtl + b"map_Kd tex/wood.png\nmap_d -clamp on\n",
             "tex/wood.png": image(), "-clamp on": image()}, "a.obj", ["a.obj", "a.mtl", "tex/wood.png", "-clamp on"]),
        "a repeated map_Kd: the last that names an image wins": (
            {"a.obj": b"mtllib a.mtl\n" + geometry, "a.mtl": mtl + b"map_Kd first.png\nmap_Kd -s 2 2 2\nmap_Kd second.png\nmap_kd third.png\n",
             "first.png": image(), "second.png": image(), "third.png": image()}, "a.obj", ["a.obj", "a.mtl", "second.png"]),
        "an MTL in another folder names images from the OBJ's folder": (
            {"a.obj": b"mtllib mtl/b.mtl\n" + geometry, "mtl/b.mtl": mtl + b"map_Kd wood.png\n",
             "wood.png": image(), "mtl/wood.png": image()}, "a.obj", ["a.obj", "mtl/b.mtl", "wood.png"]),
        "mtllib names: a missing one passed over, a loaded one skipped, escaped space": (
            {"a.obj": b"mtllib missing.mtl a.mtl\nmtllib a.mtl my\\ b.mtl c.mtl\n" + geometry,
             "a.mtl": mtl, "my b.mtl": b"newmtl extra\nmap_Kd wood.png\n", "c.mtl": mtl, "wood.png": image()},
            "a.obj", ["a.obj", "a.mtl", "my b.mtl", "wood.png"]),
        "map_Kd of an image that does not decode still counts": (
            {"a.obj": b"mtllib a.mtl\n" + geometry, "a.mtl": mtl + b"map_Kd notapng.png\n", "notapng.png": b"not a png"},
            "a.obj", ["a.obj", "a.mtl", "notapng.png"]),
    }
    # glTF: two quads (a floor, an emitter above it), an external buffer and images named by
    # percent-encoded URIs (%20 a space, + a space, %2B a plus), one in a subfolder, one a data URI,
    # one missing beside the glTF but present in the working directory (which is not searched).
    pos = [(-1, 0, -1), (1, 0, -1), (1, 0, 1), (-1, 0, 1), (-0.3, 1, -0.3), (-0.3, 1, 0.3), (0.3, 1, 0.3), (0.3, 1, -0.3)]
    buf = struct.pack("<24f", *[c for p in pos for c in p]) + struct.pack("<12H", 0, 2, 1, 0, 3, 2, 4, 6, 5, 4, 7, 6)
    import base64
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "buffers": [{"uri": "my%20buffer+1.bin", "byteLength": len(buf)}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 96}, {"buffer": 0, "byteOffset": 96, "byteLength": 24}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 8, "type": "VEC3", "min": [-1, 0, -1], "max": [1, 1, 1]},
                         {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}],
           "images": [{"uri": "img/a%20b%2Bc.png"}, {"uri": "data:image/png;base64," + base64.b64encode(image()).decode()},
                      {"uri": "missing%20image.png"}],
           "textures": [{"source": 0}, {"source": 1}, {"source": 2}],
           "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}, "emissiveFactor": [1, 1, 1]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}]}
    cases["glTF: percent-encoded URIs, + as a space, a data URI, a missing image"] = (
        {"g/scene.gltf": json.dumps(doc).encode(), "g/my buffer 1.bin": buf, "g/img/a b+c.png": image(),
         "missing image.png": image()}, "g/scene.gltf", ["g/scene.gltf", "g/my buffer 1.bin", "g/img/a b+c.png"])
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        def run(item):
            k, (name, (files, scene, want)) = item
            d = os.path.join(tmp, "case%d" % k)
            for f, data in files.items():
                os.makedirs(os.path.dirname(os.path.join(d, f)), exist_ok=True)
                open(os.path.join(d, f), "wb").write(data)
            out = os.path.join(d, "out.radz")
            # From inside the glTF's folder's parent: the tool must not look in the working directory.
            p = subprocess.run([os.path.abspath(binary), "precompute", os.path.join(d, scene), out, "--patches", "40", "--transfer", "patches"],
                               capture_output=True, text=True, cwd=d)
            return name, d, scene, want, p
        with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
            results = list(pool.map(run, enumerate(cases.items())))
        for name, d, scene, want, p in results:
            if p.returncode != 0:
                ok = False
                print("FAIL scene hash case %s: precompute failed: %s" % (name, p.stderr.strip()))
                continue
            files = radz.scene_files(os.path.join(d, scene))
            listed = [os.path.relpath(os.fsdecode(f), d) for f in files]
            h, stored = radz.scene_hash(files), radz.read(os.path.join(d, "out.radz")).scene_hash
            good = h == stored and listed == want
            ok &= good
            print("%s scene hash: %-70s radz.py %016x, C++ %016x; files %s" % ("ok  " if good else "FAIL", name, h, stored,
                  " + ".join(listed) + ("" if listed == want else " (RADZ.md says %s)" % " + ".join(want))))
    return ok


def check_outl_wide():
    """OUTL with 4-byte columns (n > 65,536; a real file is over 2 GB): radz.py's encoder gives the
    bytes RADZ.md lays out, its decoder reads them back, and refuses a column >= n."""
    n = 70000
    begin = [0] * (n + 1)
    rows = {0: [5, 65535, 65536, 69999], 40000: [1], 69999: [0, 70000 - 2]}
    cols, vals = [], []
    for i in range(n):
        for j in rows.get(i, []):
            cols.append(j)
            vals.append((float(i), -float(j), 0.5))
        begin[i + 1] = len(cols)
    data = radz.encode_outl(begin, cols, vals, 4)
    K = len(cols)
    # Known bytes: the row index, then u32 columns (no padding: 4-byte columns keep 4-byte alignment).
    want = struct.pack("<%dI" % (n + 1), *begin) + struct.pack("<%dI" % K, *cols) + struct.pack("<%df" % (3 * K), *[x for v in vals for x in v])
    ok = data == want and len(data) == 4 * (n + 1) + 4 * K + 12 * K
    b, c, v = radz.decode_outl(radz.Section("synthetic", "OUTL", data), n, K, 4, 4)
    ok &= b == begin and c == cols and [tuple(x) for x in v] == [tuple(x) for x in vals]
    bad = bytearray(data)
    struct.pack_into("<I", bad, 4 * (n + 1) + 4 * 3, n)  # row 0's last column = n
    try:
        radz.decode_outl(radz.Section("synthetic", "OUTL", bytes(bad)), n, K, 4, 4)
        refused = False
    except radz.RadzError as e:
        refused = "out of range" in str(e)
    ok &= refused
    # And 2-byte columns with K odd: 2 zero padding bytes before the values.
    two = radz.encode_outl([0, 1, 1], [1], [(1.0, 2.0, 3.0)], 2)
    ok &= two == struct.pack("<3IH2x3f", 0, 1, 1, 1, 1.0, 2.0, 3.0)
    print("%s radz.py OUTL with 4-byte columns (n %d, K %d, columns up to %d): encoded as laid out, decoded back, column n refused; "
          "2-byte columns with K odd padded" % ("ok  " if ok else "FAIL", n, K, max(cols)))
    return ok


def lookup_records(data):
    out = []
    for k in range(len(data) // 68):
        v = struct.unpack_from("<I" + "If" * 8, data, 68 * k)
        out.append((v[0], v[1:1 + 2 * v[0]:2], v[2:2 + 2 * v[0]:2]))
    return out


def compare_lookup(path, queries, cpp_raw, py_raw, label):
    """Both lookups' W records for the same queries: counts, receivers (in order), weights."""
    cpp, py = lookup_records(cpp_raw), lookup_records(py_raw)
    bad_count = sum(a[0] != b[0] for a, b in zip(cpp, py))
    bad_recv = sum(a[0] == b[0] and a[1] != b[1] for a, b in zip(cpp, py))
    same_set = sum(a[0] == b[0] and a[1] != b[1] and sorted(a[1]) == sorted(b[1]) for a, b in zip(cpp, py))
    dw = max([abs(x - y) for a, b in zip(cpp, py) if a[1] == b[1] for x, y in zip(a[2], b[2])] + [0.0])
    exact = sum(cpp_raw[68 * k:68 * k + 68] == py_raw[68 * k:68 * k + 68] for k in range(len(queries)))
    hist = [0] * 9
    for a in py:
        hist[a[0]] += 1
    ok = len(cpp) == len(py) == len(queries) and bad_count == 0 and bad_recv == 0 and dw <= 1e-5
    print("%s radz.py lookup on %s, %d %s: count differs %d, receivers differ %d (same set %d), max |dw| %.2e, "
          "byte-identical %d / %d; receivers per query 0..8: %s"
          % ("ok  " if ok else "FAIL", os.path.basename(path), len(queries), label, bad_count, bad_recv, same_set, dw,
             exact, len(queries), " ".join(str(h) for h in hist)))
    return ok


def check_lookup(binary, path, scene, seed):
    r = radz.read(path)
    rng = random.Random(int(seed))
    sets = []
    with tempfile.TemporaryDirectory() as tmp:
        qfile, wfile = os.path.join(tmp, "q.bin"), os.path.join(tmp, "w.bin")
        subprocess.run([binary, "points", scene, "2000", qfile], check=True, capture_output=True)
        points = open(qfile, "rb").read()
        sets.append(("points of `radiosity points`", points))
        # The same points moved by up to half a receiver cell along each axis (triangle and normal
        # kept): the neighbours' plane-distance and orientation tests, corners near cell faces.
        recs = []
        for k in range(600):
            t, *pn = struct.unpack_from("<I6f", points, 28 * (k % (len(points) // 28)))
            p = [pn[a] + rng.uniform(-0.5, 0.5) * r.recv_cell for a in range(3)]
            recs.append(struct.pack("<I6f", t, *p, *pn[3:]))
        sets.append(("points moved by up to half a cell", b"".join(recs)))
        # Off-surface queries: any triangle, a point anywhere around the receivers' grid (30% beyond
        # it on every side), any unit normal: the nearest-voxel fallback, the clamp, corners outside.
        lo = [r.recv_origin[a] for a in range(3)]
        hi = [r.recv_origin[a] + r.recv_cell * r.recv_dims[a] for a in range(3)]
        recs = []
        for _ in range(500):
            p = [rng.uniform(lo[a] - 0.3 * (hi[a] - lo[a]), hi[a] + 0.3 * (hi[a] - lo[a])) for a in range(3)]
            v = [rng.gauss(0, 1) for _ in range(3)]
            ln = math.sqrt(sum(x * x for x in v)) or 1.0
            recs.append(struct.pack("<I6f", rng.randrange(r.triangles), *p, *[x / ln for x in v]))
        # And points far outside (RADZ.md clamps c, b and f so that a float-to-integer conversion
        # never overflows), up to the largest float32.
        for big in (2.6e8, 3e9, 1e30, 3.4e38):
            for sgn in (1, -1):
                for axis in range(3):
                    p = [0.0, 0.0, 0.0]
                    p[axis] = sgn * big
                    recs.append(struct.pack("<I6f", rng.randrange(r.triangles), *p, 0.0, 1.0, 0.0))
            recs.append(struct.pack("<I6f", rng.randrange(r.triangles), big, -big, big, 0.0, 0.0, 1.0))
        sets.append(("random off-surface and far queries", b"".join(recs)))
        # One run of each lookup over all the queries.
        open(qfile, "wb").write(b"".join(q for _, q in sets))
        subprocess.run([binary, "lookup", path, qfile, wfile], check=True)
        cpp_raw = open(wfile, "rb").read()
        queries = radz.read_queries(qfile)
        py_raw = radz.lookup_records(r, queries, qfile)
    ok, at = True, 0
    for label, q in sets:
        k = len(q) // 28
        ok &= compare_lookup(path, queries[at:at + k], cpp_raw[68 * at:68 * (at + k)], py_raw[68 * at:68 * (at + k)], label)
        at += k
    ok &= len(cpp_raw) == 68 * at
    return ok


def check_receiver_light(path, seed):
    """RADZ.md "The receivers' light, per frame": numpy and plain agree, and kind 0 is its formula."""
    r = radz.read(path)
    rng = random.Random(int(seed) + 7)
    y = [tuple(rng.uniform(0, 2) for _ in range(3)) for _ in range(r.n)]
    d = [tuple(rng.uniform(0, 5) for _ in range(3)) for _ in range(r.receivers)]
    sky = (0.3, 0.5, 0.7)
    keep = radz.np
    modes = ([("numpy", keep)] if keep is not None else []) + [("plain", None)]
    results = []
    for mode, np in modes:
        radz.np = np
        results.append((mode, r.receiver_light(y, d if r.recv_kind == 1 else None, sky)))
    radz.np = keep
    ok, worst = True, 0.0
    base = results[-1][1]
    for mode, E in results:
        for a, b in zip(E, base):
            for c in range(3):
                worst = max(worst, abs(a[c] - b[c]) / max(1e-30, abs(b[c])))
    ok &= worst <= 1e-12 and len(base) == r.receivers
    if r.recv_kind == 0:  # E_r = emitter_r + pi L_sky sky_r + y_r
        for i in range(r.receivers):
            for c in range(3):
                want = r.recv_emitter[i][c] + math.pi * sky[c] * r.recv_sky[i] + y[i][c]
                ok &= abs(base[i][c] - want) <= 1e-12 * max(1.0, abs(want))
    mean = [sum(e[c] for e in base) / len(base) for c in range(3)]
    print("%s radz.py receivers' light on %s (kind %d, %d receivers, %d gather bounces): %s; mean E %.4g %.4g %.4g"
          % ("ok  " if ok else "FAIL", os.path.basename(path), r.recv_kind, r.receivers, r.gather_bounces,
             " and ".join(m for m, _ in results) + (" agree to %.1e" % worst if len(results) > 1 else " only"), *mean))
    return ok


def obj_polygons(path):
    """[(vertex keys of one face, material)] and the materials' Kd, Ke of a plain OBJ + MTL (no
    textures: their albedo would be the texture's mean); None if the scene is not that simple."""
    verts, faces, mat, mtls = [], [], None, []
    key = lambda v: tuple(round(c, 4) for c in v)
    for line in open(path):
        w = line.split("#")[0].split()
        if not w:
            continue
        if w[0] == "v":
            verts.append(tuple(float(x) for x in w[1:4]))
        elif w[0] == "usemtl":
            mat = w[1]
        elif w[0] == "mtllib":
            mtls.append(os.path.join(os.path.dirname(path), w[1]))
        elif w[0] == "f":
            idx = [int(x.split("/")[0]) for x in w[1:]]
            faces.append(({key(verts[i - 1 if i > 0 else len(verts) + i]) for i in idx}, mat))
    mats, cur = {}, None
    for m in mtls:
        for line in open(m):
            w = line.split("#")[0].split()
            if not w:
                continue
            if w[0] == "newmtl":
                cur = mats.setdefault(w[1], {"Kd": (0.0, 0.0, 0.0), "Ke": (0.0, 0.0, 0.0)})
            elif w[0] in ("Kd", "Ke") and cur is not None:
                cur[w[0]] = tuple(float(x) for x in w[1:4])
            elif w[0].startswith("map_"):
                return None
    return faces, mats, key


def check_bake(binary, path, scene):
    """End to end, without lights (so d = 0): `radiosity render --bake` writes per triangle corner
    emission + albedo / pi x (transfer of E at the corner); radz.py computes E from its own S x
    (x = EMIT + pi L_sky SKYV), its receivers' light and its lookup, for no sky and a sky."""
    parsed = obj_polygons(scene)
    if parsed is None:
        print("ok   bake of %s skipped: textured materials" % os.path.basename(scene))
        return True
    faces, mats, key = parsed
    r = radz.read(path)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for sky in ((0.0, 0.0, 0.0), (0.2, 0.3, 0.5)):
            glb = os.path.join(tmp, "bake.glb")
            subprocess.run([binary, "render", scene, path, os.path.join(tmp, "out.png"), "--size", "16x16",
                            "--sky", "%g,%g,%g" % sky, "--bake", glb, "--exposure", "0"], check=True, capture_output=True)
            d = open(glb, "rb").read()
            jl = struct.unpack_from("<I", d, 12)[0]
            j = json.loads(d[20:20 + jl])
            binary_chunk = 20 + jl + 8

            def accessor(i):
                a = j["accessors"][i]
                bv = j["bufferViews"][a["bufferView"]]
                off = binary_chunk + bv.get("byteOffset", 0) + a.get("byteOffset", 0)
                return [struct.unpack_from("<3f", d, off + 12 * k) for k in range(a["count"])]
            prim = j["meshes"][0]["primitives"][0]["attributes"]
            pos, col = accessor(prim["POSITION"]), accessor(prim["COLOR_0"])
            x = [tuple(r.emit[i][c] + math.pi * sky[c] * r.sky[i] for c in range(3)) for i in range(r.n)]
            E = r.receiver_light(r.multiply(x), None, sky)
            worst, bad_tri = 0.0, 0
            scale = max(max(c) for c in col) or 1.0
            by_vertex = {}
            for ks, m in faces:
                for v in ks:
                    by_vertex.setdefault(v, []).append((ks, m))
            for t in range(len(pos) // 3):
                tri = pos[3 * t:3 * t + 3]
                keys = {key(v) for v in tri}
                ms = {m for ks, m in by_vertex.get(key(tri[0]), []) if keys <= ks}
                if len(ms) != 1:
                    bad_tri += 1
                    continue
                m = mats[ms.pop()]
                e1 = [tri[1][a] - tri[0][a] for a in range(3)]
                e2 = [tri[2][a] - tri[0][a] for a in range(3)]
                nrm = (e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0])
                ln = math.sqrt(sum(v * v for v in nrm))
                for k in range(3):
                    T = r.transfer_value(E, t, tri[k], tuple(v / ln for v in nrm))
                    for c in range(3):
                        want = m["Ke"][c] + m["Kd"][c] / math.pi * T[c]
                        worst = max(worst, abs(want - col[3 * t + k][c]) / max(abs(col[3 * t + k][c]), 1e-3 * scale))
            good = worst <= 1e-4 and bad_tri == 0 and len(pos) == 3 * r.triangles
            ok &= good
            print("%s radz.py receivers' light + lookup vs `radiosity render --bake` on %s (kind %d, sky %g %g %g): "
                  "%d corners, max relative difference %.2e%s" % ("ok  " if good else "FAIL", os.path.basename(path),
                  r.recv_kind, *sky, len(pos), worst, "" if not bad_tri else ", %d triangles without a face" % bad_tri))
    return ok


def check_prt(binary, path):
    """PRTT (RADZ.md): the file precompute --method prt wrote is valid to both readers and their
    receivers' mean irradiance under a sky of 1 agrees (radz.py in double precision, the C++ one in
    float: 1e-5 relative); copies that break one PRTT rule, checksums recomputed, are refused by
    both (C++: `radiosity inspect`, which reads PRTT as render --method prt does)."""
    good = open(path, "rb").read()
    p = subprocess.run([binary, "inspect", path], capture_output=True, text=True)
    m = re.search(r"mean irradiance ([0-9.]+)", p.stdout)
    try:
        _, prt = radz.read_prt(path)
        py_mean = sum(v[1] for v in radz.prt_irradiance_sky(prt, (1.0, 1.0, 1.0))) / prt["receivers"]
    except radz.RadzError as e:
        print("FAIL prt: radz.py refuses the written file: %s" % e)
        return False
    if p.returncode != 0 or not m or not abs(float(m.group(1)) - py_mean) <= 1e-5 * max(py_mean, 1e-6):
        print("FAIL prt: C++ %s against radz.py %.6f (inspect rc %d %s)" % (m.group(1) if m else "?", py_mean, p.returncode, p.stderr.strip()))
        return False
    print("ok   prt: order %d, %d receivers, mean irradiance under sky 1: C++ %s, radz.py %.6f" % (prt["order"], prt["receivers"], m.group(1), py_mean))
    nr, K = prt["receivers"], prt["order"] ** 2

    def poke(fmt, at, v):
        return lambda b: struct.pack_into(fmt, b, at, v)

    cases = [
        ("PRTT order 5", poke("<I", 0, 5), "has SH order 5"),
        ("PRTT 257 bounces", poke("<I", 4, 257), "has 257 bounces"),
        ("PRTT 0 rays", poke("<I", 12, 0), "has 0 rays"),
        ("PRTT one receiver more than RECV", poke("<I", 8, nr + 1), "RECV has"),
        ("PRTT 4 bytes short", lambda b: b[:-4], "bytes, but order"),
        ("PRTT a NaN", poke("<I", 24 + 4 * (nr * K + 5), 0x7FC00000), "non-finite"),
        ("PRTT a negative band-0 shadowed transfer", poke("<f", 24, -0.5), "band-0 shadowed transfer"),
        ("PRTT less interreflected than shadowed", poke("<f", 24 + 4 * nr * K, -1.0), "less interreflected"),
    ]
    ok = True
    tmp = tempfile.mkdtemp()
    try:
        for what, fn, needle in cases:
            f = os.path.join(tmp, "prt.radz")
            with open(f, "wb") as fh:
                fh.write(edited(good, "PRTT", fn))
            c_ref, c_msg = refused_by_cpp(binary, f)
            try:
                radz.read_prt(f)
                p_ref, p_msg = False, "accepted"
            except radz.RadzError as e:
                p_msg = str(e)
                p_ref = "\n" not in p_msg and p_msg.startswith(f + ": ") and needle in p_msg
            good_case = c_ref and p_ref and needle in c_msg
            ok &= good_case
            print("%s %-44s C++ %-8s radz.py %-8s | %s  [C++: %s]" % ("ok  " if good_case else "FAIL", what, "refuses" if c_ref else "accepts",
                  "refuses" if p_ref else "accepts", p_msg, c_msg.replace("radiosity: error: ", "")))
    finally:
        shutil.rmtree(tmp)
    return ok


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[0] == "--scene-hash":
        ok = check_scene_hash(a[1], a[2], a[3:])
    elif a[0] == "--damage":
        ok = check_damage(a[1], a[2])
    elif a[0] == "--damage-transfer":
        ok = check_damage_transfer(a[1], a[2], kind_only=len(a) > 3 and a[3] == "kind-only")
    elif a[0] == "--damage-rules":
        ok = check_damage_rules(a[1], a[2])
    elif a[0] == "--damage-values":
        ok = check_damage_values(a[1], a[2])
    elif a[0] == "--scene-hash-cases":
        ok = check_scene_hash_cases(a[1], a[2])
    elif a[0] == "--prt":
        ok = check_prt(a[1], a[2])
    elif a[0] == "--outl":
        ok = check_outl_wide()
    elif a[0] == "--bake":
        ok = check_bake(a[1], a[2], a[3])
    else:
        ok = check_multiply(a[0], a[1], a[2])
        if len(a) > 3:
            ok &= check_lookup(a[0], a[1], a[3], a[2])
            ok &= check_receiver_light(a[1], a[2])
    sys.exit(0 if ok else 1)

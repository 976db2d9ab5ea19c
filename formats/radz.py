#!/usr/bin/env python3
"""Reference reader for the .radz container, version 2, written from formats/RADZ.md alone.

The second implementation of the format (the first is formats/radz.cpp). It validates a file the way
RADZ.md's "Validation a reader performs" lists, decodes the BC1 texture with the palette rules given
there, rebuilds S per channel and computes y = S x. Standard library only; numpy, when importable,
makes decoding and the product vectorised (set RADZ_NO_NUMPY=1 to force the plain path).

  radz.py validate FILE.radz               exit 0 and a summary if the file is valid, else one error line
  radz.py multiply FILE.radz X.f32 Y.f32   y = S x (n x 3 little-endian f32, patch order)
  radz.py scene-hash FILE...               RADZ.md's scene hash over FILEs in the order given

As a module: `read(path) -> Radz` (raises RadzError), `Radz.matrix()`, `Radz.multiply(x)`.
"""
import math
import os
import struct
import sys
import zlib

try:
    if os.environ.get("RADZ_NO_NUMPY"):
        raise ImportError
    import numpy as np
except ImportError:
    np = None

MAGIC = b"RADZ\r\n\x1a\n"
VERSION = 2
TAGS = ("HEAD", "FPRT", "PTCH", "EMIT", "SKYV", "GRID", "PERM", "OUTL", "SCAL", "BC1B")
FNV_BASIS, FNV_PRIME = 0xCBF29CE484222325, 0x100000001B3


class RadzError(Exception):
    """One clear line: the file and what is wrong with it."""


def fnv1a64(data, h=FNV_BASIS):
    for b in data:
        h = ((h ^ b) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def scene_hash(files):
    """RADZ.md's scene hash: each file's size (u64 LE) and bytes, in the order given."""
    h = FNV_BASIS
    for f in files:
        with open(f, "rb") as fh:
            data = fh.read()
        h = fnv1a64(struct.pack("<Q", len(data)), h)
        h = fnv1a64(data, h)
    return h


class Section:
    def __init__(self, path, tag, data):
        self.path, self.tag, self.data, self.at = path, tag, data, 0

    def fail(self, what):
        raise RadzError("%s: section %s %s" % (self.path, self.tag, what))

    def take(self, fmt):
        size = struct.calcsize(fmt)
        if self.at + size > len(self.data):
            self.fail("is truncated")
        v = struct.unpack_from(fmt, self.data, self.at)
        self.at += size
        return v

    def u32(self):
        return self.take("<I")[0]

    def u64(self):
        return self.take("<Q")[0]

    def floats(self, count):
        v = self.take("<%df" % count)
        if not all(math.isfinite(x) for x in v):
            self.fail("has a non-finite number")
        return v

    def end(self):
        if self.at != len(self.data):
            self.fail("has %d unexpected trailing bytes" % (len(self.data) - self.at))


class Radz:
    """The decoded contents of a valid file (see read)."""

    def decode_table(self):
        """value_c(q) for q = 0 .. 255 per channel (RADZ.md, Decoding S)."""
        return [[0.0] + [self.max[c] * math.exp(q * self.shift[c] / 255.0 - self.shift[c]) for q in range(1, 256)]
                for c in range(3)]

    def texture_codes(self):
        """The P x P x 3 decoded 8-bit codes, texture order, as codes[c][row][col]."""
        P, nb = self.padded, self.padded // 4
        codes = [[[0] * P for _ in range(P)] for _ in range(3)]
        for by in range(nb):
            for bx in range(nb):
                c0, c1, idx = struct.unpack_from("<HHI", self.blocks, 8 * (by * nb + bx))
                pal = palette(c0, c1)
                for y in range(4):
                    for x in range(4):
                        k = (idx >> (2 * (4 * y + x))) & 3
                        for c in range(3):
                            codes[c][4 * by + y][4 * bx + x] = pal[k][c]
        return codes

    def matrix(self):
        """S per channel in patch order: S[c][i][j] (lists, or a 3 x n x n numpy array)."""
        n, perm = self.n, self.perm
        lut = self.decode_table()
        if np is not None:
            codes = texture_codes_numpy(self.blocks, self.padded)[:, :n, :n]  # [c][a][b]
            S = np.zeros((3, n, n))
            inv = np.empty(n, dtype=np.int64)
            inv[np.array(perm)] = np.arange(n)
            for c in range(3):
                val = np.array(lut[c])[codes[c]]  # texture order
                row = np.array([r[c] for r in self.row_scale])[:, None]
                col = np.array([self.column_scale[perm[b]][c] for b in range(n)])[None, :]
                T = row * col * val  # texel_c at texture (a, b)
                S[c] = T[np.ix_(inv, inv)]  # patch order: S[i][j] = T[inv[i]][inv[j]]
            for i in range(n):
                for q in range(self.outlier_begin[i], self.outlier_begin[i + 1]):
                    S[:, i, self.outlier_col[q]] += self.outlier_value[q]
            return S
        codes = self.texture_codes()
        inv = [0] * n
        for a, i in enumerate(perm):
            inv[i] = a
        S = []
        for c in range(3):
            Sc = []
            for i in range(n):
                a = inv[i]
                r = self.row_scale[a][c]
                Sc.append([r * self.column_scale[j][c] * lut[c][codes[c][a][inv[j]]] for j in range(n)])
            S.append(Sc)
        for i in range(n):
            for q in range(self.outlier_begin[i], self.outlier_begin[i + 1]):
                for c in range(3):
                    S[c][i][self.outlier_col[q]] += self.outlier_value[q][c]
        return S

    def multiply(self, x):
        """y = S x per channel; x and y are lists of n (r, g, b) in patch order."""
        S = self.matrix()
        if np is not None:
            X = np.array(x, dtype=np.float64)
            return [tuple(row) for row in np.einsum("cij,jc->ic", S, X)]
        return [tuple(sum(S[c][i][j] * x[j][c] for j in range(self.n)) for c in range(3)) for i in range(self.n)]


def expand(c):
    """RGB565 to 8-bit endpoints by bit replication (red bits 15..11, green 10..5, blue 4..0)."""
    r, g, b = c >> 11, (c >> 5) & 63, c & 31
    return (r << 3 | r >> 2, g << 2 | g >> 4, b << 3 | b >> 2)


def palette(c0, c1):
    e0, e1 = expand(c0), expand(c1)
    if c0 > c1:  # 4 colours; Python's >> on negative ints is the arithmetic shift RADZ.md names
        return (e0, e1, tuple(e0[c] + ((85 * (e1[c] - e0[c])) >> 8) for c in range(3)),
                tuple(e0[c] + ((170 * (e1[c] - e0[c])) >> 8) for c in range(3)))
    return (e0, e1, tuple((e0[c] + e1[c]) // 2 for c in range(3)), (0, 0, 0))


def texture_codes_numpy(blocks, P):
    nb = P // 4
    raw = np.frombuffer(blocks, dtype="<u4").reshape(nb, nb, 2)
    c0 = (raw[..., 0] & 0xFFFF).astype(np.int64)
    c1 = (raw[..., 0] >> 16).astype(np.int64)
    idx = raw[..., 1].astype(np.int64)

    def ex(c):
        r, g, b = c >> 11, (c >> 5) & 63, c & 31
        return np.stack([r << 3 | r >> 2, g << 2 | g >> 4, b << 3 | b >> 2])  # [3, nb, nb]

    e0, e1 = ex(c0), ex(c1)
    four = c0 > c1
    p2 = np.where(four, e0 + ((85 * (e1 - e0)) >> 8), (e0 + e1) // 2)
    p3 = np.where(four, e0 + ((170 * (e1 - e0)) >> 8), 0)
    pal = np.stack([e0, e1, p2, p3])  # [4, 3, nb, nb]
    codes = np.zeros((3, P, P), dtype=np.int64)
    for y in range(4):
        for x in range(4):
            k = (idx >> (2 * (4 * y + x))) & 3  # [nb, nb]
            sel = np.take_along_axis(pal, k[None, None], axis=0)[0]  # [3, nb, nb]
            codes[:, y::4, x::4] = sel
    return codes


def read(path):
    """Reads and validates a .radz file (RADZ.md, Validation); raises RadzError with one line."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise RadzError("%s: cannot open file (%s)" % (path, e.strerror))

    def fail(what):
        raise RadzError("%s: %s" % (path, what))

    # 1. Header and table.
    if len(data) < 32:
        fail("not a .radz file (too short for a header)")
    if data[:8] != MAGIC:
        fail("not a .radz file (wrong magic)")
    version, count, file_size, table_crc, reserved = struct.unpack_from("<IIQII", data, 8)
    if version == 1:
        fail(".radz version 1; this reader reads version 2 only")
    if version != VERSION:
        fail("unsupported .radz version %d" % version)
    if file_size > len(data):
        fail("file is %d bytes but its header says %d (truncated)" % (len(data), file_size))
    if file_size < len(data):
        fail("file is %d bytes but its header says %d (trailing bytes after the end)" % (len(data), file_size))
    if reserved != 0:
        fail("header's reserved field is %d, must be 0" % reserved)
    if not 1 <= count <= 64 or 32 + 24 * count > len(data):
        fail("section table is damaged")
    if zlib.crc32(data[32:32 + 24 * count]) != table_crc:
        fail("section table checksum mismatch")
    # 2. Table entries.
    entries, end_prev = {}, 32 + 24 * count
    for k in range(count):
        tag, crc, offset, size = struct.unpack_from("<4sIQQ", data, 32 + 24 * k)
        tag = tag.decode("latin-1")
        if offset < end_prev or offset > len(data) or size > len(data) - offset:
            fail("section %s lies outside the file or overlaps another" % tag)
        end_prev = offset + size
        if tag in entries:
            fail("section %s appears twice" % tag)
        entries[tag] = (crc, offset, size)
    for tag in TAGS:
        if tag not in entries:
            fail("section %s is missing" % tag)

    def section(tag):
        crc, offset, size = entries[tag]
        b = data[offset:offset + size]
        if zlib.crc32(b) != crc:
            fail("section %s checksum mismatch (file is corrupt)" % tag)
        return Section(path, tag, b)

    r = Radz()
    # 3. HEAD.
    h = section("HEAD")
    n, P, r.bounces, channels = h.take("<IIII")
    r.max, r.shift = h.floats(3), h.floats(3)
    rule, r.outliers_per_row, r.encoder, r.order, width, m, K = h.take("<IIIIIII")
    h.end()
    if not 1 <= n <= 1 << 20:
        h.fail("has an impossible patch count %d" % n)
    if P != (n + 3) & ~3:
        h.fail("padded size does not match the patch count")
    if channels != 3:
        h.fail("must have 3 channels")
    if not all(v > 0 for v in r.max) or not all(0 < v <= 100 for v in r.shift):
        h.fail("has a non-positive scale")
    if rule != 2:
        h.fail("names outlier rule %d (version 2 has rule 2 only)" % rule)
    if r.encoder > 2 or r.order > 2:
        h.fail("names an unknown encoder or order")
    if width != (2 if n <= 65536 else 4):
        h.fail("outlier column width does not fit the patch count")
    if not 1 <= m <= 4096:
        h.fail("has an impossible sample count")
    if r.outliers_per_row > n or K > n * r.outliers_per_row:
        h.fail("outlier count exceeds its rule")
    r.n, r.padded, r.samples, r.outliers = n, P, m, K
    # 4. Sizes from HEAD's counts, before reading any array.
    sizes = {"PTCH": n * 56 + n * m * 24, "EMIT": n * 12, "SKYV": n * 4, "PERM": n * 4,
             "OUTL": ((n + 1) * 4 + K * width + 3) // 4 * 4 + K * 12, "SCAL": n * 24, "BC1B": (P // 4) ** 2 * 8}
    for tag, want in sizes.items():
        if entries[tag][2] != want:
            fail("section %s is %d bytes, but HEAD's counts (n %d, m %d, K %d) need %d" % (tag, entries[tag][2], n, m, K, want))
    # 5. The sections.
    fp = section("FPRT")
    r.scene_hash, r.settings_hash = fp.take("<QQ")
    settings = fp.data[16:]
    (r.patch_budget, r.samples_per_patch, r.rays_per_patch, r.fp_bounces, r.seed) = fp.take("<IIIIQ")
    r.fp_shift = fp.floats(1)[0]
    r.fp_outliers_per_row, r.fp_order, r.fp_encoder, r.flags = fp.take("<IIII")
    r.max_normal_angle = fp.floats(1)[0]
    r.form_factor_seed, r.compress_seed = fp.take("<QQ")
    r.weight_floor = fp.floats(1)[0]
    fp.end()
    if fnv1a64(settings) != r.settings_hash:
        fp.fail("settings hash does not match the settings stored after it")
    g = section("GRID")
    r.origin, r.cell = g.floats(3), g.floats(1)[0]
    r.dims = g.take("<III")
    g.end()
    if not all(1 <= d <= 65536 for d in r.dims):
        g.fail("has an impossible dimension")
    if not r.cell > 0:
        g.fail("has a non-positive cell size")
    cells = r.dims[0] * r.dims[1] * r.dims[2]
    if cells > 1 << 32:
        g.fail("has more cells than a 32-bit index")
    pt = section("PTCH")
    r.center, r.normal, r.area, r.albedo, r.emission, r.voxel = [], [], [], [], [], []
    for i in range(n):
        c, nr, a, al, em = pt.floats(3), pt.floats(3), pt.floats(1)[0], pt.floats(3), pt.floats(3)
        v = pt.u32()
        if not a > 0 or abs(math.sqrt(sum(x * x for x in nr)) - 1) > 1e-3:
            pt.fail("patch %d has a bad area or normal" % i)
        if v >= cells or (i > 0 and v < r.voxel[-1]):
            pt.fail("patch %d has a bad voxel index" % i)
        if not all(0 <= x <= 1 for x in al) or not all(x >= 0 for x in em):
            pt.fail("patch %d has an albedo outside [0, 1] or negative emission" % i)
        r.center.append(c), r.normal.append(nr), r.area.append(a), r.albedo.append(al), r.emission.append(em), r.voxel.append(v)
    r.sample_points = [(pt.floats(3), pt.floats(3)) for _ in range(n * m)]
    pt.end()
    e = section("EMIT")
    r.emit = [e.floats(3) for _ in range(n)]
    e.end()
    if any(x < 0 for v in r.emit for x in v):
        e.fail("has negative irradiance")
    s = section("SKYV")
    r.sky = list(s.take("<%df" % n))
    s.end()
    if not all(0 <= v <= 1 for v in r.sky):
        s.fail("has a sky visibility outside [0, 1]")
    p = section("PERM")
    r.perm = list(p.take("<%dI" % n))
    p.end()
    seen = [False] * n
    for a, i in enumerate(r.perm):
        if i >= n or seen[i]:
            p.fail("is not a permutation (entry %d)" % a)
        seen[i] = True
    o = section("OUTL")
    r.outlier_begin = list(o.take("<%dI" % (n + 1)))
    if r.outlier_begin[0] != 0 or r.outlier_begin[n] != K:
        o.fail("row index does not match the outlier count")
    for i in range(n):
        if r.outlier_begin[i + 1] < r.outlier_begin[i] or r.outlier_begin[i + 1] - r.outlier_begin[i] > r.outliers_per_row:
            o.fail("row %d has a bad outlier range" % i)
    r.outlier_col = list(o.take("<%d%s" % (K, "H" if width == 2 else "I")))
    o.at = (o.at + 3) // 4 * 4
    r.outlier_value = [o.floats(3) for _ in range(K)]
    o.end()
    for i in range(n):
        for q in range(r.outlier_begin[i], r.outlier_begin[i + 1]):
            if r.outlier_col[q] >= n or (q > r.outlier_begin[i] and r.outlier_col[q] <= r.outlier_col[q - 1]):
                o.fail("row %d has an outlier column out of range or out of order" % i)
    sc = section("SCAL")
    r.row_scale = [sc.floats(3) for _ in range(n)]
    r.column_scale = [sc.floats(3) for _ in range(n)]
    sc.end()
    bc = section("BC1B")
    r.blocks = bc.data
    return r


def read_vector(path, n):
    with open(path, "rb") as f:
        data = f.read()
    if len(data) != 12 * n:
        raise RadzError("%s: must hold exactly %d x 3 floats" % (path, n))
    v = struct.unpack("<%df" % (3 * n), data)
    return [v[3 * i:3 * i + 3] for i in range(n)]


def main(argv):
    try:
        if len(argv) == 2 and argv[0] == "validate":
            r = read(argv[1])
            three = sum(1 for k in range(0, len(r.blocks), 8) if struct.unpack_from("<HH", r.blocks, k)[0] <= struct.unpack_from("<HH", r.blocks, k)[1])
            print("%s: valid .radz version 2: %d patches, bounces %s, %d outliers, %d of %d blocks 3-colour, scene %016x settings %016x"
                  % (argv[1], r.n, r.bounces or "inf", r.outliers, three, len(r.blocks) // 8, r.scene_hash, r.settings_hash))
        elif len(argv) == 4 and argv[0] == "multiply":
            r = read(argv[1])
            y = r.multiply(read_vector(argv[2], r.n))
            with open(argv[3], "wb") as f:
                f.write(struct.pack("<%df" % (3 * r.n), *[v for row in y for v in row]))
        elif len(argv) >= 2 and argv[0] == "scene-hash":
            print("%016x" % scene_hash(argv[1:]))
        else:
            sys.stderr.write(__doc__)
            return 2
    except RadzError as e:
        sys.stderr.write("radz.py: error: %s\n" % e)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

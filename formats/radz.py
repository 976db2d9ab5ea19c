#!/usr/bin/env python3
"""Reference reader for the .radz container, version 4, written from formats/RADZ.md alone.

The second implementation of the format (the first is formats/radz.cpp). It validates a file the way
RADZ.md's "Validation a reader performs" lists, decodes the BC1 texture with the palette rules given
there, rebuilds S per channel and computes y = S x; it reads the transfer (RECV, TMAP, GATH), runs
"The lookup at a point" in IEEE single precision and computes "The receivers' light, per frame".
Standard library only; numpy, when importable, makes decoding and the products vectorised (set
RADZ_NO_NUMPY=1 to force the plain path). Versions 1 and 2 are refused, naming their version.

  radz.py validate FILE.radz               exit 0 and a summary if the file is valid, else one error line
  radz.py prt FILE.radz                    the same for its PRT transfer vectors (section PRTT), with
                                           the receivers' mean irradiance under a sky of radiance 1
  radz.py multiply FILE.radz X.f32 Y.f32   y = S x (n x 3 little-endian f32, patch order)
  radz.py lookup FILE.radz Q.bin W.bin     the transfer lookup: Q 28-byte queries (triangle u32, point
                                           vec3, normal vec3), W 68-byte records (count u32, 8 x
                                           (receiver u32, weight f32), unused ones zero)
  radz.py scene-hash SCENE                 RADZ.md's scene hash of SCENE (.obj, .gltf, .glb) and the files
                                           its loader reads (scene-files SCENE lists them)
  radz.py hash-files FILE...               the scene hash over FILEs in the order given

As a module: `read(path) -> Radz` (raises RadzError), `Radz.matrix()`, `Radz.multiply(x)`,
`Radz.lookup(triangle, point, normal)`, `Radz.receiver_light(y, d, sky)`.
"""
import math
import os
import re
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
VERSION = 4
TAGS = ("HEAD", "FPRT", "PTCH", "EMIT", "SKYV", "GRID", "PERM", "OUTL", "SCAL", "BC1B", "RECV", "TMAP", "GATH")
NO_CUT = 0xFFFFFFFF
MAX_BOUNCES = 1 << 16
MAX_VOXELS = 1 << 24  # GRID's and RECV's voxel limit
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


# The scene hash's files (RADZ.md, "Scene hash"): which files a scene's loader reads, from the scene
# file alone. Names are bytes, used as written (no separator conversion, no case folding).

def _opens(path):
    """A name 'opens' when it is a regular file that can be read (a folder does not)."""
    try:
        return os.path.isfile(path) and os.access(path, os.R_OK)
    except ValueError:  # a NUL byte in the name
        return False


def _text_lines(data):
    """Lines ended by \n, \r\n or a lone \r."""
    return re.split(rb"\r\n|\n|\r", data)


def _split_escaped(s):
    """An mtllib statement's names: split at spaces (not tabs), a backslash takes the next byte as
    is; empty names are dropped, except that the last one is always kept."""
    names, cur, esc = [], b"", False
    for ch in s:
        ch = bytes([ch])
        if esc:
            esc = False
        elif ch == b"\\":
            esc = True
            continue
        elif ch == b" ":
            if cur:
                names.append(cur)
            cur = b""
            continue
        cur += ch
    names.append(cur)
    return names


# Texture options of a map line and how many following tokens (split at spaces and tabs) each takes.
_MAP_OPTIONS = {b"-blendu": 1, b"-blendv": 1, b"-clamp": 1, b"-boost": 1, b"-bm": 1, b"-o": 3, b"-s": 3, b"-t": 3,
                b"-type": 1, b"-texres": 1, b"-imfchan": 1, b"-mm": 2, b"-colorspace": 1}


def _map_name(rest):
    """The image name of a map_Kd / map_d line, given the text after the keyword and its one
    separator: options (with their tokens) are skipped; the name is the rest of the line from the
    first token that is not an option (spaces and all); None if there is none."""
    at = 0
    while at < len(rest):
        while at < len(rest) and rest[at:at + 1] in (b" ", b"\t"):
            at += 1
        if at == len(rest):
            break
        word_end = at
        while word_end < len(rest) and rest[word_end:word_end + 1] not in (b" ", b"\t"):
            word_end += 1
        word = rest[at:word_end]
        if word in _MAP_OPTIONS and word_end < len(rest):  # an option needs a space or tab after it
            at = word_end
            for _ in range(_MAP_OPTIONS[word]):
                while at < len(rest) and rest[at:at + 1] in (b" ", b"\t"):
                    at += 1
                while at < len(rest) and rest[at:at + 1] not in (b" ", b"\t"):
                    at += 1
            continue
        return rest[at:]
    return None


def _mtl_images(data):
    """[(map_Kd name or None, map_d name or None)] per material of one MTL file, in file order."""
    mats, cur, named, any_newmtl = [], [None, None], False, False
    for line in _text_lines(data):
        # Trailing spaces and tabs go first, then the text ends at a NUL byte.
        t = line.rstrip(b" \t").split(b"\0", 1)[0].lstrip(b" \t")
        if not t or t[:1] == b"#":
            continue
        if t[:6] == b"newmtl" and t[6:7] in (b" ", b"\t"):
            if named:
                mats.append(tuple(cur))
            cur, named, any_newmtl = [None, None], True, True
        elif t[:6] == b"map_Kd" and t[6:7] in (b" ", b"\t"):
            name = _map_name(t[7:])
            if name is not None:
                cur[0] = name
        elif t[:5] == b"map_d" and t[5:6] in (b" ", b"\t"):
            name = _map_name(t[6:])
            cur[1] = name if name is not None else t[6:]  # options only: the rest of the line itself
    # The material in progress ends with the file; lines before the first newmtl make one only in a
    # file without newmtl.
    if named or not any_newmtl:
        mats.append(tuple(cur))
    return mats


def _obj_files(path):
    folder = os.path.dirname(os.fsencode(path))
    with open(path, "rb") as f:
        obj = f.read()
    files, loaded, images = [os.fsencode(path)], set(), []
    for line in _text_lines(obj):
        t = line.lstrip(b" \t")
        if not (t[:6] == b"mtllib" and t[6:7] in (b" ", b"\t")):
            continue
        for name in _split_escaped(t[7:]):
            if name in loaded:  # already loaded: skipped, the statement goes on
                continue
            full = os.path.join(folder, name)
            if _opens(full):
                with open(full, "rb") as f:
                    data = f.read()
                files.append(full)
                loaded.add(name)
                images += _mtl_images(data)
                break
    for kd, d in images:
        for name in (kd, d):
            if name:
                full = os.path.join(folder, name)  # the OBJ's folder, not the MTL's
                if _opens(full):
                    files.append(full)
    return files


_DATA_URIS = (b"data:application/octet-stream;base64,", b"data:image/jpeg;base64,", b"data:image/png;base64,",
              b"data:image/bmp;base64,", b"data:image/gif;base64,", b"data:text/plain;base64,",
              b"data:application/gltf-buffer;base64,")


def _uri_decode(uri):
    """RADZ.md's URI decoding: %XY is the byte 0xXY (a character that is not a hex digit counts as
    0), provided two characters follow the %; + is a space; every other byte as is."""
    def nibble(c):
        return int(chr(c), 16) if chr(c) in "0123456789abcdefABCDEF" else 0
    out, i = bytearray(), 0
    while i < len(uri):
        c = uri[i]
        if c == ord("+"):
            out.append(32)
        elif c == ord("%") and len(uri) > i + 2:
            out.append(nibble(uri[i + 1]) << 4 | nibble(uri[i + 2]))
            i += 2
        else:
            out.append(c)
        i += 1
    return bytes(out)


def _gltf_files(path):
    import json
    p = os.fsencode(path)
    with open(path, "rb") as f:
        data = f.read()
    if p.lower().endswith(b".glb"):
        if len(data) < 20:
            raise RadzError("%s: not a GLB file" % path)
        length = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20:20 + length])
    else:
        doc = json.loads(data)
    # The folder: the path up to its last / or \ (none: empty), joined with a / to the decoded URI.
    cut = max(p.rfind(b"/"), p.rfind(b"\\"))
    folder = p[:cut] if cut >= 0 else b""

    def place(uri):
        name = _uri_decode(uri.encode("utf-8"))
        return folder + b"/" + name if folder else name
    files = [p]
    for b in doc.get("buffers", []):
        uri = b.get("uri", "").encode("utf-8")
        if uri and not any(uri.startswith(h) for h in _DATA_URIS):
            files.append(place(b["uri"]))
    for im in doc.get("images", []):
        if "bufferView" in im:
            continue
        uri = im.get("uri", "").encode("utf-8")
        if uri and not any(uri.startswith(h) for h in _DATA_URIS):
            full = place(im["uri"])
            if _opens(full) and os.path.getsize(full) > 0:  # a missing or empty image does not count
                files.append(full)
    return files


def scene_files(path):
    """The files RADZ.md's scene hash covers for the scene at path (.obj, .gltf, .glb), in order."""
    return _gltf_files(path) if path.lower().endswith((".gltf", ".glb")) else _obj_files(path)


_F32 = struct.Struct("<f")


def f32(x):
    """x rounded to IEEE binary32 (round to nearest even), as a Python float.

    One float32 operation a op b (+ - * /) equals f32 of the exact double result a op b when a and b
    are binary32 values (double has more than 2 x 24 + 2 bits), so the lookup below is evaluated in
    doubles with f32 after every operation: IEEE single precision, the same with numpy or without."""
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:  # beyond the largest float32: rounds to infinity
        return math.copysign(math.inf, x)


def dot32(a, b):
    """dot(a, b) in float32: ((a.x b.x + a.y b.y) + a.z b.z), each operation rounded, no fused multiply-add."""
    return f32(f32(f32(a[0] * b[0]) + f32(a[1] * b[1])) + f32(a[2] * b[2]))


def voxel_coords(v, dims):
    """coords(v) of a linear voxel index (RADZ.md, The lookup at a point)."""
    return (v % dims[0], (v // dims[0]) % dims[1], v // (dims[0] * dims[1]))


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

    def array(self, code, count, finite=False):
        """count values of one struct code ("I", "H", "f") as a tuple; floats checked finite if asked."""
        v = self.take("<%d%s" % (count, code))
        if finite and not all(math.isfinite(x) for x in v):
            self.fail("has a non-finite number")
        return v

    def records(self, fmt, count):
        """count records of struct format fmt (no byte order prefix), as a list of tuples."""
        size = struct.calcsize("<" + fmt)
        if self.at + size * count > len(self.data):
            self.fail("is truncated")
        v = list(struct.iter_unpack("<" + fmt, self.data[self.at:self.at + size * count])) if count else []
        self.at += size * count
        return v

    def align4(self):
        """Skips the padding to a multiple of 4 bytes from the section start, which must be zero."""
        end = (self.at + 3) // 4 * 4
        if end > len(self.data):
            self.fail("is truncated")
        if any(self.data[self.at:end]):
            self.fail("has a non-zero padding byte")
        self.at = end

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

    # The transfer (RADZ.md, "The transfer: from patches to the full-resolution scene").

    def own_receiver(self, t, p):
        """Step 1 of the lookup: (own receiver, c) for point p (float32 values) on triangle t, or None."""
        lo, hi = self.tmap_begin[t], self.tmap_begin[t + 1]
        if lo == hi:
            return None
        dims, cell, org = self.recv_dims, self.recv_cell, self.recv_origin
        # floor, clamp, then to integer (clamping first is the same for integer bounds, and keeps
        # an infinity of a huge quotient out of floor).
        c = tuple(math.floor(min(max(f32(f32(p[a] - org[a]) / cell), 0.0), dims[a] - 1.0)) for a in range(3))
        v = c[0] + dims[0] * (c[1] + dims[1] * c[2])
        ents = self.tmap_entries
        same = [e for e in range(lo, hi) if ents[e][0] == v]
        if not same:
            best, best_d = None, None
            for e in range(lo, hi):
                x, y, z = voxel_coords(ents[e][0], dims)
                d = abs(x - c[0]) + abs(y - c[1]) + abs(z - c[2])
                if best_d is None or d < best_d:
                    best, best_d = e, d
            return ents[best][1], c
        if ents[same[0]][2] == NO_CUT:
            return ents[same[0]][1], c
        best, best_score = None, -1
        for e in same:
            score = 0
            cut = ents[e][2]
            if cut != NO_CUT:  # an entry without a cut has no planes to match: score 0
                first, count, sides = self.tmap_cuts[cut]
                for k in range(count):
                    pl = self.tmap_planes[first + k]
                    side = 1 if dot32(pl, p) >= pl[3] else 0
                    score += side == (sides >> k) & 1
            if score > best_score:
                best, best_score = e, score
        return ents[best][1], c

    def lookup(self, t, p, nrm):
        """RADZ.md "The lookup at a point": [(receiver, weight)] for point p on triangle t with unit
        geometric normal nrm, in IEEE single precision; [] if t has no entry. Corners in order k."""
        if not 0 <= t < self.triangles:
            raise RadzError("triangle %d is not one of the file's %d triangles" % (t, self.triangles))
        p, nrm = tuple(f32(x) for x in p), tuple(f32(x) for x in nrm)
        found = self.own_receiver(t, p)
        if found is None:
            return []
        own, _ = found
        dims, cell, org = self.recv_dims, self.recv_cell, self.recv_origin
        u = [f32(f32(f32(p[a] - org[a]) / cell) - 0.5) for a in range(3)]
        # b = floor(u) clamped to [-1, dims] (then to integer), f = u - b clamped to [0, 1].
        b = [math.floor(min(max(u[a], -1.0), float(dims[a]))) for a in range(3)]
        f = [min(max(f32(u[a] - b[a]), 0.0), 1.0) for a in range(3)]
        corners, weights = [], []
        for k in range(8):
            o = (k & 1, (k >> 1) & 1, (k >> 2) & 1)
            corners.append((b[0] + o[0], b[1] + o[1], b[2] + o[2]))
            w = [f[a] if o[a] else f32(1.0 - f[a]) for a in range(3)]
            weights.append(f32(f32(w[0] * w[1]) * w[2]))
        taken, score = [None] * 8, [None] * 8
        own_xyz = voxel_coords(self.recv_voxel[own], dims)
        own_k = corners.index(own_xyz) if own_xyz in corners else None
        if own_k is not None:
            taken[own_k] = own
        for q in range(self.nb_begin[own], self.nb_begin[own + 1]):
            j = self.neighbours[q]
            xyz = voxel_coords(self.recv_voxel[j], dims)
            if xyz not in corners:
                continue
            k = corners.index(xyz)
            if k == own_k:
                continue
            nj = self.recv_normal[j]
            d = dot32(nj, nrm)
            if not d >= self.cos_max:
                continue
            cj = self.recv_center[j]
            if not abs(dot32((f32(p[0] - cj[0]), f32(p[1] - cj[1]), f32(p[2] - cj[2])), nj)) <= cell:
                continue
            if taken[k] is None or d > score[k]:
                taken[k], score[k] = j, d
        kept = [(taken[k], weights[k]) for k in range(8) if taken[k] is not None and weights[k] > 0]
        total = 0.0
        for _, w in kept:
            total = f32(total + w)
        if not total > 0:
            return [(own, 1.0)]
        return [(rc, f32(w / total)) for rc, w in kept]

    def receiver_light(self, y, d=None, sky=(0.0, 0.0, 0.0)):
        """RADZ.md "The receivers' light, per frame": E_r per receiver (R x (r, g, b), double precision).

        y: the patches' indirect irradiance S x (n x 3, patch order); d: the lights' direct
        irradiance on each receiver (R x 3, the mean over its M sample points; kind 1 only, zero if
        None); sky: the uniform sky radiance L_sky per channel."""
        R = self.receivers
        sk = [math.pi * sky[c] for c in range(3)]
        if d is None:
            d = [(0.0, 0.0, 0.0)] * R
        if np is not None:
            Y = np.asarray(y, dtype=np.float64).reshape(self.n, 3)
            em = np.asarray(self.recv_emitter, dtype=np.float64).reshape(R, 3)
            base = em + np.asarray(self.recv_sky, dtype=np.float64)[:, None] * np.asarray(sk)[None, :]
            if self.recv_kind == 0:
                return [tuple(v) for v in base + Y]
            D = np.asarray(d, dtype=np.float64).reshape(R, 3)
            x = D + base
            H = x + Y[np.asarray(self.recv_patch, dtype=np.int64)]
            rows = np.repeat(np.arange(R), np.diff(np.asarray(self.gather_begin, dtype=np.int64)))
            cols = np.asarray(self.gather_receiver, dtype=np.int64)
            wgt = np.asarray(self.gather_count, dtype=np.float64) / self.gather_rays
            alb = np.asarray(self.recv_albedo, dtype=np.float64).reshape(R, 3)
            for _ in range(self.gather_bounces):
                contrib = wgt[:, None] * (alb * H)[cols]
                G = np.zeros((R, 3))
                np.add.at(G, rows, contrib)
                H = x + G
            return [tuple(v) for v in H - D]
        if self.recv_kind == 0:
            return [tuple(self.recv_emitter[r][c] + sk[c] * self.recv_sky[r] + y[r][c] for c in range(3)) for r in range(R)]
        x = [tuple(d[s][c] + self.recv_emitter[s][c] + sk[c] * self.recv_sky[s] for c in range(3)) for s in range(R)]
        H = [tuple(x[s][c] + y[self.recv_patch[s]][c] for c in range(3)) for s in range(R)]
        for _ in range(self.gather_bounces):
            AH = [tuple(self.recv_albedo[s][c] * H[s][c] for c in range(3)) for s in range(R)]
            new = []
            for r in range(R):
                g = [0.0, 0.0, 0.0]
                for q in range(self.gather_begin[r], self.gather_begin[r + 1]):
                    s, w = self.gather_receiver[q], self.gather_count[q]
                    for c in range(3):
                        g[c] += w * AH[s][c]
                new.append(tuple(x[r][c] + g[c] / self.gather_rays for c in range(3)))
            H = new
        return [tuple(H[r][c] - d[r][c] for c in range(3)) for r in range(R)]

    def transfer_value(self, E, t, p, nrm):
        """sum w_k E_receiver(k) at a point: the lookup applied to receivers' light E (R x 3)."""
        out = [0.0, 0.0, 0.0]
        for rc, w in self.lookup(t, p, nrm):
            for c in range(3):
                out[c] += w * E[rc][c]
        return tuple(out)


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
    if version in (1, 2, 3):
        fail(".radz version %d; this reader reads version 4 only (run `radiosity precompute` again)" % version)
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
            fail("section %s lies outside the file or overlaps the header, the table or another section" % tag)
        # Each section at the first multiple of 8 at or after the end of the one before, zeros between.
        aligned = (end_prev + 7) // 8 * 8
        if offset != aligned:
            fail("section %s starts at %d, not at %d (the first multiple of 8 after the one before it)" % (tag, offset, aligned))
        if any(data[end_prev:offset]):
            fail("non-zero padding byte before section %s" % tag)
        end_prev = offset + size
        if tag in entries:
            fail("section %s appears twice" % tag)
        entries[tag] = (crc, offset, size)
    if end_prev != len(data):
        fail("file has %d bytes after its last section" % (len(data) - end_prev))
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
        h.fail("names outlier rule %d (version 4 has rule 2 only)" % rule)
    if r.encoder > 2 or r.order > 2:
        h.fail("names an unknown encoder or order")
    if width != (2 if n <= 65536 else 4):
        h.fail("outlier column width does not fit the patch count")
    if not 1 <= m <= 4096:
        h.fail("has an impossible sample count")
    if r.outliers_per_row > n or K > n * r.outliers_per_row:
        h.fail("outlier count exceeds its rule")
    if r.bounces > MAX_BOUNCES:
        h.fail("has %d bounces, more than %d" % (r.bounces, MAX_BOUNCES))
    if r.bounces == 1 and K != 0:
        h.fail("has bounces 1 (S = 0) but %d outliers" % K)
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
    r.fp_transfer_kind, r.fp_gather_subdivision = fp.take("<II")
    r.fp_gather_cells_per_diagonal = fp.floats(1)[0]
    (r.fp_gather_samples, r.fp_gather_rays, r.fp_gather_emitter_rays, r.fp_gather_bounces) = fp.take("<IIII")
    fp.end()
    if fnv1a64(settings) != r.settings_hash:
        fp.fail("settings hash does not match the settings stored after it")
    if (r.fp_bounces, r.fp_outliers_per_row, r.fp_order, r.fp_encoder) != (r.bounces, r.outliers_per_row, r.order, r.encoder):
        fp.fail("disagrees with HEAD on bounces, outliers per row, order or encoder")
    g = section("GRID")
    r.origin, r.cell = g.floats(3), g.floats(1)[0]
    r.dims = g.take("<III")
    g.end()
    if not all(1 <= d <= 65536 for d in r.dims):
        g.fail("has an impossible dimension")
    if not r.cell > 0:
        g.fail("has a non-positive cell size")
    cells = r.dims[0] * r.dims[1] * r.dims[2]
    if cells > MAX_VOXELS:
        g.fail("has %d voxels, more than %d" % (cells, MAX_VOXELS))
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
    for q, (_, nr) in enumerate(r.sample_points):
        if abs(math.sqrt(nr[0] * nr[0] + nr[1] * nr[1] + nr[2] * nr[2]) - 1) > 1e-3:
            pt.fail("sample point %d of patch %d has a normal that is not unit" % (q % m, q // m))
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
    r.outlier_begin, r.outlier_col, r.outlier_value = decode_outl(section("OUTL"), n, K, width, r.outliers_per_row)
    sc = section("SCAL")
    r.row_scale = [sc.floats(3) for _ in range(n)]
    r.column_scale = [sc.floats(3) for _ in range(n)]
    sc.end()
    if any(x < 0 for v in r.row_scale + r.column_scale for x in v):
        sc.fail("has a negative factor")
    bc = section("BC1B")
    r.blocks = bc.data
    # 6. The transfer.
    def unpacked(tag, R):
        s = section(tag)
        return Section(path, tag, unpack_section(path, tag, s.data, R))
    read_transfer(r, unpacked, n)
    # Across sections (Validation, step 6): FPRT's transfer is the one stored, and the patches as
    # receivers are the patches, bit for bit.
    if r.fp_transfer_kind != r.recv_kind:
        fail("section FPRT names transfer kind %d, RECV holds kind %d" % (r.fp_transfer_kind, r.recv_kind))
    if r.recv_kind == 0:
        if (r.fp_gather_subdivision or r.fp_gather_cells_per_diagonal or r.fp_gather_samples or r.fp_gather_rays or r.fp_gather_emitter_rays
                or r.fp_gather_bounces):
            fail("section FPRT has gather settings for a transfer through the patches")
        same = (list(map(tuple, r.recv_center)) == list(map(tuple, r.center)) and list(map(tuple, r.recv_normal)) == list(map(tuple, r.normal))
                and list(map(tuple, r.recv_albedo)) == list(map(tuple, r.albedo)) and r.recv_voxel == r.voxel
                and list(map(tuple, r.recv_emitter)) == list(map(tuple, r.emit)) and r.recv_sky == r.sky
                and tuple(r.recv_origin) == tuple(r.origin) and r.recv_cell == r.cell and tuple(r.recv_dims) == tuple(r.dims))
        if not same:
            fail("section RECV of kind 0 differs from the patches (PTCH, EMIT, SKYV, GRID)")
    # 7. A section of another tag: not read, but its checksum must hold. Its bytes are kept for
    # the readers of optional sections (read_prt: PRTT).
    r.extra = {}
    for tag in entries:
        if tag not in TAGS:
            r.extra[tag] = section(tag).data
    return r


PRT_MAX_ORDER, PRT_MAX_BOUNCES = 4, 256
PI_Y0 = math.pi * 0.28209479177387814  # pi y_0: band 0 of an unoccluded receiver's shadowed transfer


def read_prt(path):
    """Reads a .radz with PRT's transfer vectors (RADZ.md, PRTT and Validation step 8).

    Returns (Radz, prt), prt a dict: order, bounces, receivers, rays, seed, direct (R x K floats,
    receiver-major) and total (R x 3 x K). Raises RadzError with one line."""
    r = read(path)
    b = r.extra.get("PRTT")
    if b is None:
        raise RadzError("%s: has no PRT transfer vectors (section PRTT): write it with `radiosity precompute SCENE FILE.radz --method prt`" % path)
    s = Section(path, "PRTT", b)
    order, bounces, nr, rays = s.take("<IIII")
    seed = s.u64()
    if not 1 <= order <= PRT_MAX_ORDER:
        s.fail("has SH order %d (1 .. %d)" % (order, PRT_MAX_ORDER))
    if bounces > PRT_MAX_BOUNCES:
        s.fail("has %d bounces (at most %d)" % (bounces, PRT_MAX_BOUNCES))
    if rays == 0:
        s.fail("has 0 rays per receiver")
    if r.recv_kind != 1:
        s.fail("needs a final gather's receivers (RECV kind 1), the file has kind 0")
    if nr != r.receivers:
        s.fail("holds %d receivers' transfer vectors, RECV has %d" % (nr, r.receivers))
    K = order * order
    want = 24 + 16 * nr * K
    if len(b) != want:
        s.fail("is %d bytes, but order %d and %d receivers need %d" % (len(b), order, nr, want))
    direct = s.array("f", nr * K, finite=True)
    total = s.array("f", 3 * nr * K, finite=True)
    s.end()
    most = PI_Y0 * (1.0 + 1e-4)
    for i in range(nr):
        t0 = direct[i * K]
        if not 0.0 <= t0 <= most:
            s.fail("receiver %d has a band-0 shadowed transfer outside [0, pi y_0]" % i)
        for c in range(3):
            if not total[(i * 3 + c) * K] >= t0 - 1e-4 * most:
                s.fail("receiver %d has less interreflected than shadowed band-0 transfer" % i)
    return r, {"order": order, "bounces": bounces, "receivers": nr, "rays": rays, "seed": seed, "direct": direct, "total": total}


def prt_irradiance_sky(prt, sky):
    """Each receiver's irradiance under a uniform sky of radiance `sky` (r, g, b) through the
    interreflected transfer: band 0 only, L_c0 = 2 sqrt(pi) sky_c (RADZ.md, PRTT)."""
    K = prt["order"] ** 2
    t = prt["total"]
    return [tuple(max(0.0, t[(i * 3 + c) * K] * 2.0 * math.sqrt(math.pi) * sky[c]) for c in range(3)) for i in range(prt["receivers"])]


def encode_outl(begin, cols, values, width):
    """OUTL's bytes (RADZ.md): (n + 1) u32 row index, K columns of `width` bytes, zero padding to 4,
    K x vec3 values."""
    out = bytearray(struct.pack("<%dI" % len(begin), *begin))
    out += struct.pack("<%d%s" % (len(cols), "H" if width == 2 else "I"), *cols)
    out += bytes((-len(out)) % 4)
    out += struct.pack("<%df" % (3 * len(values)), *[x for v in values for x in v])
    return bytes(out)


def decode_outl(o, n, K, width, per_row):
    """OUTL from a Section o (its size already checked against HEAD): (begin, cols, values), validated."""
    begin = list(o.take("<%dI" % (n + 1)))
    if begin[0] != 0 or begin[n] != K:
        o.fail("row index does not match the outlier count")
    for i in range(n):
        if begin[i + 1] < begin[i] or begin[i + 1] - begin[i] > per_row:
            o.fail("row %d has a bad outlier range" % i)
    cols = list(o.take("<%d%s" % (K, "H" if width == 2 else "I")))
    o.align4()
    flat = o.array("f", 3 * K, finite=True)
    values = [flat[3 * q:3 * q + 3] for q in range(K)]
    o.end()
    for i in range(n):
        for q in range(begin[i], begin[i + 1]):
            if cols[q] >= n or (q > begin[i] and cols[q] <= cols[q - 1]):
                o.fail("row %d has an outlier column out of range or out of order" % i)
    return begin, cols, values


# Packed sections (RADZ.md): RECV, TMAP and GATH are stored as their plain header, the plain size
# (u64), then one zlib stream of the body with each array's fields as byte planes, sorted fields as
# zigzag-coded differences.
PLAIN_HEADER = {"RECV": 52, "TMAP": 20, "GATH": 8}
MAX_DEFLATE_RATIO = 1032


def packed_arrays(tag, header, R):
    """The arrays of a plain section's body: (count, fields, width, delta bits), from its header."""
    u = lambda at: struct.unpack_from("<I", header, at)[0]
    if tag == "RECV":
        a = [(u(4), 15, 4, 1 << 9)]
        if u(0) == 1:
            a.append((u(4) * u(8), 6, 4, 0))
        return a
    if tag == "TMAP":
        T, E, C, P, N = (u(k) for k in range(0, 20, 4))
        return [(T + 1, 1, 4, 1), (E, 3, 4, 7), (C, 3, 4, 1), (P, 4, 4, 0), (R + 1, 1, 4, 1), (N, 1, 4, 1)]
    nnz, width = u(0), u(4)
    if width not in (2, 4):
        return []
    return [(R + 1, 1, 4, 1), (nnz, 1, width, 1), (nnz, 1, 2, 0)]


def _field_values(b, w):
    """The little-endian w-byte values of bytes b, as a list of ints."""
    if np is not None:
        return np.frombuffer(bytes(b), dtype="<u%d" % w).astype(np.int64)
    return list(struct.unpack("<%d%s" % (len(b) // w, "H" if w == 2 else "I"), bytes(b)))


def _values_bytes(v, w):
    if np is not None:
        return np.asarray(v, dtype=np.int64).astype("<u%d" % w).tobytes()
    return struct.pack("<%d%s" % (len(v), "H" if w == 2 else "I"), *v)


def _zigzag(v, w, pack):
    """pack: values -> zigzag-coded differences (w-byte two's complement); else back."""
    mask, sign = (1 << 8 * w) - 1, 1 << (8 * w - 1)
    if np is not None:
        v = np.asarray(v, dtype=np.int64)
        if pack:
            d = np.diff(v, prepend=0) & mask
            return ((d << 1) ^ np.where(d & sign, mask, 0)) & mask
        d = (v >> 1) ^ np.where(v & 1, mask, 0)
        return np.cumsum(d) & mask if len(d) else d
    out, prev = [], 0
    for x in v:
        if pack:
            d = (x - prev) & mask
            prev = x
            out.append(((d << 1) ^ (mask if d & sign else 0)) & mask)
        else:
            prev = (prev + ((x >> 1) ^ (mask if x & 1 else 0))) & mask
            out.append(prev)
    return out


def transform_body(body, arrays, pack):
    """Plain body -> packed body (pack) or back; an array that does not fit what is left, and every
    one after it, stays as it is, as do the bytes after the last array."""
    src, out, at = bytes(body), bytearray(body), 0
    for count, fields, w, delta in arrays:
        size = count * fields * w
        if size > len(src) - at:
            break
        block = src[at:at + size]
        packed = bytearray(size)
        for f in range(fields):
            base = f * count * w
            if pack:
                vb = bytearray(count * w)  # field f's values, w bytes each
                for k in range(w):
                    vb[k::w] = block[f * w + k::fields * w]
                if delta >> f & 1:
                    vb = _values_bytes(_zigzag(_field_values(vb, w), w, True), w)
                for k in range(w):
                    packed[base + k * count:base + (k + 1) * count] = vb[k::w]
            else:
                vb = bytearray(count * w)
                for k in range(w):
                    vb[k::w] = block[base + k * count:base + (k + 1) * count]
                if delta >> f & 1:
                    vb = _values_bytes(_zigzag(_field_values(vb, w), w, False), w)
                for k in range(w):
                    packed[f * w + k::fields * w] = vb[k::w]
        out[at:at + size] = packed
        at += size
    return bytes(out)


def pack_section(tag, plain, R):
    """A plain section as stored (the writer's side; tests build damaged copies with it)."""
    h = PLAIN_HEADER[tag]
    body = transform_body(plain[h:], packed_arrays(tag, plain[:h], R), True)
    return bytes(plain[:h]) + struct.pack("<Q", len(plain)) + zlib.compress(body, 6)


def unpack_section(path, tag, stored, R):
    """The plain section from its stored bytes; RadzError naming the section if they are not packed
    as RADZ.md says."""
    h = PLAIN_HEADER[tag]

    def fail(what):
        raise RadzError("%s: section %s %s" % (path, tag, what))
    if len(stored) < h + 8:
        fail("is %d bytes, shorter than its %d-byte header and plain size" % (len(stored), h))
    size = struct.unpack_from("<Q", stored, h)[0]
    if size < h:
        fail("states a plain size of %d bytes, less than its header" % size)
    stream = len(stored) - h - 8
    if size - h > MAX_DEFLATE_RATIO * stream + 1024:  # deflate gives at most 1,032 bytes a stream byte
        fail("states a plain size of %d bytes, more than its %d-byte zlib stream can hold" % (size, stream))
    z = zlib.decompressobj()
    try:
        body = z.decompress(stored[h + 8:], size - h + 1)  # one byte more shows a stream too long
    except zlib.error as e:
        fail("(packed) has a damaged zlib stream (%s)" % e)
    if len(body) > size - h:
        fail("(packed) inflates to more than the %d bytes it states" % (size - h))
    if not z.eof:
        fail("(packed) has a zlib stream that ends early")
    if z.unused_data or z.unconsumed_tail:
        fail("(packed) has %d bytes after its zlib stream" % (len(z.unused_data) + len(z.unconsumed_tail)))
    if len(body) != size - h:
        fail("(packed) inflates to %d bytes, not the %d it states" % (len(body), size - h))
    return bytes(stored[:h]) + transform_body(body, packed_arrays(tag, stored[:h], R), False)


def read_transfer(r, section, n):
    """RECV, TMAP and GATH (RADZ.md, Validation step 6); fills r's receiver, lookup and gather fields."""
    # RECV: header first, its size from it, then the arrays.
    rv = section("RECV", 0)
    if len(rv.data) < 52:
        rv.fail("is %d bytes, shorter than its 52-byte header" % len(rv.data))
    kind, R, M, rays, bounces = rv.take("<IIIII")
    r.cos_max = rv.floats(1)[0]
    r.recv_origin, r.recv_cell = rv.floats(3), rv.floats(1)[0]
    r.recv_dims = rv.take("<III")
    if kind not in (0, 1):
        rv.fail("names an unknown transfer kind %d" % kind)
    if not 1 <= R <= 1 << 24:
        rv.fail("has an impossible receiver count %d" % R)
    if kind == 0 and (R != n or M != 0 or rays != 0 or bounces != 0):
        rv.fail("is of kind 0 (the patches) but has %d receivers (n %d), %d samples, %d rays, %d bounces (must be n, 0, 0, 0)"
                % (R, n, M, rays, bounces))
    if kind == 1 and not (1 <= M <= 4096 and 1 <= rays <= 65535 and 1 <= bounces <= 16):
        rv.fail("is of kind 1 (a final gather) but has %d samples, %d rays, %d bounces (must be 1..4096, 1..65535, 1..16)"
                % (M, rays, bounces))
    if not -1 <= r.cos_max <= 1:
        rv.fail("has a cosine limit %g outside [-1, 1]" % r.cos_max)
    if not r.recv_cell > 0:
        rv.fail("has a non-positive cell size")
    if not all(1 <= d <= 65536 for d in r.recv_dims):
        rv.fail("has an impossible grid dimension")
    cells = r.recv_dims[0] * r.recv_dims[1] * r.recv_dims[2]
    if cells > MAX_VOXELS:
        rv.fail("has %d voxels, more than %d" % (cells, MAX_VOXELS))
    want = 52 + 60 * R + (24 * R * M if kind == 1 else 0)
    if len(rv.data) != want:
        rv.fail("is %d bytes unpacked, but its header (kind %d, R %d, M %d) needs %d" % (len(rv.data), kind, R, M, want))
    r.recv_kind, r.receivers, r.recv_samples_per, r.gather_rays, r.gather_bounces = kind, R, M, rays, bounces
    r.recv_cells = cells
    r.recv_center, r.recv_normal, r.recv_albedo, r.recv_voxel = [], [], [], []
    r.recv_patch, r.recv_emitter, r.recv_sky = [], [], []
    prev = 0
    for i, rec in enumerate(rv.records("9f2I4f", R)):
        if not math.isfinite(sum(rec[:9]) + sum(rec[11:])):
            rv.fail("receiver %d has a non-finite number" % i)
        c, nr, al, v, pa, em, sk = rec[0:3], rec[3:6], rec[6:9], rec[9], rec[10], rec[11:14], rec[14]
        if abs(math.sqrt(sum(x * x for x in nr)) - 1) > 1e-3:
            rv.fail("receiver %d has a normal that is not unit" % i)
        if not all(0 <= x <= 1 for x in al):
            rv.fail("receiver %d has an albedo outside [0, 1]" % i)
        if v >= cells or v < prev:
            rv.fail("receiver %d has a bad voxel index %d (grid of %d, must be non-decreasing)" % (i, v, cells))
        if pa >= n or (kind == 0 and pa != i):
            rv.fail("receiver %d names patch %d (%s)" % (i, pa, "must be its own index" if kind == 0 else "n %d" % n))
        if not all(x >= 0 for x in em):
            rv.fail("receiver %d has a negative emitter irradiance" % i)
        if not 0 <= sk <= 1:
            rv.fail("receiver %d has a sky share outside [0, 1]" % i)
        prev = v
        r.recv_center.append(c), r.recv_normal.append(nr), r.recv_albedo.append(al), r.recv_voxel.append(v)
        r.recv_patch.append(pa), r.recv_emitter.append(em), r.recv_sky.append(sk)
    r.recv_sample_points = []
    if kind == 1:
        pts = rv.records("6f", R * M)
        for q, rec in enumerate(pts):
            # A sum of float32 values cannot overflow a double: it is finite iff every term is.
            if not math.isfinite(sum(rec)):
                rv.fail("sample point %d of receiver %d has a non-finite number" % (q % M, q // M))
            if abs(math.sqrt(rec[3] * rec[3] + rec[4] * rec[4] + rec[5] * rec[5]) - 1) > 1e-3:
                rv.fail("sample point %d of receiver %d has a normal that is not unit" % (q % M, q // M))
        r.recv_sample_points = [(rec[0:3], rec[3:6]) for rec in pts]
    rv.end()

    # TMAP: five counts, its size from them, then the arrays.
    tm = section("TMAP", R)
    if len(tm.data) < 20:
        tm.fail("is %d bytes, shorter than its 20-byte header" % len(tm.data))
    T, E, C, P, N = tm.take("<IIIII")
    want = 20 + 4 * (T + 1) + 12 * E + 12 * C + 16 * P + 4 * (R + 1) + 4 * N
    if len(tm.data) != want:
        tm.fail("is %d bytes unpacked, but its counts (T %d, E %d, C %d, P %d, N %d) and R %d need %d"
                % (len(tm.data), T, E, C, P, N, R, want))
    r.triangles, r.tmap_begin = T, tm.array("I", T + 1)
    b = r.tmap_begin
    if b[0] != 0 or b[T] != E:
        tm.fail("triangle index does not match the entry count (begin[0] %d, begin[T] %d, E %d)" % (b[0], b[T], E))
    for t in range(T):
        if b[t + 1] < b[t]:
            tm.fail("triangle %d has a bad entry range" % t)
    r.tmap_entries = tm.records("3I", E)
    for t in range(T):
        prev = 0
        for e in range(b[t], b[t + 1]):
            v, rc, cut = r.tmap_entries[e]
            if v >= cells or rc >= R or (cut != NO_CUT and cut >= C):
                tm.fail("entry %d (triangle %d) has a voxel, receiver or cut out of range (%d, %d, %d)" % (e, t, v, rc, cut))
            if v < prev:
                tm.fail("entries of triangle %d are not sorted by voxel" % t)
            prev = v
    r.tmap_cuts = tm.records("3I", C)
    for k, (first, count, sides) in enumerate(r.tmap_cuts):
        if count > 32 or first + count > P or (count < 32 and sides >> count):
            tm.fail("cut record %d has planes %d + %d of %d or side bits 0x%x beyond its count" % (k, first, count, P, sides))
    r.tmap_planes = []
    for k, pl in enumerate(tm.records("4f", P)):
        if not all(math.isfinite(x) for x in pl):
            tm.fail("cut plane %d has a non-finite number" % k)
        if abs(math.sqrt(pl[0] * pl[0] + pl[1] * pl[1] + pl[2] * pl[2]) - 1) > 1e-3:
            tm.fail("cut plane %d has a normal that is not unit" % k)
        r.tmap_planes.append(pl)
    r.nb_begin = tm.array("I", R + 1)
    nb = r.nb_begin
    if nb[0] != 0 or nb[R] != N:
        tm.fail("neighbour index does not match the neighbour count (begin[0] %d, begin[R] %d, N %d)" % (nb[0], nb[R], N))
    for i in range(R):
        if nb[i + 1] < nb[i]:
            tm.fail("receiver %d has a bad neighbour range" % i)
    r.neighbours = tm.array("I", N)
    for i in range(R):
        prev = -1
        for q in range(nb[i], nb[i + 1]):
            j = r.neighbours[q]
            if j >= R or j == i or j <= prev:
                tm.fail("receiver %d has a neighbour %d out of range, itself or out of order" % (i, j))
            prev = j
    tm.end()

    # GATH: kind 0 empty; kind 1 the rows of counts.
    ga = section("GATH", R)
    if len(ga.data) < 8:
        ga.fail("is %d bytes, shorter than its 8-byte header" % len(ga.data))
    nnz, width = ga.take("<II")
    r.gather_entries, r.gather_width = nnz, width
    r.gather_begin, r.gather_receiver, r.gather_count = (), (), ()
    if kind == 0:
        if nnz != 0 or width != 0:
            ga.fail("of a kind-0 file must have nnz = width = 0, not %d, %d" % (nnz, width))
        ga.end()
        return
    if width != (2 if R <= 65536 else 4):
        ga.fail("receiver width %d does not fit the receiver count %d" % (width, R))
    want = (8 + 4 * (R + 1) + (width + 2) * nnz + 3) // 4 * 4
    if len(ga.data) != want:
        ga.fail("is %d bytes unpacked, but nnz %d, width %d and R %d need %d" % (len(ga.data), nnz, width, R, want))
    gb = r.gather_begin = ga.array("I", R + 1)
    if gb[0] != 0 or gb[R] != nnz:
        ga.fail("row index does not match the entry count (begin[0] %d, begin[R] %d, nnz %d)" % (gb[0], gb[R], nnz))
    for i in range(R):
        if gb[i + 1] < gb[i]:
            ga.fail("row %d has a bad range" % i)
    r.gather_receiver = ga.array("H" if width == 2 else "I", nnz)
    r.gather_count = ga.array("H", nnz)
    ga.align4()
    ga.end()
    for i in range(R):
        prev, total = -1, 0
        for q in range(gb[i], gb[i + 1]):
            s, c = r.gather_receiver[q], r.gather_count[q]
            if s >= R or s <= prev:
                ga.fail("row %d has a receiver %d out of range or out of order" % (i, s))
            if c < 1:
                ga.fail("row %d has a count of 0 (receiver %d)" % (i, s))
            prev, total = s, total + c
        if total > rays * (1.0 - r.recv_sky[i]) + 0.5:
            ga.fail("row %d's counts (%d) exceed its %d rays less its sky share %g" % (i, total, rays, r.recv_sky[i]))


def round_half_away(x):
    """round(x) as C's round(): to the nearest integer, halves away from zero."""
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def read_vector(path, n):
    with open(path, "rb") as f:
        data = f.read()
    if len(data) != 12 * n:
        raise RadzError("%s: must hold exactly %d x 3 floats" % (path, n))
    v = struct.unpack("<%df" % (3 * n), data)
    if not all(math.isfinite(x) for x in v):
        raise RadzError("%s: has a non-finite number" % path)
    return [v[3 * i:3 * i + 3] for i in range(n)]


def read_queries(path):
    """RADZ.md's lookup queries: 28-byte records (triangle u32, point vec3, normal vec3)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise RadzError("%s: cannot open file (%s)" % (path, e.strerror))
    if len(data) % 28:
        raise RadzError("%s: is %d bytes, not a whole number of 28-byte queries" % (path, len(data)))
    queries = []
    for k, q in enumerate(struct.iter_unpack("<I6f", data)):
        if not all(math.isfinite(x) for x in q[1:]):
            raise RadzError("%s: query %d has a non-finite number" % (path, k))
        if not dot32(q[4:7], q[4:7]) > 0:  # its length in float32, as RADZ.md's lookup computes
            raise RadzError("%s: query %d has a zero normal" % (path, k))
        queries.append((q[0], q[1:4], q[4:7]))
    return queries


def lookup_records(r, queries, path="queries"):
    """The W records of `lookup`: 68 bytes per query (count u32, 8 x (receiver u32, weight f32))."""
    out = bytearray()
    for k, (t, p, nrm) in enumerate(queries):
        if t >= r.triangles:
            raise RadzError("%s: query %d names triangle %d, but the file has %d triangles" % (path, k, t, r.triangles))
        w = r.lookup(t, p, nrm)
        flat = []
        for rc, wt in w + [(0, 0.0)] * (8 - len(w)):
            flat += [rc, wt]
        out += struct.pack("<I" + "If" * 8, len(w), *flat)
    return bytes(out)


def main(argv):
    try:
        if len(argv) == 2 and argv[0] == "validate":
            r = read(argv[1])
            three = sum(1 for k in range(0, len(r.blocks), 8) if struct.unpack_from("<HH", r.blocks, k)[0] <= struct.unpack_from("<HH", r.blocks, k)[1])
            print("%s: valid .radz version 4: %d patches, bounces %s, %d outliers, %d of %d blocks 3-colour, scene %016x settings %016x"
                  % (argv[1], r.n, r.bounces or "inf", r.outliers, three, len(r.blocks) // 8, r.scene_hash, r.settings_hash))
            print("%s: transfer %s: %d receivers (cell %g), %d triangles, %d lookup entries, %d cuts, %d planes, %d neighbours%s"
                  % (argv[1], "patches" if r.recv_kind == 0 else "gather", r.receivers, r.recv_cell, r.triangles,
                     len(r.tmap_entries), len(r.tmap_cuts), len(r.tmap_planes), len(r.neighbours),
                     "" if r.recv_kind == 0 else "; %d samples and %d rays each, %d gather bounces over %d row entries"
                     % (r.recv_samples_per, r.gather_rays, r.gather_bounces, r.gather_entries)))
        elif len(argv) == 2 and argv[0] == "prt":
            r, prt = read_prt(argv[1])
            e = prt_irradiance_sky(prt, (1.0, 1.0, 1.0))
            print("%s: PRT order %d (%d coefficients), %d bounces, %d receivers, %d rays each; under a sky of radiance 1 the receivers' "
                  "mean irradiance %.6f" % (argv[1], prt["order"], prt["order"] ** 2, prt["bounces"], prt["receivers"], prt["rays"],
                                             sum(v[1] for v in e) / max(1, len(e))))
        elif len(argv) == 4 and argv[0] == "lookup":
            r = read(argv[1])
            out = lookup_records(r, read_queries(argv[2]), argv[2])
            with open(argv[3], "wb") as f:
                f.write(out)
        elif len(argv) == 4 and argv[0] == "multiply":
            r = read(argv[1])
            y = r.multiply(read_vector(argv[2], r.n))
            with open(argv[3], "wb") as f:
                f.write(struct.pack("<%df" % (3 * r.n), *[v for row in y for v in row]))
        elif len(argv) == 2 and argv[0] == "scene-hash":
            print("%016x" % scene_hash(scene_files(argv[1])))
        elif len(argv) == 2 and argv[0] == "scene-files":
            for f in scene_files(argv[1]):
                print(os.fsdecode(f))
        elif len(argv) >= 2 and argv[0] == "hash-files":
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

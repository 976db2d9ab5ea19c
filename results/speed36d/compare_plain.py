#!/usr/bin/env python3
"""compare_plain.py OLD_V3.radz NEW_V4.radz: every section of the version-4 file, the packed ones
unpacked with formats/radz.py, against the version-3 file's bytes; then each packed section packed
again by radz.py against the C++ writer's bytes, and the sizes against the compressed S."""
import os, struct, sys
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "formats"))
import radz  # noqa: E402


def sections(path):
    d = open(path, "rb").read()
    out = {}
    for k in range(struct.unpack_from("<I", d, 12)[0]):
        tag, crc, off, size = struct.unpack_from("<4sIQQ", d, 32 + 24 * k)
        out[tag.decode()] = d[off:off + size]
    return out


old, new = sections(sys.argv[1]), sections(sys.argv[2])
R = struct.unpack_from("<I", new["RECV"], 4)[0]
for tag, b in new.items():
    plain = radz.unpack_section(sys.argv[2], tag, b, R) if tag in radz.PLAIN_HEADER else b
    again = "" if tag not in radz.PLAIN_HEADER else ", packed again by radz.py: %s" % (
        "the same bytes" if radz.pack_section(tag, plain, R) == b else "OTHER BYTES")
    print("%s %10d bytes stored, %10d plain: %s the version-3 section%s" % (
        tag, len(b), len(plain), "equals" if plain == old[tag] else "DIFFERS FROM", again))
t_old = sum(len(old[t]) for t in radz.PLAIN_HEADER)
t_new = sum(len(new[t]) for t in radz.PLAIN_HEADER)
s = sum(len(new[t]) for t in ("OUTL", "SCAL", "BC1B"))
print("transfer (RECV + TMAP + GATH): %.3f MB -> %.3f MB (%.2fx smaller); compressed S (OUTL + SCAL + BC1B) %.3f MB"
      % (t_old / 1e6, t_new / 1e6, t_old / t_new, s / 1e6))

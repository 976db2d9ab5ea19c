#!/usr/bin/env python3
"""Writes an OBJ with every face of another split into k x k triangles (the same surfaces, k^2 times
the triangles), keeping mtllib, g and usemtl lines. For `bench`-style checks that the pipeline's cost
follows the patches, not the tessellation:

    scripts/tessellate.py samples/CornellBox-Original-fixed.obj 100 /tmp/cornell-360k.obj

Faces are fanned into triangles first (as the loader does); standard library only."""
import os
import sys


def main():
    if len(sys.argv) != 4:
        sys.exit("usage: tessellate.py IN.obj K OUT.obj")
    src, k, dst = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    if k < 1:
        sys.exit("K must be at least 1")
    vertices, out = [], []
    for line in open(src):
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            vertices.append(tuple(float(x) for x in words[1:4]))
        elif words[0] == "f":
            ids = [int(w.split("/")[0]) for w in words[1:]]
            ids = [i - 1 if i > 0 else len(vertices) + i for i in ids]
            for j in range(1, len(ids) - 1):
                a, b, c = (vertices[ids[0]], vertices[ids[j]], vertices[ids[j + 1]])

                def at(s, t):
                    return tuple(a[d] + (b[d] - a[d]) * s / k + (c[d] - a[d]) * t / k for d in range(3))

                for s in range(k):
                    for t in range(k - s):
                        out.append(("f", (at(s, t), at(s + 1, t), at(s, t + 1))))
                        if s + t + 1 < k:
                            out.append(("f", (at(s + 1, t), at(s + 1, t + 1), at(s, t + 1))))
        elif words[0] in ("mtllib", "g", "usemtl", "o"):
            out.append((words[0], line.strip()))
    with open(dst, "w") as f:
        n = 0
        for kind, value in out:
            if kind != "f":
                if kind == "mtllib":
                    mtl = os.path.join(os.path.dirname(src), value.split(None, 1)[1])
                    f.write("mtllib " + os.path.relpath(mtl, os.path.dirname(dst) or ".") + "\n")
                else:
                    f.write(value + "\n")
                continue
            for p in value:
                f.write("v %.7g %.7g %.7g\n" % p)
            f.write("f %d %d %d\n" % (n + 1, n + 2, n + 3))
            n += 3


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""spheres.py DIR: writes DIR/spheres.obj + .mtl: a white sphere (radius 1, Kd 0.7, 48 x 24 quads
as triangles) touched at its side by an emissive one (radius 0.3, Ke 5), on a white floor."""
import math, os, sys


def sphere(c, r, nu, nv, off):
    vs, fs = [], []
    for i in range(nv + 1):
        th = math.pi * i / nv
        for j in range(nu):
            ph = 2 * math.pi * j / nu
            vs.append((c[0] + r * math.sin(th) * math.cos(ph), c[1] + r * math.cos(th), c[2] + r * math.sin(th) * math.sin(ph)))
    for i in range(nv):
        for j in range(nu):
            a, b, c2, d = i * nu + j, i * nu + (j + 1) % nu, (i + 1) * nu + j, (i + 1) * nu + (j + 1) % nu
            if i > 0:
                fs.append((a + off, b + off, d + off))  # outward (counter-clockwise seen from outside)
            if i < nv - 1:
                fs.append((a + off, d + off, c2 + off))
    return vs, fs


d = sys.argv[1]
v1, f1 = sphere((0, 1, 0), 1.0, 48, 24, 0)
v2, f2 = sphere((1.3, 1, 0), 0.3, 32, 16, len(v1))
n = len(v1) + len(v2)
with open(os.path.join(d, "spheres.obj"), "w") as o:
    o.write("mtllib spheres.mtl\n")
    for v in v1 + v2 + [(-4, 0, -4), (4, 0, -4), (4, 0, 4), (-4, 0, 4)]:
        o.write("v %f %f %f\n" % v)
    o.write("usemtl white\n")
    for f in f1:
        o.write("f %d %d %d\n" % tuple(x + 1 for x in f))
    o.write("usemtl lamp\n")
    for f in f2:
        o.write("f %d %d %d\n" % tuple(x + 1 for x in f))
    o.write("usemtl white\nf %d %d %d %d\n" % (n + 1, n + 4, n + 3, n + 2))
open(os.path.join(d, "spheres.mtl"), "w").write("newmtl white\nKd 0.7 0.7 0.7\nnewmtl lamp\nKd 0 0 0\nKe 5 5 5\n")

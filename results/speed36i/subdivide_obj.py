#!/usr/bin/python3
"""Writes box360k.obj: samples/CornellBox-Original-fixed.obj with every triangle split into 100 x 100
similar triangles (the midpoint lattice of formats/scene.cpp's subdivide), 360,000 in all, for
profile-360k.txt. Run from the repository root; copy CornellBox-Original.mtl beside the output."""
import sys
src, out, k = 'samples/CornellBox-Original-fixed.obj', sys.argv[1] if len(sys.argv) > 1 else 'box360k.obj', 100
V, vout, res, nv = [], [], [], 0
for l in open(src).read().splitlines():
    if l.startswith('v '):
        V.append(tuple(map(float, l.split()[1:4])))
        continue
    if l.startswith('vn') or l.startswith('vt'):
        continue
    if not l.startswith('f '):
        res.append(l)
        continue
    idx = [int(t.split('/')[0]) for t in l.split()[1:]]
    idx = [i - 1 if i > 0 else len(V) + i for i in idx]  # relative indices count the vertices read so far
    for j in range(1, len(idx) - 1):
        A, B, C = V[idx[0]], V[idx[j]], V[idx[j + 1]]
        grid = {}
        for a in range(k + 1):
            for b in range(k + 1 - a):
                vout.append('v %.7f %.7f %.7f' % tuple(A[d] + (B[d] - A[d]) * a / k + (C[d] - A[d]) * b / k for d in range(3)))
                nv += 1
                grid[(a, b)] = nv
        for a in range(k):
            for b in range(k - a):
                res.append('f %d %d %d' % (grid[(a, b)], grid[(a + 1, b)], grid[(a, b + 1)]))
                if a + b + 1 < k:
                    res.append('f %d %d %d' % (grid[(a + 1, b)], grid[(a + 1, b + 1)], grid[(a, b + 1)]))
open(out, 'w').write('\n'.join(vout + res) + '\n')

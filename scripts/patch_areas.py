#!/usr/bin/env python3
"""How the patch area is distributed: reads the OBJ that `radiosity patches SCENE OUT.obj` writes
(one square of the patch's area per patch) and prints, for fractions of a cell face, how many
patches lie below it and what share of the total area they hold. Standard library only.

    build/radiosity patches SCENE /tmp/p.obj --patches 16000   # prints the cell size
    scripts/patch_areas.py /tmp/p.obj CELL"""
import math
import sys


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: patch_areas.py PATCHES.obj CELL")
    corners = [list(map(float, line.split()[1:4])) for line in open(sys.argv[1]) if line.startswith("v ")]
    face = float(sys.argv[2]) ** 2
    areas = []
    for i in range(0, len(corners) - 3, 4):
        a, b, d = corners[i], corners[i + 1], corners[i + 3]
        areas.append(math.dist(a, b) * math.dist(a, d))
    total = sum(areas)
    print(f"{len(areas)} patches, total area {total:.6g}")
    for f in (0.001, 0.01, 1 / 32, 0.05, 0.1, 0.25):
        small = [x for x in areas if x < f * face]
        print(f"below {f:.4g} of a cell face: {len(small)} patches ({100 * len(small) / len(areas):.1f}%), "
              f"{100 * sum(small) / total:.2f}% of the area")


if __name__ == "__main__":
    main()

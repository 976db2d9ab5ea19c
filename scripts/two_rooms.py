#!/usr/bin/env python3
"""Writes the two-room test scene of issue 21 as OBJ + MTL: two rooms of 2 x 2 x 2 m side by side,
sharing a wall 2 cm thick at x = 0. Each room's floor, ceiling and side walls are its own faces that
meet the shared wall (room A's floor ends at x = -0.01, room B's starts at x = +0.01, in one plane).
Room A (x < 0) has a light under its ceiling; room B (x > 0) has none. With --door, the shared wall
has an opening of 0.4 x 1.6 m (z in [0.8, 1.2], y below 1.6), its jambs and lintel, and a floor strip
under it. Every face points into the rooms (one-sided surfaces).

Usage: python3 scripts/two_rooms.py OUT.obj [--door]
"""
import os
import sys

T = 0.01  # half the wall's thickness
DOOR = (0.8, 1.2, 1.6)  # z from, z to, height


def main():
    if len(sys.argv) not in (2, 3) or (len(sys.argv) == 3 and sys.argv[2] != "--door"):
        sys.exit(__doc__)
    out, door = sys.argv[1], len(sys.argv) == 3
    verts, faces = [], []

    def quad(a, b, c, d, material):
        """Corners counter-clockwise seen from the side the face points to."""
        base = len(verts) + 1
        verts.extend([a, b, c, d])
        faces.append((material, [base, base + 1, base + 2, base + 3]))

    def room(x0, x1, inner):
        """Floor, ceiling, the outer wall and the two side walls of the room between x0 and x1;
        `inner` is the x of the shared wall's face on this room's side."""
        quad((x0, 0, 0), (x0, 0, 2), (x1, 0, 2), (x1, 0, 0), "white")  # floor, up
        quad((x0, 2, 0), (x1, 2, 0), (x1, 2, 2), (x0, 2, 2), "white")  # ceiling, down
        quad((x0, 0, 0), (x1, 0, 0), (x1, 2, 0), (x0, 2, 0), "white")  # z = 0 wall, +z
        quad((x0, 0, 2), (x0, 2, 2), (x1, 2, 2), (x1, 0, 2), "white")  # z = 2 wall, -z
        outer = x0 if inner == x1 else x1
        if outer < 0:
            quad((outer, 0, 0), (outer, 2, 0), (outer, 2, 2), (outer, 0, 2), "white")  # faces +x
        else:
            quad((outer, 0, 0), (outer, 0, 2), (outer, 2, 2), (outer, 2, 0), "white")  # faces -x

    room(-2.0 - T, -T, -T)
    room(T, 2.0 + T, T)

    def wall_face(x, facing, z0, z1, y0, y1):
        if facing < 0:  # faces -x (into room A)
            quad((x, y0, z0), (x, y0, z1), (x, y1, z1), (x, y1, z0), "white")
        else:
            quad((x, y0, z0), (x, y1, z0), (x, y1, z1), (x, y0, z1), "white")

    for x, facing in ((-T, -1), (T, 1)):
        if door:
            dz0, dz1, dh = DOOR
            wall_face(x, facing, 0, dz0, 0, 2)
            wall_face(x, facing, dz1, 2, 0, 2)
            wall_face(x, facing, dz0, dz1, dh, 2)
        else:
            wall_face(x, facing, 0, 2, 0, 2)
    if door:
        dz0, dz1, dh = DOOR
        quad((-T, 0, dz0), (T, 0, dz0), (T, dh, dz0), (-T, dh, dz0), "white")  # jamb at z0, faces +z
        quad((-T, 0, dz1), (-T, dh, dz1), (T, dh, dz1), (T, 0, dz1), "white")  # jamb at z1, faces -z
        quad((-T, dh, dz0), (T, dh, dz0), (T, dh, dz1), (-T, dh, dz1), "white")  # lintel, faces down
        quad((-T, 0, dz0), (-T, 0, dz1), (T, 0, dz1), (T, 0, dz0), "white")  # floor strip, up
    # Room A's light: 0.5 x 0.5 m, 1 cm under the ceiling, facing down.
    quad((-1.25, 1.99, 0.75), (-0.75, 1.99, 0.75), (-0.75, 1.99, 1.25), (-1.25, 1.99, 1.25), "light")

    mtl = os.path.splitext(out)[0] + ".mtl"
    with open(mtl, "w") as f:
        f.write("# two rooms (scripts/two_rooms.py)\nnewmtl white\nKd 0.75 0.75 0.75\n"
                "newmtl light\nKd 0.78 0.78 0.78\nKe 17 12 4\n")
    with open(out, "w") as f:
        f.write("# two rooms sharing a 2 cm wall%s (scripts/two_rooms.py)\n" % (" with a door" if door else ""))
        f.write("mtllib %s\n" % os.path.basename(mtl))
        for v in verts:
            f.write("v %g %g %g\n" % v)
        current = None
        for material, idx in faces:
            if material != current:
                f.write("usemtl %s\n" % material)
                current = material
            f.write("f %s\n" % " ".join(str(i) for i in idx))


if __name__ == "__main__":
    main()

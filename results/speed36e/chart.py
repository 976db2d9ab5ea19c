#!/usr/bin/env python3
"""chart.py OUT.svg TITLE=ONESHOT.txt ...: total time against full-resolution error for N frames of
one view (N = 1, 5, 20), from `radiosity bench oneshot` outputs. The path tracer at each count it ran
(N frames: N times its time), and the radiosity method (precompute + first frame + (N - 1) relit
frames), on log axes, one panel a file. Standard library only."""
import math
import re
import sys


def parse(path):
    t = open(path).read()
    pre = float(re.search(r"^precompute ([\d.]+) s", t, re.M).group(1))
    m = re.search(r"first ([\d.]+) s, median of \d+ ([\d.]+) s; error blocks ([\d.]+)%, full ([\d.]+)%", t)
    first, relit, full = float(m.group(1)), float(m.group(2)), float(m.group(4))
    pt = [(int(c), float(s), float(f)) for c, s, f in re.findall(r"path tracer +(\d+) spp: +([\d.]+) s; error blocks [\d.]+%, full ([\d.]+)%", t)]
    return pre, first, relit, full, pt


W, H, L, R, T, B = 420, 300, 60, 20, 40, 45
X0, X1, Y0, Y1 = math.log10(0.05), math.log10(200), math.log10(1), math.log10(60)
panels = [a.split("=", 1) for a in sys.argv[2:]]
out = ['<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" font-family="sans-serif" font-size="11">' % (W * len(panels), H)]
colors = {1: "#1f77b4", 5: "#ff7f0e", 20: "#2ca02c"}
for k, (title, path) in enumerate(panels):
    pre, first, relit, full, pt = parse(path)
    ox = k * W
    px = lambda s: ox + L + (math.log10(s) - X0) / (X1 - X0) * (W - L - R)
    py = lambda e: T + (Y1 - math.log10(e)) / (Y1 - Y0) * (H - T - B)
    out.append('<rect x="%d" y="%d" width="%d" height="%d" fill="none" stroke="#888"/>' % (ox + L, T, W - L - R, H - T - B))
    for s in (0.1, 1, 10, 100):
        out.append('<text x="%.1f" y="%d" text-anchor="middle">%g s</text>' % (px(s), H - B + 14, s))
    for e in (1, 2, 5, 10, 20, 50):
        out.append('<text x="%d" y="%.1f" text-anchor="end">%g%%</text>' % (ox + L - 4, py(e) + 4, e))
    out.append('<text x="%d" y="%d" font-weight="bold">%s</text>' % (ox + L, T - 22, title))
    out.append('<text x="%d" y="%d" text-anchor="middle">total time for N frames (log)</text>' % (ox + L + (W - L - R) // 2, H - 8))
    out.append('<text x="%d" y="%d">full-resolution error against the reference (log)</text>' % (ox + L, T - 8))
    for n, c in colors.items():
        pts = " ".join("%.1f,%.1f" % (px(n * s), py(f)) for _, s, f in pt)
        out.append('<polyline points="%s" fill="none" stroke="%s" stroke-dasharray="4,3"/>' % (pts, c))
        for spp, s, f in pt:
            out.append('<circle cx="%.1f" cy="%.1f" r="2.5" fill="%s"/>' % (px(n * s), py(f), c))
        rt = pre + first + (n - 1) * relit
        x, y = px(rt), py(full)
        out.append('<rect x="%.1f" y="%.1f" width="8" height="8" fill="%s" stroke="black"/>' % (x - 4, y - 4, c))
        ly = T + 14 + 14 * list(colors).index(n)  # legend, top right
        out.append('<rect x="%d" y="%d" width="8" height="8" fill="%s" stroke="black"/>' % (ox + W - R - 150, ly - 8, c))
        out.append('<text x="%d" y="%d" font-size="10">N = %d: radiosity %.1f s</text>' % (ox + W - R - 138, ly, n, rt))
    out.append('<text x="%d" y="%d" font-size="10">dashed: path tracer, %s spp, N x its time; squares: radiosity</text>'
               % (ox + L + 4, H - B - 6, "/".join(str(c) for c, _, _ in pt)))
out.append("</svg>")
open(sys.argv[1], "w").write("\n".join(out))

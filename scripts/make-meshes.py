#!/usr/bin/env python3
"""Writes the meshes the shipped scenes use (scenes/meshes/), made by this project:

  bunny.obj    a closed bunny-like body: a subdivided icosahedron displaced radially (body ellipsoid,
               head, two ears, tail, a flat base); 1 m tall, base at z = 0, centred on x = y = 0.
  terrain.obj  a closed heightfield block over [0, 1] x [0, 1]: a basin between two ridges with a
               slope down to it, sides down to z = 0 and a bottom.

Standard library only; the output is deterministic, so running it again reproduces the shipped files.
Usage: scripts/make-meshes.py [OUT_DIR]   (default scenes/meshes)
"""
import math
import os
import sys


def normalise(v):
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v)


def icosphere(levels):
    t = (1 + math.sqrt(5)) / 2
    verts = [normalise(v) for v in [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
                                    (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
             (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(levels):
        mid = {}

        def midpoint(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                mid[key] = len(verts)
                verts.append(normalise(tuple((verts[a][k] + verts[b][k]) / 2 for k in range(3))))
            return mid[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return verts, faces


def bunny():
    verts, faces = icosphere(4)
    bumps = [  # (direction, amplitude, width in 1 - cos of the angle)
        (normalise((0.75, 0.0, 0.55)), 0.30, 0.07),    # head
        (normalise((0.30, 0.17, 1.0)), 0.80, 0.012),   # ears
        (normalise((0.30, -0.17, 1.0)), 0.80, 0.012),
        (normalise((-1.0, 0.0, 0.2)), 0.14, 0.02),     # tail
    ]
    out = []
    for d in verts:
        body = 1 / math.sqrt((d[0] / 0.55) ** 2 + (d[1] / 0.40) ** 2 + (d[2] / 0.45) ** 2)
        r = body + sum(a * math.exp(-(1 - sum(d[k] * c[k] for k in range(3))) / w) for c, a, w in bumps)
        if d[2] < 0:
            r = min(r, 0.35 / -d[2])  # flat base
        out.append(tuple(r * c for c in d))
    lo = [min(v[k] for v in out) for k in range(3)]
    hi = [max(v[k] for v in out) for k in range(3)]
    s = 1 / (hi[2] - lo[2])
    shift = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2])
    return [tuple((v[k] - shift[k]) * s for k in range(3)) for v in out], faces


def terrain(n=32):
    def h(x, y):
        ridge = 0.18 * math.exp(-((y - 0.1) / 0.12) ** 2) + 0.18 * math.exp(-((y - 0.9) / 0.12) ** 2)
        slope = 0.22 * max(0.0, x - 0.55) / 0.45       # high ground at x = 1
        basin = -0.06 * math.exp(-(((x - 0.3) / 0.2) ** 2 + ((y - 0.5) / 0.25) ** 2))
        return 0.1 + ridge + slope + basin

    verts, faces = [], []
    top = lambda i, j: i * (n + 1) + j  # noqa: E731
    bot = lambda i, j: (n + 1) ** 2 + i * (n + 1) + j  # noqa: E731
    for z in ("top", "bottom"):
        for i in range(n + 1):
            for j in range(n + 1):
                x, y = i / n, j / n
                verts.append((x, y, h(x, y) if z == "top" else 0.0))
    for i in range(n):
        for j in range(n):
            a, b, c, d = top(i, j), top(i + 1, j), top(i + 1, j + 1), top(i, j + 1)
            faces += [(a, b, c), (a, c, d)]                      # up
            a, b, c, d = bot(i, j), bot(i + 1, j), bot(i + 1, j + 1), bot(i, j + 1)
            faces += [(a, c, b), (a, d, c)]                      # down
    for k in range(n):
        for t0, t1 in (((k, 0), (k + 1, 0)), ((n, k), (n, k + 1)), ((k + 1, n), (k, n)), ((0, k + 1), (0, k))):
            a, b = top(*t0), top(*t1)
            c, d = bot(*t1), bot(*t0)
            faces += [(a, d, c), (a, c, b)]                      # outwards
    return verts, faces


def write_obj(path, verts, faces, comment):
    with open(path, "w") as f:
        f.write(f"# {comment}\n# made by scripts/make-meshes.py; {len(verts)} vertices, {len(faces)} triangles\n")
        for v in verts:
            f.write("v %.6f %.6f %.6f\n" % v)
        for a, b, c in faces:
            f.write(f"f {a + 1} {b + 1} {c + 1}\n")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "scenes", "meshes")
    os.makedirs(out, exist_ok=True)
    write_obj(os.path.join(out, "bunny.obj"), *bunny(), "bunny-like closed body, 1 m tall, base at z = 0")
    write_obj(os.path.join(out, "terrain.obj"), *terrain(), "closed heightfield block over [0, 1] x [0, 1], base z = 0")


if __name__ == "__main__":
    main()

"""A 60 x 40 x 10 mm box with a d = 10 mm through hole, triangulated like a CAD export.

Each flat face is one fan of long slivers (no interior vertices), the walls one
strip of full-height quads: the large facets a CAD tessellation gives, which the
MAT remesh has to refine. ``n_around`` segments on the hole; the outer ring has a
point on each of the hole's rays plus the four corners.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh

BOX_SIZE = (60.0, 40.0, 10.0)
HOLE_CENTRE = (30.0, 20.0)
HOLE_RADIUS = 5.0
#: (segments on the hole): about 1,280 triangles (coarse) and 20,000 (fine)
COARSE_AROUND = 158
FINE_AROUND = 2500


def box_with_hole_mesh(n_around: int = COARSE_AROUND) -> Mesh:
    """Closed, outward-wound box with a z through hole; about 8 n_around triangles."""
    sx, sy, sz = BOX_SIZE
    cx, cy = HOLE_CENTRE
    theta = 2 * np.pi * np.arange(n_around) / n_around
    hole = np.stack([cx + HOLE_RADIUS * np.cos(theta), cy + HOLE_RADIUS * np.sin(theta)], -1)
    corners = np.array([[sx, sy], [0.0, sy], [0.0, 0.0], [sx, 0.0]])
    corner_theta = np.mod(np.arctan2(corners[:, 1] - cy, corners[:, 0] - cx), 2 * np.pi)
    # the hole's rays met on the rectangle, plus its corners, in angle order
    d = np.stack([np.cos(theta), np.sin(theta)], -1)
    with np.errstate(divide="ignore"):
        wall_x = np.where(d[:, 0] > 0, sx - cx, -cx) / d[:, 0]
        wall_y = np.where(d[:, 1] > 0, sy - cy, -cy) / d[:, 1]
    reach = np.minimum(np.where(d[:, 0] == 0, np.inf, wall_x),
                       np.where(d[:, 1] == 0, np.inf, wall_y))
    rays = np.array(HOLE_CENTRE) + reach[:, None] * d
    outer_theta = np.concatenate([theta, corner_theta])
    order = np.argsort(outer_theta, kind="stable")
    outer = np.concatenate([rays, corners])[order]
    outer_theta = outer_theta[order]
    n_in, n_out = len(hole), len(outer)
    ring = np.concatenate([hole, outer])  # 2-D points: hole ring, then outer ring
    # zipper between the two rings in angle order: each step advances one ring
    tris2d = []
    i = j = 0
    while i < n_in or j < n_out:
        ti = theta[(i + 1) % n_in] + (2 * np.pi if i + 1 >= n_in else 0.0)
        tj = outer_theta[(j + 1) % n_out] + (2 * np.pi if j + 1 >= n_out else 0.0)
        a, b = i % n_in, n_in + j % n_out
        if j >= n_out or (i < n_in and ti <= tj):
            tris2d.append((a, (i + 1) % n_in, b))  # counter-clockwise seen from +z
            i += 1
        else:
            tris2d.append((a, n_in + (j + 1) % n_out, b))
            j += 1
    cap = np.array(tris2d)
    # flip to counter-clockwise if the zipper came out clockwise
    p = ring[cap]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    cap = np.where(area[:, None] < 0, cap[:, ::-1], cap)
    n2 = len(ring)
    vertices = np.concatenate([np.c_[ring, np.zeros(n2)], np.c_[ring, np.full(n2, sz)]])
    faces = [cap[:, ::-1], cap + n2]  # bottom faces -z, top +z
    for start, count, outward in ((0, n_in, -1), (n_in, n_out, 1)):
        k = np.arange(count)
        lo, hi = start + k, start + (k + 1) % count
        quad = np.stack([lo, hi, hi + n2, lo + n2], -1)
        if outward < 0:
            quad = quad[:, ::-1]
        faces += [quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]]
    return Mesh(vertices, np.concatenate(faces))


def box_with_hole_volume_mm3() -> float:
    sx, sy, sz = BOX_SIZE
    return sx * sy * sz - np.pi * HOLE_RADIUS**2 * sz

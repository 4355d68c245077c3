"""A tapered round rod (a strut): radius 3 -> 2 mm over 40 mm along x, flat ends."""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh

ROD_LENGTH, ROD_R0, ROD_R1 = 40.0, 3.0, 2.0
ROD_VOLUME = np.pi * ROD_LENGTH / 3 * (ROD_R0**2 + ROD_R0 * ROD_R1 + ROD_R1**2)


def tapered_rod_mesh(n_around: int = 48, n_along: int = 41) -> Mesh:
    theta = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    xs = np.linspace(0, ROD_LENGTH, n_along)
    rs = ROD_R0 + (ROD_R1 - ROD_R0) * xs / ROD_LENGTH
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    verts = np.concatenate([np.c_[np.full(n_around, x), r * ring] for x, r in zip(xs, rs,
                                                                                  strict=True)])
    verts = np.r_[verts, [[0.0, 0.0, 0.0], [ROD_LENGTH, 0.0, 0.0]]]
    faces = []
    for i in range(n_along - 1):
        for j in range(n_around):
            a, b = i * n_around + j, i * n_around + (j + 1) % n_around
            c, d = b + n_around, a + n_around
            faces += [[a, d, c], [a, c, b]]
    c0, c1, last = len(verts) - 2, len(verts) - 1, (n_along - 1) * n_around
    for j in range(n_around):
        faces.append([c0, j, (j + 1) % n_around])
        faces.append([c1, last + (j + 1) % n_around, last + j])
    mesh = Mesh(verts, np.asarray(faces))
    return mesh if mesh.volume_mm3 > 0 else Mesh(verts, mesh.faces[:, ::-1])

"""Synthetic shapes with known answers for the pipeline unit tests (helpers + fixtures)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

BOX_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # z = 0 (outward -z)
        [4, 5, 6], [4, 6, 7],  # z = 1
        [0, 1, 5], [0, 5, 4],  # y = 0
        [2, 3, 7], [2, 7, 6],  # y = 1
        [1, 2, 6], [1, 6, 5],  # x = 1
        [0, 4, 7], [0, 7, 3],  # x = 0
    ],
    dtype=np.int64,
)


def box_triangles(size=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(12, 3, 3) outward-wound triangles of an axis-aligned box."""
    unit = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
        dtype=np.float64,
    )
    return (unit * np.asarray(size) + np.asarray(origin))[BOX_FACES]


def to_binary_stl(triangles: np.ndarray) -> bytes:
    tris = np.asarray(triangles, dtype="<f4").reshape(-1, 3, 3)
    records = np.zeros(len(tris), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    records["v"] = tris
    return b"\0" * 80 + struct.pack("<I", len(tris)) + records.tobytes()


def plate_with_holes_triangles() -> tuple[np.ndarray, float]:
    """Tessellated 60 x 40 x 5 mm plate with two r=5 through holes, and its exact volume."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.kernels.occ import tessellate

    shape = BRepPrimAPI_MakeBox(60.0, 40.0, 5.0).Shape()
    for x in (15.0, 45.0):
        cyl = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(x, 20.0, -1.0), gp_Dir(0, 0, 1)), 5.0, 7.0)
        cut = BRepAlgoAPI_Cut(shape, cyl.Shape())
        cut.Build()
        shape = cut.Shape()
    mesh = tessellate(shape, 0.01)
    exact = 60 * 40 * 5 - 2 * np.pi * 25 * 5
    return mesh.triangles.copy(), float(exact)


@pytest.fixture(scope="session")
def box_stl() -> bytes:
    return to_binary_stl(box_triangles((40.0, 20.0, 10.0), (5.0, -3.0, 2.0)))


@pytest.fixture(scope="session")
def plate_stl() -> tuple[bytes, float]:
    tris, exact = plate_with_holes_triangles()
    return to_binary_stl(tris), exact


# --- oriented point samples with a known medial axis (MAT tests) ---------------


def box_surface_samples(size, spacing: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Jittered-grid samples (n, 3) and outward normals (n, 3) of a box [0, size]."""
    size = np.asarray(size, dtype=np.float64)
    points, normals = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(2, int(round(size[a] / spacing))) for a in (u, v))
        gu, gv = np.meshgrid((np.arange(nu) + 0.5) / nu, (np.arange(nv) + 0.5) / nv)
        for side in (0.0, 1.0):  # each side its own jitter: no exactly opposite pairs
            jitter = 0.2 * (rng.random((2, gu.size)) - 0.5)
            p = np.zeros((gu.size, 3))
            p[:, u] = (gu.ravel() + jitter[0] / nu) * size[u]
            p[:, v] = (gv.ravel() + jitter[1] / nv) * size[v]
            p[:, axis] = side * size[axis]
            n = np.zeros_like(p)
            n[:, axis] = 1.0 if side else -1.0
            points.append(p)
            normals.append(n)
    return np.vstack(points), np.vstack(normals)


def torus_samples(n: int, rng, major: float = 30.0, minor: float = 6.0):
    """Area-uniform random samples and outward normals of a torus around z."""
    u = rng.random(4 * n) * 2 * np.pi
    v = rng.random(4 * n) * 2 * np.pi
    keep = rng.random(4 * n) < (major + minor * np.cos(v)) / (major + minor)
    u, v = u[keep][:n], v[keep][:n]
    normals = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], axis=1)
    core = np.stack([major * np.cos(u), major * np.sin(u), np.zeros_like(u)], axis=1)
    return core + minor * normals, normals


def cylinder_samples(n: int, rng, radius: float = 5.0, length: float = 80.0):
    """Random samples and outward normals of a closed cylinder on the z axis, z in [0, L]."""
    side_area, cap_area = 2 * np.pi * radius * length, np.pi * radius**2
    n_side = int(n * side_area / (side_area + 2 * cap_area))
    t = rng.random(n_side) * 2 * np.pi
    z = rng.random(n_side) * length
    side_n = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    side = side_n * radius + np.stack([0 * t, 0 * t, z], axis=1)
    n_cap = (n - n_side) // 2
    rr = radius * np.sqrt(rng.random(2 * n_cap))
    tt = rng.random(2 * n_cap) * 2 * np.pi
    caps = np.stack([rr * np.cos(tt), rr * np.sin(tt), np.repeat([0.0, length], n_cap)], axis=1)
    caps_n = np.zeros_like(caps)
    caps_n[:, 2] = np.repeat([-1.0, 1.0], n_cap)
    return np.vstack([side, caps]), np.vstack([side_n, caps_n])

"""Compile (or load from numba's on-disk cache) the medial kernels ahead of time.

The first call of a ``cache=True`` numba function in a fresh checkout compiles
for 20-30 s. ``to2cad worker`` runs :func:`compile_kernels` in a short-lived child process
before it takes jobs, so that time is never charged to a job's time limit
(never in the Celery parent: GNU OpenMP does not survive a fork).
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.medial.compute import medial_axis
from pipeline.mesh import Mesh


def compile_kernels() -> float:
    """Run the shrinking-ball MAT, the ideal-geometry region growing, the union-of-balls
    splat and the voxel rebuild of a tessellation once on a small sphere; returns the
    seconds it took."""
    import trimesh

    started = time.perf_counter()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    vertices = np.asarray(sphere.vertices, dtype=np.float64)
    mesh = Mesh(vertices=vertices, faces=np.asarray(sphere.faces, dtype=np.int64))
    normals = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    medial_axis(mesh, normals)
    from pipeline.ideal.fit import SurfaceData

    SurfaceData(mesh).region(np.ones(mesh.n_faces, dtype=bool), 0)
    from pipeline.ball_union import HoleCut, ball_union_surface

    ball_union_surface(np.zeros((1, 3)), np.array([10.0]),
                       holes=(HoleCut(np.zeros(3), np.array([0.0, 0.0, 1.0]), 3.0, (-5.0, 5.0)),))
    from pipeline.resurface import resurfaced

    resurfaced(mesh, edge_mm=4.0)
    return time.perf_counter() - started

"""Synthetic parts with load cases for the stiffness check's known-answer tests."""

from __future__ import annotations

import json

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.ingest.loadcase import LoadCase, parse_load_case

#: the staircase bolt plate of issue 16: 80 x 50 x 6 mm, a 4 x 8 mm rib along x on top,
#: four d = 8 holes; clamped at x <= 20 over the full thickness, 1 kN in -z at x >= 60
BOLT_HOLES = ((10.0, 10.0), (10.0, 40.0), (70.0, 10.0), (70.0, 40.0))
BOLT_E_MPA = 210_000.0


def bolt_plate(voxel_mm: float = 1.0) -> Mesh:
    """The bolt plate as a binary voxel staircase (voxel edge ``voxel_mm``)."""
    from ideal_shapes import voxel_surface

    n = np.round(np.array([80.0, 50.0, 14.0]) / voxel_mm).astype(int)
    x, y, z = np.meshgrid(*[(np.arange(k) + 0.5) * voxel_mm for k in n], indexing="ij")
    occupied = (z < 6.0) | ((y > 23.0) & (y < 27.0) & (z < 14.0))
    for cx, cy in BOLT_HOLES:
        occupied &= (x - cx) ** 2 + (y - cy) ** 2 > 4.0**2
    return voxel_surface(occupied, voxel_mm, np.zeros(3))


def bolt_plate_case() -> LoadCase:
    return parse_load_case(json.dumps({
        "supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 20, 51, 15]}}],
        "loads": [{"region": {"box": [60, -1, -1, 81, 51, 15]}, "force_N": [0, 0, -1000]}],
        "material": {"E_MPa": BOLT_E_MPA, "nu": 0.3}}).encode())


def faceted_step(mesh: Mesh) -> bytes:
    """The faceted reconstruction of ``mesh`` (coplanar triangles merged) as STEP bytes:
    the same solid, described by far fewer, larger faces."""
    from pipeline.core.topology import split_bodies
    from pipeline.kernels.occ import faceted_solid, fix_orientation, unify_faces, write_step

    return write_step(unify_faces(fix_orientation(faceted_solid(mesh, split_bodies(mesh)))))


def cantilever_plate_case(length: float, width: float, force_n: float = -50.0) -> LoadCase:
    """Clamped on the x = 0 face, ``force_n`` in z spread over the x = ``length`` face."""
    return parse_load_case(json.dumps({
        "supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 1e-6, width + 1, 50]}}],
        "loads": [{"region": {"box": [length - 1e-6, -1, -1, length + 1, width + 1, 50]},
                   "force_N": [0, 0, force_n]}],
        "material": {"E_MPa": 70_000.0, "nu": 0.3}}).encode())

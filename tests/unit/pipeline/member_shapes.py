"""Plate-like and beam-like parts for the analytical strategy's known-answer tests (issue 14).

Each is voxelised on a grid of ``voxel_mm`` and its surface taken by marching cubes on
the binary occupancy (no smoothing): the staircase-with-chamfers a TO result has.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh

#: the ribbed plate: 80 x 50 x 6 mm, a rib 50 x 4 x 12 mm along x on top, on the centre
#: line; four d = 8 through holes
RIB_PLATE_HOLES = ((10.0, 10.0), (10.0, 40.0), (70.0, 10.0), (70.0, 40.0))
RIB_PLATE_BOX = (80.0, 50.0, 18.0)
#: the T-section: flange 80 x 50 x 5 mm, web 80 x 4 x 30 mm on its centre line, two d = 8
#: holes in the flange
T_SECTION_HOLES = ((40.0, 12.0), (40.0, 38.0))
T_SECTION_BOX = (80.0, 50.0, 35.0)
HOLE_RADIUS = 4.0


def _marched(occupied: np.ndarray, voxel_mm: float) -> Mesh:
    """The outward surface (marching cubes on the 0/1 occupancy, level 1/2) of a boolean
    grid whose voxel (i, j, k) spans [i, i + 1] x ... x voxel_mm."""
    from pipeline.core.voxel import zero_level_surface

    field = 0.5 - np.pad(occupied, 1).astype(np.float64)
    return zero_level_surface(field, np.full(3, -0.5 * voxel_mm), voxel_mm)


def _grid(box: tuple[float, float, float], voxel_mm: float) -> tuple[np.ndarray, ...]:
    n = np.round(np.asarray(box) / voxel_mm).astype(int)
    return np.meshgrid(*[(np.arange(k) + 0.5) * voxel_mm for k in n], indexing="ij")


def _drilled(occupied: np.ndarray, x: np.ndarray, y: np.ndarray,
             holes: tuple[tuple[float, float], ...]) -> np.ndarray:
    for cx, cy in holes:
        occupied &= (x - cx) ** 2 + (y - cy) ** 2 > HOLE_RADIUS ** 2
    return occupied


def rib_plate(voxel_mm: float = 0.5) -> Mesh:
    """The ribbed plate with four holes (two sheets meeting at a Y-junction)."""
    x, y, z = _grid(RIB_PLATE_BOX, voxel_mm)
    rib = (x > 15.0) & (x < 65.0) & (np.abs(y - 25.0) < 2.0)
    return _marched(_drilled((z < 6.0) | rib, x, y, RIB_PLATE_HOLES), voxel_mm)


def rib_plate_volume() -> float:
    return 80 * 50 * 6 + 50 * 4 * 12 - 4 * np.pi * HOLE_RADIUS ** 2 * 6


def t_section(voxel_mm: float = 0.5) -> Mesh:
    """The T-section with two holes in the flange."""
    x, y, z = _grid(T_SECTION_BOX, voxel_mm)
    web = np.abs(y - 25.0) < 2.0
    return _marched(_drilled((z < 5.0) | web, x, y, T_SECTION_HOLES), voxel_mm)


def strut_frame(voxel_mm: float = 0.5) -> Mesh:
    """A beam-like part: a 60 x 40 mm rectangular frame of round bars r = 2.5 mm with one
    diagonal (no sheet)."""
    corners = np.array([[5.0, 5.0], [65.0, 5.0], [65.0, 45.0], [5.0, 45.0]])
    bars = [(corners[i], corners[(i + 1) % 4]) for i in range(4)] + [(corners[0], corners[2])]
    x, y, z = _grid((70.0, 50.0, 10.0), voxel_mm)
    p = np.stack([x, y], axis=-1)
    occupied = np.zeros(x.shape, bool)
    for a, b in bars:
        t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
        d2 = ((p - a - t[..., None] * (b - a)) ** 2).sum(axis=-1) + (z - 5.0) ** 2
        occupied |= d2 < 2.5 ** 2
    return _marched(occupied, voxel_mm)

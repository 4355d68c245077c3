"""A voxel frame of thin bars (issue 15's known answer): chords, verticals and diagonals
three voxels wide, two deep, marching cubes of the 0/1 voxels, no smoothing."""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh


def voxel_frame(bar: int = 3, n_panels: int = 4, size: tuple[int, int, int] = (60, 2, 20),
                voxel_mm: float = 1.0) -> Mesh:
    """Closed outward marching-cubes surface (mm) of a planar truss in x-z: two chords,
    ``n_panels + 1`` verticals and one diagonal per panel, all ``bar`` voxels wide and
    ``size[1]`` deep; genus 2 × ``n_panels`` (8 by default: 5,044 triangles)."""
    from skimage.measure import marching_cubes

    from pipeline.core.meshops import weld

    nx, ny, nz = size
    occupied = np.zeros((nx, ny, nz), dtype=bool)
    occupied[:, :, :bar] = occupied[:, :, nz - bar:] = True
    columns = np.linspace(0, nx - bar, n_panels + 1).round().astype(int)
    for x in columns:
        occupied[x:x + bar] = True
    cx, cz = np.meshgrid(np.arange(nx) + 0.5, np.arange(nz) + 0.5, indexing="ij")
    for a, b in zip(columns[:-1], columns[1:], strict=True):
        start = np.array([a + bar / 2, bar / 2])
        run = np.array([b + bar / 2, nz - bar / 2]) - start
        normal = np.array([-run[1], run[0]]) / np.linalg.norm(run)
        off = np.abs((cx - start[0]) * normal[0] + (cz - start[1]) * normal[1])
        along = ((cx - start[0]) * run[0] + (cz - start[1]) * run[1]) / (run @ run)
        occupied.transpose(0, 2, 1)[(off <= bar / 2) & (along >= 0) & (along <= 1)] = True
    verts, faces, _, _ = marching_cubes(np.pad(occupied, 1).astype(np.float32), 0.5)
    return weld(((verts - 1.0) * voxel_mm)[faces[:, ::-1]])

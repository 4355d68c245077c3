"""Voxel-face soups: rebuild the closed surface of the voxels a TO solver wrote.

Some solvers export the outer faces of their solid elements as a triangle soup
(pytopo3d's voxel export, ToOptix): every face axis-aligned on the element grid,
orientation arbitrary, faces between two solid elements sometimes written twice
(once per element, maybe with the other diagonal), and elements that touch only
along an edge giving edges shared by four triangles. Such a soup is no closed
oriented surface, yet it describes one solid exactly, and that solid can be
recovered without trusting a single winding:

1. every triangle marks the grid squares it covers (a generic point of each
   square, never on a diagonal, is tested, so either triangulation of a square
   marks it once); a square marked twice is an internal face and cancels;
2. the parity of the marked squares crossed along each grid row gives the
   occupancy of every cell (the mod-2 boundary of a cell set is the marked
   squares); the three axes must agree, else the faces do not bound a voxel set
   and the soup is left to the general repair;
3. cells that touch only along an edge are joined ("welded") by filling, in one
   of the two empty cells beside that edge, the quarter of it along the edge
   (the grid is refined by 2: two sub-cells of h/2, + h³/4 per edge of contact);
4. the boundary of the (refined) cell set is emitted with outward winding.

The result has the solver's exact geometry plus the reported fillers, one
closed oriented surface per body (cells touching only at a corner still share a
vertex, which the prepare stage's repair splits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.mesh import Mesh

__all__ = ["VoxelRebuild", "rebuild_voxel_soup"]

#: coordinates within this fraction of the cell size of a grid plane count as on it
GRID_TOLERANCE_FRACTION = 1e-3
#: cells of the coarse grid above which the soup is left to the general repair (the
#: refined grid holds 8 x as many, one byte each)
MAX_GRID_CELLS = 8_000_000
#: fill passes on the refined grid before giving up (each may create new contacts)
MAX_WELD_PASSES = 4
#: the generic point of a square at which coverage is tested (fractions of a side):
#: off both diagonals and the centre lines
_PROBE = (0.2113, 0.3781)


@dataclass(frozen=True)
class VoxelRebuild:
    """Result of :func:`rebuild_voxel_soup`.

    mesh : closed surface of the solid cells (and fillers), outward, mm.
    cell_mm : (3,) the soup's grid spacing along x, y, z.
    n_cells : solid cells of the soup's own grid.
    n_internal_faces : grid squares written twice (between two solid cells), dropped.
    n_edge_contacts : cell edges where solid cells met only along the edge, welded.
    filler_volume_mm3 : volume the fillers added.
    volume_mm3 : volume of ``mesh``.
    """

    mesh: Mesh
    cell_mm: tuple[float, float, float]
    n_cells: int
    n_internal_faces: int
    n_edge_contacts: int
    filler_volume_mm3: float
    volume_mm3: float

    def as_dict(self) -> dict[str, object]:
        return {"cell_mm": list(self.cell_mm), "n_cells": self.n_cells,
                "n_internal_faces": self.n_internal_faces,
                "n_edge_contacts": self.n_edge_contacts,
                "filler_volume_mm3": self.filler_volume_mm3, "volume_mm3": self.volume_mm3}


def rebuild_voxel_soup(triangles: np.ndarray) -> VoxelRebuild | None:
    """The closed surface of the voxels ``triangles`` (m, 3, 3) mm are faces of, or
    None when they are not axis-aligned faces on one regular grid bounding a cell set.
    """
    tris = np.asarray(triangles, dtype=np.float64)
    if tris.ndim != 3 or tris.shape[1:] != (3, 3) or len(tris) < 12:
        return None
    normal_axis = _normal_axes(tris)
    if normal_axis is None:
        return None
    grid = _grid(tris)
    if grid is None:
        return None
    origin, cell, shape = grid
    if int(np.prod(shape)) > MAX_GRID_CELLS:
        return None
    index = np.rint((tris - origin) / cell).astype(np.int64)  # (m, 3, 3) grid points
    marks = [_mark_squares(tris, index, normal_axis, a, origin, cell, shape) for a in range(3)]
    occupancy = _occupancy(marks, shape)
    if occupancy is None or not occupancy.any():
        return None
    n_internal = int(sum(int((m >= 2).sum()) for m in marks))
    fine, n_contacts = _weld_edge_contacts(occupancy)
    if fine is None:
        return None
    vertices, faces = _boundary(fine, origin, cell / 2.0)
    sub_volume = float(np.prod(cell / 2.0))
    n_filler = int(fine.sum()) - 8 * int(occupancy.sum())
    return VoxelRebuild(
        mesh=Mesh(vertices, faces), cell_mm=(float(cell[0]), float(cell[1]), float(cell[2])),
        n_cells=int(occupancy.sum()), n_internal_faces=n_internal,
        n_edge_contacts=n_contacts, filler_volume_mm3=n_filler * sub_volume,
        volume_mm3=int(fine.sum()) * sub_volume)


def _normal_axes(tris: np.ndarray) -> np.ndarray | None:
    """(m,) the axis each triangle is perpendicular to, or None if one is not."""
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    size = np.abs(normals)
    axis = size.argmax(axis=1)
    top = size[np.arange(len(tris)), axis]
    if (top <= 0).any():
        return None  # degenerate triangles: not a clean voxel export
    off = size.sum(axis=1) - top
    if (off > 1e-6 * top).any():
        return None
    return axis


def _grid(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(origin (3,), cell size (3,), cells per axis (3,)) of the grid every corner lies
    on, or None."""
    corners = tris.reshape(-1, 3)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    extent = hi - lo
    if (extent <= 0).any():
        return None
    cell = np.empty(3)
    for a in range(3):
        # float32 files: levels closer than 1e-6 of the extent are one level
        levels = np.unique(np.round((corners[:, a] - lo[a]) / extent[a], 6))
        steps = np.diff(levels) * extent[a]
        if len(steps) == 0:
            return None
        cell[a] = steps.min()
    cell = extent / np.maximum(np.rint(extent / cell), 1)  # whole cells across the extent
    on_grid = np.abs((corners - lo) / cell - np.rint((corners - lo) / cell))
    if (on_grid > GRID_TOLERANCE_FRACTION).any():
        return None
    shape = np.rint(extent / cell).astype(np.int64)
    return lo, cell, shape


def _mark_squares(tris: np.ndarray, index: np.ndarray, normal_axis: np.ndarray, a: int,
                  origin: np.ndarray, cell: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """(n_a + 1, n_b, n_c) int: how many triangles cover each grid square of the planes
    perpendicular to axis ``a`` (b, c: the other two axes in cyclic order)."""
    b, c = (a + 1) % 3, (a + 2) % 3
    marks = np.zeros((shape[a] + 1, shape[b], shape[c]), dtype=np.int32)
    sel = np.flatnonzero(normal_axis == a)
    if len(sel) == 0:
        return marks
    plane = index[sel, 0, a]
    uv = (tris[sel][:, :, [b, c]] - origin[[b, c]]) / cell[[b, c]]  # (k, 3, 2) in cells
    lo = np.floor(uv.min(axis=1) + 1e-6).astype(np.int64)
    hi = np.ceil(uv.max(axis=1) - 1e-6).astype(np.int64)
    span = hi - lo  # squares of the bounding box per direction
    single = (span == 1).all(axis=1)
    # the common case: a triangle inside one square (half of a voxel face)
    for rows, squares in ((np.flatnonzero(single), None), (np.flatnonzero(~single), True)):
        if len(rows) == 0:
            continue
        if squares is None:
            probe = lo[rows] + np.asarray(_PROBE)
            inside = _inside(uv[rows], probe)
            hit = rows[inside]
            np.add.at(marks, (plane[hit], lo[hit, 0], lo[hit, 1]), 1)
            continue
        for r in rows:  # larger triangles (coplanar faces merged by the writer)
            su = np.arange(lo[r, 0], hi[r, 0])
            sv = np.arange(lo[r, 1], hi[r, 1])
            gu, gv = np.meshgrid(su, sv, indexing="ij")
            probe = np.stack([gu.ravel() + _PROBE[0], gv.ravel() + _PROBE[1]], axis=1)
            inside = _inside(np.broadcast_to(uv[r], (len(probe), 3, 2)), probe)
            np.add.at(marks, (plane[r], gu.ravel()[inside], gv.ravel()[inside]), 1)
    return marks


def _inside(tri_uv: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(k,) whether each point (k, 2) lies strictly inside its triangle (k, 3, 2)."""
    signs = []
    for i in range(3):
        p, q = tri_uv[:, i], tri_uv[:, (i + 1) % 3]
        signs.append((q[:, 0] - p[:, 0]) * (point[:, 1] - p[:, 1])
                     - (q[:, 1] - p[:, 1]) * (point[:, 0] - p[:, 0]))
    s = np.stack(signs, axis=1)
    return np.asarray((s > 0).all(axis=1) | (s < 0).all(axis=1))


def _occupancy(marks: list[np.ndarray], shape: np.ndarray) -> np.ndarray | None:
    """(nx, ny, nz) bool cells inside the marked squares (mod 2), or None when the
    three axes disagree or a row does not close."""
    result = None
    for a, mark in enumerate(marks):
        crossings = np.cumsum(mark % 2, axis=0) % 2  # (n_a + 1, n_b, n_c)
        if crossings[-1].any():
            return None  # a row enters the solid and never leaves: open
        occ = _to_xyz(crossings[:-1].astype(bool), a)
        if occ.shape != tuple(shape):
            return None
        if result is None:
            result = occ
        elif not np.array_equal(result, occ):
            return None
    return result


def _to_xyz(cells: np.ndarray, a: int) -> np.ndarray:
    """An array indexed (a, a+1, a+2 mod 3) re-indexed as (x, y, z)."""
    order = [a, (a + 1) % 3, (a + 2) % 3]
    return np.transpose(cells, np.argsort(order))


def _weld_edge_contacts(occupancy: np.ndarray) -> tuple[np.ndarray | None, int]:
    """The occupancy refined by 2 with edge-only contacts joined, and how many edges of
    the coarse grid had one (None if contacts remain after the passes)."""
    fine = np.repeat(np.repeat(np.repeat(occupancy, 2, 0), 2, 1), 2, 2)
    fine = np.pad(fine, 1)
    n_coarse = _count_contacts(np.pad(occupancy, 1))
    for _ in range(MAX_WELD_PASSES):
        if not _fill_contacts(fine):
            return fine[1:-1, 1:-1, 1:-1], n_coarse
    return None, n_coarse


def _contact_masks(occ: np.ndarray, a: int) -> tuple[np.ndarray, np.ndarray]:
    """For the edges along axis ``a`` between cells (j-1, j) x (k-1, k) of the other two
    axes: the two diagonal patterns (cells 00 + 11 solid, 10 + 01 empty; and vice
    versa), as arrays over (a, j - 1, k - 1)."""
    o = _from_xyz(occ, a)
    c00, c10 = o[:, :-1, :-1], o[:, 1:, :-1]
    c01, c11 = o[:, :-1, 1:], o[:, 1:, 1:]
    first = c00 & c11 & ~c10 & ~c01
    second = c10 & c01 & ~c00 & ~c11
    return first, second


def _from_xyz(cells: np.ndarray, a: int) -> np.ndarray:
    return np.transpose(cells, [a, (a + 1) % 3, (a + 2) % 3])


def _count_contacts(occ: np.ndarray) -> int:
    return int(sum(int(m.sum()) for a in range(3) for m in _contact_masks(occ, a)))


def _fill_contacts(fine: np.ndarray) -> bool:
    """Fill, for every edge-only contact of the refined grid, the empty cell "10" of
    its pattern (for pattern 00 + 11) or "00" (for 10 + 01); False if there was none.

    On the refined grid a coarse contact is a line of fine contacts, and filling the
    fine cell beside each is the quarter of the coarse cell along the edge.
    """
    found = False
    for a in range(3):
        first, second = _contact_masks(fine, a)
        if not (first.any() or second.any()):
            continue
        found = True
        view = _from_xyz(fine, a)  # a view: writes reach ``fine``
        i, j, k = np.nonzero(first)
        view[i, j + 1, k] = True  # cell 10
        i, j, k = np.nonzero(second)
        view[i, j, k] = True  # cell 00
    return found


def _boundary(cells: np.ndarray, origin: np.ndarray, size: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (mm) and outward triangles of the boundary of the cell set ``cells``."""
    padded = np.pad(cells, 1)
    shape = np.array(padded.shape) + 1  # grid points of the padded grid
    quads = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        lo = np.take(padded, range(0, padded.shape[a] - 1), axis=a)
        hi = np.take(padded, range(1, padded.shape[a]), axis=a)
        for sign, mask in ((1, lo & ~hi), (-1, hi & ~lo)):
            idx = np.argwhere(mask)  # cell below the face along a
            base = idx.copy()
            base[:, a] += 1  # the face's plane
            eb, ec = np.zeros(3, np.int64), np.zeros(3, np.int64)
            eb[b], ec[c] = 1, 1
            p0, p1, p2, p3 = base, base + eb, base + eb + ec, base + ec
            # (eb, ec, ea) is right-handed: p0 p1 p2 p3 turns counter-clockwise about +a
            loop = (p0, p1, p2, p3) if sign > 0 else (p0, p3, p2, p1)
            quads.append(np.stack(loop, axis=1))
    grid_quads = np.concatenate(quads)  # (q, 4, 3) grid points
    flat = np.ravel_multi_index(grid_quads.reshape(-1, 3).T, shape).reshape(-1, 4)
    used, inverse = np.unique(flat, return_inverse=True)
    inverse = inverse.reshape(-1, 4)
    faces = np.concatenate([inverse[:, [0, 1, 2]], inverse[:, [0, 2, 3]]])
    points = np.stack(np.unravel_index(used, shape), axis=1).astype(np.float64)
    vertices = origin + (points - 1.0) * size  # the padding shifted the grid by one cell
    return vertices, faces.astype(np.int64)

"""A clean closed surface of the solid a self-intersecting tessellation bounds.

A B-Rep that passes ``BRepCheck`` can still have faces that cut through each other
where B-spline patches meet at a sharp valley or beside a cut hole (the nacelle hinge:
23 face pairs by ``BRepAlgoAPI_Check``'s self-interference test); gmsh then refuses
both the STEP and its tessellation ("PLC Error: A segment and a facet intersect").
The solid is still well defined by its winding number, so it is rebuilt on a voxel
grid: for every grid column along z the signed crossings of the tessellation give the
winding number of each voxel (inside where it is positive; overlapping sheets count
twice, not as a hole), the distance to the nearest triangle is computed in a band of
voxels around the surface (both compiled kernels), and the zero level set of that
signed distance is extracted by marching cubes and remeshed to the element size
(pymeshlab's isotropic remeshing). The result follows the tessellation within a
fraction of a voxel except at sharp edges (rounded by about one voxel) and at the
self-intersections themselves.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from pipeline.core.distance import point_triangle_distance_kernel
from pipeline.core.mesh import Mesh
from pipeline.core.meshlab import run_filter
from pipeline.core.meshops import from_meshset, self_intersecting_faces, to_meshset
from pipeline.core.voxel import fill_small_voids, zero_level_surface
from pipeline.errors import ExportFailed
from pipeline.progress import reraise_if_host

__all__ = ["resurfaced"]

#: voxel edge as a fraction of the target edge length (the FEA element size)
RESURFACE_VOXEL_FRACTION = 0.3
#: the most voxels a grid may have (the voxel edge grows to stay under it)
RESURFACE_MAX_VOXELS = 16_000_000
#: more grid columns than this fraction with unbalanced crossings: the surface is open
RESURFACE_MAX_UNBALANCED_FRACTION = 1e-3
#: voxels around the surface whose distance is computed exactly
RESURFACE_BAND_VOXELS = 2
#: remeshing sharp-edge angle (degrees): hole rims and flange edges are kept as lines
RESURFACE_FEATURE_DEG = 40.0


def resurfaced(surface: Mesh, *, edge_mm: float) -> tuple[Mesh, dict[str, Any]]:
    """The closed, outward-wound, self-intersection-free boundary of the solid whose
    (closed, outward-wound, possibly self-intersecting) tessellation is ``surface``,
    remeshed to edges of about ``edge_mm``; and a report (voxel edge, grid, faces).

    Raises
    ------
    ExportFailed
        If the grid holds no material, the surface is open, the remeshed surface still
        intersects itself, or a library step fails.
    """
    try:
        return _resurfaced(surface, edge_mm)
    except ExportFailed:
        raise
    except Exception as exc:  # skimage / pymeshlab surprises: this fallback just fails
        reraise_if_host(exc)
        raise ExportFailed(f"The voxel rebuild failed: {type(exc).__name__}: {exc}") from exc


def _resurfaced(surface: Mesh, edge_mm: float) -> tuple[Mesh, dict[str, Any]]:
    tris = np.ascontiguousarray(surface.triangles, dtype=np.float64)
    lo, hi = tris.min(axis=(0, 1)), tris.max(axis=(0, 1))
    h = RESURFACE_VOXEL_FRACTION * edge_mm
    pad = RESURFACE_BAND_VOXELS + 1
    while True:
        shape = np.ceil((hi - lo) / h).astype(np.int64) + 1 + 2 * pad
        if int(np.prod(shape)) <= RESURFACE_MAX_VOXELS:
            break
        h *= (np.prod(shape) / RESURFACE_MAX_VOXELS) ** (1.0 / 3.0) * 1.01
    # an irrational sub-voxel shift keeps grid columns off the tessellation's edges
    origin = lo - pad * h + h * np.array([0.0137, 0.0291, 0.0])
    dims = tuple(int(n) for n in shape)
    crossings = np.zeros(dims, dtype=np.int32)
    _column_crossings(crossings, origin, h, tris)
    inside = _inside(crossings)
    band = RESURFACE_BAND_VOXELS * h
    field = np.full(dims, band, dtype=np.float32)
    _triangle_distances(field, origin, h, tris, band)
    field = np.where(inside, -field, field)
    if not inside.any():
        raise ExportFailed("The tessellation encloses no voxel of its grid.")
    n_voids = fill_small_voids(field, -0.5 * h)
    mesh = zero_level_surface(field, origin, h)
    remeshed = _remeshed(mesh, edge_mm)
    bad = self_intersecting_faces(remeshed)
    if bad:
        raise ExportFailed(f"The voxel surface still intersects itself ({bad} faces).")
    return remeshed, {"voxel_mm": float(h), "grid": list(dims), "n_faces": remeshed.n_faces,
                      "n_small_voids_filled": n_voids,
                      "volume_mm3": float(remeshed.volume_mm3),
                      "input_volume_mm3": float(surface.volume_mm3)}


def _inside(crossings: np.ndarray) -> np.ndarray:
    """Voxels of positive winding number. A column whose crossings do not sum to zero
    met an edge twice (or a hole in the surface): it takes its neighbours' majority."""
    inside = np.cumsum(crossings, axis=2) > 0
    bad = crossings.sum(axis=2) != 0
    if bad.mean() > RESURFACE_MAX_UNBALANCED_FRACTION:
        raise ExportFailed(f"The tessellation is not closed ({int(bad.sum())} of {bad.size} "
                           "grid columns enter it more often than they leave).")
    nx, ny = bad.shape
    for i, j in np.argwhere(bad):
        near = [inside[a, b] for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                if 0 <= a < nx and 0 <= b < ny and not bad[a, b]]
        inside[i, j] = np.mean(near, axis=0) > 0.5 if near else False
    return inside


def _remeshed(mesh: Mesh, edge_mm: float) -> Mesh:
    import pymeshlab

    ms = to_meshset(mesh)
    run_filter(ms, "meshing_isotropic_explicit_remeshing", iterations=6,
               targetlen=pymeshlab.PureValue(edge_mm), featuredeg=RESURFACE_FEATURE_DEG)
    return from_meshset(ms)


@nb.njit(cache=True)
def _column_crossings(crossings: np.ndarray, origin: np.ndarray, h: float,
                      tris: np.ndarray) -> None:
    """For every z column through voxel centres (i, j): +1 at the first voxel above
    where the surface is entered going up (outward normal down), −1 where it is left."""
    nx, ny, nz = crossings.shape
    for t in range(len(tris)):
        ax, ay, az = tris[t, 0, 0], tris[t, 0, 1], tris[t, 0, 2]
        bx, by, bz = tris[t, 1, 0], tris[t, 1, 1], tris[t, 1, 2]
        cx, cy, cz = tris[t, 2, 0], tris[t, 2, 1], tris[t, 2, 2]
        det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)  # 2 × projected area, signed
        if det == 0.0:
            continue
        step = -1 if det > 0 else 1  # normal up: leaving the solid going up
        i0 = max(int(np.ceil((min(ax, bx, cx) - origin[0]) / h)), 0)
        i1 = min(int(np.floor((max(ax, bx, cx) - origin[0]) / h)), nx - 1)
        j0 = max(int(np.ceil((min(ay, by, cy) - origin[1]) / h)), 0)
        j1 = min(int(np.floor((max(ay, by, cy) - origin[1]) / h)), ny - 1)
        for i in range(i0, i1 + 1):
            x = origin[0] + i * h
            for j in range(j0, j1 + 1):
                y = origin[1] + j * h
                u = ((bx - x) * (cy - y) - (cx - x) * (by - y)) / det
                v = ((cx - x) * (ay - y) - (ax - x) * (cy - y)) / det
                w = 1.0 - u - v
                if u < 0.0 or v < 0.0 or w < 0.0:
                    continue
                z = u * az + v * bz + w * cz
                k = int(np.floor((z - origin[2]) / h)) + 1
                if k < 0:
                    k = 0
                if k < nz:
                    crossings[i, j, k] += step


@nb.njit(cache=True)
def _triangle_distances(field: np.ndarray, origin: np.ndarray, h: float, tris: np.ndarray,
                        band: float) -> None:
    """field = min(field, distance to each triangle) over the voxels within ``band`` of
    the triangle's bounding box."""
    nx, ny, nz = field.shape
    for t in range(len(tris)):
        tri = tris[t]
        i0 = max(int(np.floor((tri[:, 0].min() - band - origin[0]) / h)), 0)
        i1 = min(int(np.ceil((tri[:, 0].max() + band - origin[0]) / h)), nx - 1)
        j0 = max(int(np.floor((tri[:, 1].min() - band - origin[1]) / h)), 0)
        j1 = min(int(np.ceil((tri[:, 1].max() + band - origin[1]) / h)), ny - 1)
        k0 = max(int(np.floor((tri[:, 2].min() - band - origin[2]) / h)), 0)
        k1 = min(int(np.ceil((tri[:, 2].max() + band - origin[2]) / h)), nz - 1)
        for i in range(i0, i1 + 1):
            x = origin[0] + i * h
            for j in range(j0, j1 + 1):
                y = origin[1] + j * h
                for k in range(k0, k1 + 1):
                    d = point_triangle_distance_kernel(x, y, origin[2] + k * h, tri)
                    if d < field[i, j, k]:
                        field[i, j, k] = d

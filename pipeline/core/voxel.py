"""The surface of a union of balls, with exact holes taken out, as a closed triangle mesh.

A thickness variant whose displaced surface folds (:mod:`pipeline.reconstruct.thicken`: two walls
that nearly touch grow into each other) is rebuilt volumetrically instead: the
signed distance to the union of the scaled medial balls,
``f(x) = min_i (|x − c_i| − r_i)``, sampled on a voxel grid by splatting every ball
into the voxels within ``r_i`` + a band of it (a compiled kernel), minus the
ideal-geometry holes (``f = max(f, R − d_axis)`` over each hole's grown axial extent),
then its zero level set by marching cubes (scikit-image); pockets of a few voxels
enclosed by the material (gaps between balls) are filled first. Walls that meet merge, as
the union of balls says they do; the result has no correspondence to the MAT surface
any more (a variant built from it starts its quad layout afresh).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.errors import ReconstructionFailed

__all__ = ["HoleCut", "ball_union_surface", "ball_union_surfaces", "ball_union_voxel",
           "fill_small_voids", "zero_level_surface"]

#: voxel edge as a fraction of the 10th-percentile radius (a wall of 2 r spans ~7 voxels)
BALL_UNION_VOXEL_FRACTION = 0.3
#: finest and coarsest voxel edge, as fractions of the bounding-box diagonal
BALL_UNION_VOXEL_MIN_DIAG = 1.0 / 600.0
BALL_UNION_VOXEL_MAX_DIAG = 1.0 / 120.0
#: the most voxels a grid may have (the voxel edge grows to stay under it)
BALL_UNION_MAX_VOXELS = 12_000_000
#: voxels around each ball's sphere whose distance is computed (outside it: "far")
BALL_UNION_BAND_VOXELS = 2
#: enclosed pockets of fewer outside voxels are filled: gaps between sparse balls inside
#: the material, not cavities (the pillow block at s = 1.25 got a 4-triangle void
#: 0.75 mm across, which QuadriFlow could not cover)
BALL_UNION_MAX_VOID_VOXELS = 512


@dataclass(frozen=True)
class HoleCut:
    """A cylindrical hole taken out of the union: axis point and unit direction, radius,
    axial extent (along the direction from the point), mm."""

    axis_point: np.ndarray
    axis_dir: np.ndarray
    radius_mm: float
    extent_mm: tuple[float, float]


def ball_union_voxel(radii: np.ndarray, diagonal_mm: float) -> float:
    """The voxel edge (mm) for a union of balls with these radii and bounding diagonal."""
    r10 = float(np.percentile(radii, 10)) if len(radii) else diagonal_mm
    edge = BALL_UNION_VOXEL_FRACTION * r10
    return float(np.clip(edge, BALL_UNION_VOXEL_MIN_DIAG * diagonal_mm,
                         BALL_UNION_VOXEL_MAX_DIAG * diagonal_mm))


def ball_union_surface(centres: np.ndarray, radii: np.ndarray, *,
                       holes: tuple[HoleCut, ...] = (), voxel_mm: float | None = None
                       ) -> tuple[Mesh, dict[str, Any]]:
    """The closed, outward-wound boundary of ``∪ ball(c_i, r_i) − ∪ holes`` and a report
    (voxel edge, grid shape, faces).

    Raises ``ReconstructionFailed`` when there are no balls or the level set is empty.
    """
    return ball_union_surfaces(centres, radii, (holes,), voxel_mm=voxel_mm)[0]


def ball_union_surfaces(centres: np.ndarray, radii: np.ndarray,
                        cuts: tuple[tuple[HoleCut, ...], ...], *,
                        voxel_mm: float | None = None) -> list[tuple[Mesh, dict[str, Any]]]:
    """:func:`ball_union_surface` once per set of holes in ``cuts``, on one grid: the
    balls are splatted once, each set is cut from its own copy of the field."""
    c = np.ascontiguousarray(centres, dtype=np.float64)
    r = np.ascontiguousarray(radii, dtype=np.float64)
    keep = np.isfinite(r) & (r > 0) & np.isfinite(c).all(axis=1)
    c, r = c[keep], r[keep]
    if not len(r):
        raise ReconstructionFailed("There are no medial balls to rebuild the shape from.")
    lo = (c - r[:, None]).min(axis=0)
    hi = (c + r[:, None]).max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    h = voxel_mm if voxel_mm is not None else ball_union_voxel(r, diagonal)
    while True:
        shape = np.ceil((hi - lo) / h).astype(np.int64) + 1 + 2 * (BALL_UNION_BAND_VOXELS + 1)
        if int(np.prod(shape)) <= BALL_UNION_MAX_VOXELS:
            break
        h *= (np.prod(shape) / BALL_UNION_MAX_VOXELS) ** (1.0 / 3.0) * 1.01
    origin = lo - (BALL_UNION_BAND_VOXELS + 1) * h
    band = BALL_UNION_BAND_VOXELS * h
    balls = np.full(tuple(int(n) for n in shape), band, dtype=np.float32)
    _splat_balls(balls, origin, h, c, r, band)
    out = []
    for k, holes in enumerate(cuts):
        field = balls if k == len(cuts) - 1 else balls.copy()
        for hole in holes:
            _cut_hole(field, origin, h, np.asarray(hole.axis_point, dtype=np.float64),
                      np.asarray(hole.axis_dir, dtype=np.float64) /
                      np.linalg.norm(hole.axis_dir),
                      float(hole.radius_mm), float(hole.extent_mm[0]), float(hole.extent_mm[1]))
        if not (field < 0).any():
            raise ReconstructionFailed("The union of the medial balls is empty on its grid.")
        n_voids = fill_small_voids(field, -0.5 * h)
        mesh = zero_level_surface(field, origin, h)
        out.append((mesh, {"voxel_mm": float(h), "grid": [int(n) for n in shape],
                           "n_balls": int(len(r)), "n_holes_cut": len(holes),
                           "n_small_voids_filled": n_voids, "n_faces": mesh.n_faces}))
    return out


def zero_level_surface(field: np.ndarray, origin: np.ndarray, h: float) -> Mesh:
    """The outward-wound zero level set (marching cubes) of a signed-distance grid
    (negative inside) with voxel edge ``h`` whose first voxel centre is ``origin``."""
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(h, h, h))
    mesh = Mesh(np.asarray(verts, dtype=np.float64) + origin, np.asarray(faces, dtype=np.int64))
    if mesh.volume_mm3 < 0:  # make it outward-wound whatever the library's convention
        mesh = Mesh(mesh.vertices, mesh.faces[:, ::-1].copy())
    return mesh


def fill_small_voids(field: np.ndarray, inside: float) -> int:
    """Set ``inside`` into every enclosed pocket of outside voxels (``field >= 0``)
    smaller than ``BALL_UNION_MAX_VOID_VOXELS`` (gaps between balls deep in the
    material, inverted folds of a tessellation); the count."""
    from scipy import ndimage

    labels, n = ndimage.label(field >= 0)
    if n <= 1:
        return 0
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    border = np.unique(np.concatenate([
        labels[[0, -1], :, :].ravel(), labels[:, [0, -1], :].ravel(),
        labels[:, :, [0, -1]].ravel()]))
    small = sizes < BALL_UNION_MAX_VOID_VOXELS
    small[0] = False
    small[border] = False
    if not small.any():
        return 0
    field[small[labels]] = inside
    return int(small.sum())


@nb.njit(cache=True)
def _splat_balls(field: np.ndarray, origin: np.ndarray, h: float, centres: np.ndarray,
                 radii: np.ndarray, band: float) -> None:
    """field = min(field, |x − c| − r) over the voxels within r + band of each ball."""
    nx, ny, nz = field.shape
    for b in range(len(radii)):
        cx, cy, cz = centres[b, 0], centres[b, 1], centres[b, 2]
        reach = radii[b] + band
        i0 = max(int(np.floor((cx - reach - origin[0]) / h)), 0)
        i1 = min(int(np.ceil((cx + reach - origin[0]) / h)), nx - 1)
        j0 = max(int(np.floor((cy - reach - origin[1]) / h)), 0)
        j1 = min(int(np.ceil((cy + reach - origin[1]) / h)), ny - 1)
        k0 = max(int(np.floor((cz - reach - origin[2]) / h)), 0)
        k1 = min(int(np.ceil((cz + reach - origin[2]) / h)), nz - 1)
        for i in range(i0, i1 + 1):
            dx = origin[0] + i * h - cx
            for j in range(j0, j1 + 1):
                dy = origin[1] + j * h - cy
                for k in range(k0, k1 + 1):
                    dz = origin[2] + k * h - cz
                    d = np.sqrt(dx * dx + dy * dy + dz * dz) - radii[b]
                    if d < field[i, j, k]:
                        field[i, j, k] = d


@nb.njit(cache=True)
def _cut_hole(field: np.ndarray, origin: np.ndarray, h: float, point: np.ndarray,
              direction: np.ndarray, radius: float, t0: float, t1: float) -> None:
    """field = max(field, radius − distance to the axis) for voxels within [t0, t1]."""
    nx, ny, nz = field.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                px = origin[0] + i * h - point[0]
                py = origin[1] + j * h - point[1]
                pz = origin[2] + k * h - point[2]
                t = px * direction[0] + py * direction[1] + pz * direction[2]
                if t < t0 or t > t1:
                    continue
                qx = px - t * direction[0]
                qy = py - t * direction[1]
                qz = pz - t * direction[2]
                inside = radius - np.sqrt(qx * qx + qy * qy + qz * qz)
                if inside > field[i, j, k]:
                    field[i, j, k] = inside

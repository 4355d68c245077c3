"""Robust primitive fitting on a triangle mesh: RANSAC candidates + least-squares refit.

Efficient RANSAC in the sense of Schnabel, Wahl & Klein (2007, "Efficient RANSAC
for point-cloud shape detection"): a cylinder candidate comes from two oriented
samples (axis = n1 × n2, the centre where the two normal lines meet in the
plane across the axis), a plane candidate from one; the candidate's support is
the *connected* region of faces around the seed whose vertices lie within the
distance tolerance and whose normals agree within the angle tolerance; the
best-supported candidate is refitted by least squares (geometric distance,
soft-L1 loss) on the region's vertices, its region regrown, refitted again.
Face normals are neighbour-averaged a few times first, so that a voxel
staircase (axis-aligned facets) still has usable normals.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba as nb
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from pipeline.core.mesh import Mesh, triangle_areas, triangle_normals
from pipeline.decompose.ideal.constants import (
    FEATURE_ANGLE_DEG,
    GROW_GAP_EDGES,
    NORMAL_SMOOTHING_PASSES,
    PAIR_NEIGHBOURS,
    STAIRCASE_FRACTION,
    STAIRCASE_SMOOTHING_EDGES,
)

__all__ = ["SurfaceData", "CylinderFit", "PlaneFit", "search_cylinder", "search_plane",
           "fit_cylinder", "fit_plane", "coverage_deg"]


#: Patch sizes (multiples of PAIR_NEIGHBOURS) a cylinder candidate is drawn from:
#: a small hole needs a small patch, a coarse one a patch that spans much of its arc.
_PATCH_SCALES = (1, 2, 4, 8)


@dataclass(frozen=True)
class CylinderFit:
    point: np.ndarray  # (3,) on the axis
    axis: np.ndarray  # (3,) unit
    radius: float
    faces: np.ndarray  # region (face indices)
    rms: float
    hole: bool


@dataclass(frozen=True)
class PlaneFit:
    point: np.ndarray
    normal: np.ndarray  # outward (mean face normal side)
    faces: np.ndarray
    rms: float


class SurfaceData:
    """Per-face data of a mesh for fitting: centroids, normals (raw and smoothed),
    areas, edge adjacency (CSR) and a kd-tree of the centroids."""

    def __init__(self, mesh: Mesh, *, smoothing_passes: int = NORMAL_SMOOTHING_PASSES) -> None:
        self.mesh = mesh
        tri = mesh.triangles
        self.tri = tri
        self.centroids = tri.mean(axis=1)
        self.areas = triangle_areas(tri)
        self.normals = triangle_normals(tri)
        self.indptr, self.indices = _face_adjacency(mesh.faces)
        self.staircase_fraction = _lattice_fraction(self.normals, self.areas)
        self.median_edge = mesh.median_edge_mm
        if self.staircase_fraction >= STAIRCASE_FRACTION:
            self.smooth_normals = _smooth_within(self.centroids, self.normals, self.areas,
                                                 STAIRCASE_SMOOTHING_EDGES * self.median_edge)
        else:
            self.smooth_normals = _smooth(self.normals, self.areas, self.indptr, self.indices,
                                          smoothing_passes)

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.centroids)

    def region(self, mask: np.ndarray, seed: int) -> np.ndarray:
        """Face indices of the connected component of ``mask`` that contains ``seed``."""
        if not mask[seed]:
            return np.zeros(0, np.int64)
        return _grow(self.indptr, self.indices, mask, seed)

    def pair_candidates(self, seed: int, scale: int = 1) -> np.ndarray:
        """The ``scale`` × PAIR_NEIGHBOURS faces nearest ``seed`` (4× more on a staircase,
        whose normals are only right on average)."""
        k = scale * PAIR_NEIGHBOURS * (4 if self.staircase_fraction >= STAIRCASE_FRACTION else 1)
        k = min(k + 1, len(self.centroids))
        _, idx = self.tree.query(self.centroids[seed], k=k)
        return np.atleast_1d(idx)[1:]


# --- cylinders --------------------------------------------------------------------


def cylinder_from_pair(p1: np.ndarray, n1: np.ndarray, p2: np.ndarray,
                       n2: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(point on axis, axis, radius) through two oriented samples, None if degenerate."""
    axis = np.cross(n1, n2)
    s = np.linalg.norm(axis)
    if s < 0.1:  # normals within ~6 degrees: the axis is ill-defined
        return None
    axis /= s
    e1, e2 = _basis(axis)
    q1, q2 = np.array([p1 @ e1, p1 @ e2]), np.array([p2 @ e1, p2 @ e2])
    m1, m2 = np.array([n1 @ e1, n1 @ e2]), np.array([n2 @ e1, n2 @ e2])
    mat = np.column_stack([m1, -m2])
    if abs(np.linalg.det(mat)) < 1e-9:
        return None
    st = np.linalg.solve(mat, q2 - q1)
    c2 = q1 + st[0] * m1
    radius = 0.5 * (np.linalg.norm(c2 - q1) + np.linalg.norm(c2 - q2))
    point = c2[0] * e1 + c2[1] * e2 + (p1 @ axis) * axis
    return point, axis, float(radius)


def cylinder_from_patch(points: np.ndarray, normals: np.ndarray,
                        ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(point on axis, axis, radius) of a patch of oriented samples: the axis is the
    direction the normals are most perpendicular to (least eigenvector of their scatter
    matrix), the circle a Kasa fit of the points projected across it."""
    w, v = np.linalg.eigh(normals.T @ normals)
    if w[1] < 1e-3 * w[2]:  # all normals parallel: a plane, no axis
        return None
    axis = v[:, 0]
    e1, e2 = _basis(axis)
    x, y = points @ e1, points @ e2
    a = np.column_stack([x, y, np.ones_like(x)])
    try:
        sol, *_ = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)
    except np.linalg.LinAlgError:
        return None
    cx, cy = -0.5 * sol[0], -0.5 * sol[1]
    r2 = cx * cx + cy * cy - sol[2]
    if not np.isfinite(r2) or r2 <= 0:
        return None
    point = cx * e1 + cy * e2 + float(points[0] @ axis) * axis
    return point, axis, float(np.sqrt(r2))


def cylinder_mask(data: SurfaceData, point: np.ndarray, axis: np.ndarray, radius: float,
                  hole: bool, tol: float, cos_tol: float,
                  subset: np.ndarray | None = None) -> np.ndarray:
    """(m,) bool: faces (of ``subset`` if given) whose vertices lie on the cylinder and
    whose normals fit."""
    idx = np.arange(len(data.centroids)) if subset is None else subset
    rho = _radial(data.tri[idx].reshape(-1, 3), point, axis).reshape(-1, 3)
    ok = np.all(np.abs(rho - radius) <= tol, axis=1)
    d = data.centroids[idx] - point
    radial = d - np.outer(d @ axis, axis)
    radial /= np.maximum(np.linalg.norm(radial, axis=1), 1e-300)[:, None]
    sign = -1.0 if hole else 1.0
    ok &= sign * np.einsum("ij,ij->i", data.smooth_normals[idx], radial) >= cos_tol
    out = np.zeros(len(data.centroids), bool)
    out[idx[ok]] = True
    return out


def search_cylinder(data: SurfaceData, free: np.ndarray, rng: np.random.Generator, *,
                    n_candidates: int, tol: float, cos_tol: float, r_min: float,
                    r_max: float, seedable: np.ndarray | None = None,
                    min_arc: float = 0.0) -> CylinderFit | None:
    """The best-supported cylinder region among ``n_candidates`` seeds in ``free`` (and
    ``seedable``). Candidates are scored on the faces within 2.5 r of their seed; the
    winner's region is then grown over the whole surface."""
    weights = _seed_weights(data, free if seedable is None else free & seedable)
    if weights is None:
        return None
    best: tuple[float, CylinderFit] | None = None
    seeds = rng.choice(len(weights), size=n_candidates, p=weights)
    for seed in seeds:
        hood = data.pair_candidates(int(seed), scale=int(rng.choice(_PATCH_SCALES)))
        # Only the seed's side of the patch: a cap or a step at 90 degrees would turn
        # the normals' least direction (the axis estimate) across the wall.
        hood = hood[free[hood] & (data.smooth_normals[hood] @ data.smooth_normals[seed] > 0.5)]
        if len(hood) < 6:
            continue
        hood = np.r_[seed, rng.choice(hood, size=max(6, len(hood) * 2 // 3), replace=False)]
        cand = cylinder_from_patch(data.centroids[hood], data.smooth_normals[hood])
        if cand is None or not r_min <= cand[2] <= r_max:
            continue
        point, axis, radius = cand
        d = data.centroids[seed] - point
        hole = bool(data.smooth_normals[seed] @ (d - (d @ axis) * axis) < 0)
        near = np.asarray(data.tree.query_ball_point(data.centroids[seed], 2.5 * radius + tol),
                          dtype=np.int64)
        near = near[free[near]]
        # A patch estimate of a rough hole is off by a good part of r: refit it first on
        # the nearby faces that loosely fit (within 0.3 r, normals within the angle).
        loose = cylinder_mask(data, point, axis, radius, hole, max(tol, 0.3 * radius),
                              cos_tol, near)
        if loose.sum() >= 6:
            point, axis, radius, _ = fit_cylinder(_vertices(data, np.flatnonzero(loose)),
                                                  point, axis, radius, tol)
            if not r_min <= radius <= r_max:
                continue
        mask = cylinder_mask(data, point, axis, radius, hole, tol, cos_tol, near) & free
        region = data.region(mask, int(seed))
        if len(region) < 6:
            continue
        # A strip along a plane or a wide wall fits a large cylinder near its tangent
        # line: weight the support by the arc it covers.
        arc = _arc_fraction(data.centroids[region], point, axis)
        if arc < min_arc:
            continue
        score = float(data.areas[region].sum()) * arc**4
        if best is None or score > best[0]:
            best = (score, CylinderFit(point, axis, radius, region, np.nan, hole))
    if best is None:
        return None
    fit = _refine_cylinder(data, best[1], free, tol, cos_tol, int(best[1].faces[0]))
    if fit is None or not r_min <= fit.radius <= r_max:
        return None
    return fit


def _refine_cylinder(data: SurfaceData, fit: CylinderFit, free: np.ndarray, tol: float,
                     cos_tol: float, seed: int) -> CylinderFit | None:
    for _ in range(4):
        n_before = len(fit.faces)
        point, axis, radius, rms = fit_cylinder(_vertices(data, fit.faces), fit.point,
                                                fit.axis, fit.radius, tol)
        mask = cylinder_mask(data, point, axis, radius, fit.hole, tol, cos_tol) & free
        seeds = fit.faces[mask[fit.faces]]
        if len(seeds) == 0:
            return None
        region = _union_regions(data, mask, seeds)
        fit = CylinderFit(point, axis, radius, region, rms, fit.hole)
        if len(region) <= n_before:
            break
    point, axis, radius, rms = fit_cylinder(_vertices(data, fit.faces), fit.point, fit.axis,
                                            fit.radius, tol)
    return CylinderFit(point, axis, radius, fit.faces, rms, fit.hole)


def fit_cylinder(points: np.ndarray, point: np.ndarray, axis: np.ndarray, radius: float,
                 tol: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Least-squares cylinder (geometric distance, soft-L1 loss of scale ``tol``)
    through (n, 3) points from an initial guess. Returns point, axis, radius, rms."""
    e1, e2 = _basis(axis)
    base = point - (point @ axis) * axis

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        v = axis + x[0] * e1 + x[1] * e2
        norm = float(np.linalg.norm(v))
        return base + x[2] * e1 + x[3] * e2, v / norm, x[4], norm

    def residual(x: np.ndarray) -> np.ndarray:
        p, a, r, _ = unpack(x)
        return _radial(points, p, a) - r

    def jacobian(x: np.ndarray) -> np.ndarray:
        # rho = |d - (d.a) a|, d = x_i - p: d rho/dp = -u (u the unit radial vector),
        # d rho/da = -(d.a) u, and da/dx0 = (I - a a^T) e1 / |v| (u is normal to a)
        p, a, _, norm = unpack(x)
        d = points - p
        t = d @ a
        u = d - np.outer(t, a)
        u /= np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
        u1, u2 = u @ e1, u @ e2
        return np.column_stack([-t * u1 / norm, -t * u2 / norm, -u1, -u2,
                                -np.ones(len(points))])

    res = least_squares(residual, np.array([0.0, 0.0, 0.0, 0.0, radius]), jac=jacobian,
                        loss="soft_l1", f_scale=max(tol, 1e-6), x_scale="jac", max_nfev=200)
    p, a, r, _ = unpack(res.x)
    rms = float(np.sqrt(np.mean(residual(res.x) ** 2)))
    return p, a, float(abs(r)), rms


def _arc_fraction(points: np.ndarray, point: np.ndarray, axis: np.ndarray) -> float:
    e1, e2 = _basis(axis)
    d = points - point
    ang = np.sort(np.arctan2(d @ e2, d @ e1))
    if len(ang) < 2:
        return 0.0
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    return float(1.0 - gaps.max() / (2 * np.pi))


def fit_circle_on_axis(points: np.ndarray, point: np.ndarray, axis: np.ndarray, radius: float,
                       tol: float) -> tuple[np.ndarray, float, float]:
    """Least-squares cylinder with a fixed ``axis``: (point on axis, radius, rms)."""
    e1, e2 = _basis(axis)
    base = point - (point @ axis) * axis

    def residual(x: np.ndarray) -> np.ndarray:
        return _radial(points, base + x[0] * e1 + x[1] * e2, axis) - x[2]

    def jacobian(x: np.ndarray) -> np.ndarray:
        d = points - (base + x[0] * e1 + x[1] * e2)
        u = d - np.outer(d @ axis, axis)
        u /= np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
        return np.column_stack([-(u @ e1), -(u @ e2), -np.ones(len(points))])

    res = least_squares(residual, np.array([0.0, 0.0, radius]), jac=jacobian, loss="soft_l1",
                        f_scale=max(tol, 1e-6), x_scale="jac", max_nfev=200)
    rms = float(np.sqrt(np.mean(residual(res.x) ** 2)))
    return base + res.x[0] * e1 + res.x[1] * e2, float(abs(res.x[2])), rms


def coverage_deg(data: SurfaceData, faces: np.ndarray, point: np.ndarray,
                 axis: np.ndarray) -> float:
    """The arc (degrees) around the axis that the faces' vertices span (360 - largest gap)."""
    e1, e2 = _basis(axis)
    d = _vertices(data, faces) - point
    ang = np.sort(np.arctan2(d @ e2, d @ e1))
    if len(ang) < 2:
        return 0.0
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    return float(np.degrees(2 * np.pi - gaps.max()))


# --- planes -----------------------------------------------------------------------


def plane_mask(data: SurfaceData, point: np.ndarray, normal: np.ndarray, tol: float,
               cos_tol: float, subset: np.ndarray | None = None) -> np.ndarray:
    """(m,) bool: faces (of ``subset`` if given) within ``tol`` of the plane whose
    normals fit."""
    if subset is None:
        dist = np.abs((data.tri.reshape(-1, 3) - point) @ normal).reshape(-1, 3)
        return np.all(dist <= tol, axis=1) & (data.smooth_normals @ normal >= cos_tol)
    dist = np.abs((data.tri[subset].reshape(-1, 3) - point) @ normal).reshape(-1, 3)
    ok = np.all(dist <= tol, axis=1) & (data.smooth_normals[subset] @ normal >= cos_tol)
    out = np.zeros(len(data.centroids), bool)
    out[subset[ok]] = True
    return out


def search_plane(data: SurfaceData, free: np.ndarray, rng: np.random.Generator, *,
                 n_candidates: int, tol: float, cos_tol: float) -> PlaneFit | None:
    """The largest connected plane region among ``n_candidates`` seeds in ``free``."""
    idx = np.flatnonzero(free)
    if len(idx) == 0:
        return None
    best: tuple[float, PlaneFit] | None = None
    p = data.areas[idx] / data.areas[idx].sum()
    for seed in rng.choice(idx, size=n_candidates, p=p):
        normal = data.normals[seed]
        mask = plane_mask(data, data.centroids[seed], normal, tol, cos_tol, idx)
        region = data.region(mask, int(seed))
        score = float(data.areas[region].sum())
        if len(region) and (best is None or score > best[0]):
            best = (score, PlaneFit(data.centroids[seed], normal, region, np.nan))
    if best is None:
        return None
    fit = best[1]
    for _ in range(2):
        point, normal, rms = fit_plane(_vertices(data, fit.faces), fit.normal)
        mask = plane_mask(data, point, normal, tol, cos_tol, idx)
        seeds = fit.faces[mask[fit.faces]]
        if len(seeds) == 0:
            return None
        fit = PlaneFit(point, normal, _union_regions(data, mask, seeds), rms)
    point, normal, rms = fit_plane(_vertices(data, fit.faces), fit.normal)
    return PlaneFit(point, normal, fit.faces, rms)


def fit_plane(points: np.ndarray, near_normal: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                    float]:
    """Total-least-squares plane of (n, 3) points, normal on ``near_normal``'s side."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2] if vt[2] @ near_normal >= 0 else -vt[2]
    rms = float(np.sqrt(np.mean(((points - centre) @ normal) ** 2)))
    return centre, normal, rms


# --- helpers ----------------------------------------------------------------------


def _basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _radial(points: np.ndarray, point: np.ndarray, axis: np.ndarray) -> np.ndarray:
    d = points - point
    return np.linalg.norm(d - np.outer(d @ axis, axis), axis=1)


def _vertices(data: SurfaceData, faces: np.ndarray) -> np.ndarray:
    return data.mesh.vertices[np.unique(data.mesh.faces[faces])]


def _union_regions(data: SurfaceData, mask: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Faces of ``mask`` connected to ``seeds`` by shared edges or by centroids closer
    than ``GROW_GAP_EDGES`` median edges (a staircase region has single-facet gaps)."""
    taken = np.zeros(len(mask), bool)
    for s in seeds:
        if not taken[s]:
            taken[data.region(mask, int(s))] = True
    frontier = np.flatnonzero(taken)
    gap = GROW_GAP_EDGES * data.median_edge
    while len(frontier):
        # the free faces with a frontier centroid within the gap (asked from the free side:
        # the ball lists around every frontier face held 150M entries on a CAD box's slivers)
        free = np.flatnonzero(mask & ~taken)
        if not len(free):
            break
        d, _ = cKDTree(data.centroids[frontier]).query(
            data.centroids[free], k=1, distance_upper_bound=gap * (1.0 + 1e-9))
        cand = free[d <= gap]
        grown = np.zeros(len(mask), bool)
        for s in cand:
            if not taken[s] and not grown[s]:
                grown[data.region(mask & ~taken, int(s))] = True
        taken |= grown
        frontier = np.flatnonzero(grown)
    return np.flatnonzero(taken)


def _seed_weights(data: SurfaceData, free: np.ndarray) -> np.ndarray | None:
    """Seed probabilities: free faces, curved ones (normal turning to neighbours) favoured."""
    if not free.any():
        return None
    ns = data.smooth_normals
    nb_mean = np.zeros_like(ns)
    counts = np.diff(data.indptr)
    rows = np.repeat(np.arange(len(ns)), counts)
    np.add.at(nb_mean, rows, ns[data.indices])
    nb_mean /= np.maximum(counts, 1)[:, None]
    turn = 1.0 - np.clip(np.einsum("ij,ij->i", ns, nb_mean), -1.0, 1.0)
    w = (0.02 + np.minimum(turn / max(np.percentile(turn, 90), 1e-12), 1.0)) * free
    return w / w.sum()


def _face_adjacency(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR (indptr, indices) of faces sharing an edge."""
    m = len(faces)
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(m), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    a, b = o[:-1][same], o[1:][same]
    src, dst = np.r_[a, b], np.r_[b, a]
    order = np.argsort(src, kind="stable")
    indptr = np.zeros(m + 1, np.int64)
    np.add.at(indptr, src + 1, 1)
    return np.cumsum(indptr), dst[order].astype(np.int64)


def _smooth(normals: np.ndarray, areas: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
            passes: int) -> np.ndarray:
    """Neighbour averaging that does not cross feature edges (> FEATURE_ANGLE_DEG)."""
    counts = np.diff(indptr)
    rows = np.repeat(np.arange(len(normals)), counts)
    keep = np.einsum("ij,ij->i", normals[rows], normals[indices]) >= np.cos(
        np.radians(FEATURE_ANGLE_DEG))
    rows, cols = rows[keep], indices[keep]
    out = normals.copy()
    for _ in range(passes):
        acc = out * areas[:, None]
        np.add.at(acc, rows, out[cols] * areas[cols, None])
        out = acc / np.maximum(np.linalg.norm(acc, axis=1), 1e-300)[:, None]
    return out


def _lattice_fraction(normals: np.ndarray, areas: np.ndarray) -> float:
    """Fraction of faces (by count: a CAD-like prism has few large axis-aligned faces)
    whose normal is a lattice direction (axis, face or body diagonal): ~1 on a voxel
    staircase or marching cubes of a binary grid."""
    a = np.abs(normals)
    nz = a > 0.05
    k = np.maximum(nz.sum(axis=1), 1)
    lattice = np.all(~nz | (np.abs(a - 1.0 / np.sqrt(k)[:, None]) < 0.02), axis=1)
    return float(lattice.mean()) if len(lattice) else 0.0


def _smooth_within(centroids: np.ndarray, normals: np.ndarray, areas: np.ndarray,
                   radius: float) -> np.ndarray:
    """Area-weighted mean normal of the faces within ``radius`` (same side only)."""
    tree = cKDTree(centroids)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    same = np.einsum("ij,ij->i", normals[i], normals[j]) > -0.2
    i, j = i[same], j[same]
    acc = normals * areas[:, None]
    np.add.at(acc, i, normals[j] * areas[j, None])
    return acc / np.maximum(np.linalg.norm(acc, axis=1), 1e-300)[:, None]


@nb.njit(cache=True)
def _grow(indptr: np.ndarray, indices: np.ndarray, mask: np.ndarray, seed: int) -> np.ndarray:
    seen = np.zeros(len(mask), np.bool_)
    stack = np.empty(len(mask), np.int64)
    out = np.empty(len(mask), np.int64)
    top, n = 0, 0
    stack[0] = seed
    top = 1
    seen[seed] = True
    while top > 0:
        top -= 1
        f = stack[top]
        out[n] = f
        n += 1
        for k in range(indptr[f], indptr[f + 1]):
            g = indices[k]
            if mask[g] and not seen[g]:
                seen[g] = True
                stack[top] = g
                top += 1
    return np.sort(out[:n])

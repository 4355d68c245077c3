"""One thickened B-spline sheet: mid-surface fit, top/bottom at mid ± r·n, trimmed to the outline.

Seed paper, strategy 1 (automated): the sheet's medial points give a height
field w(u, v) over their principal plane and the ball radii a thickness field
r(u, v); both are least-squares bicubic splines (``LSQBivariateSpline``, knots
every ``KNOT_SPACING_FRACTION`` of the outline's size) — smooth by
construction. Top and bottom are B-spline surfaces through mid ± r·n_mid on a
grid (``GeomAPI_PointsToBSplineSurface``); with four ruled side faces between
their boundary iso-curves they are sewn into a slab, which is then cut to the
part's outline (the boundary of its upward-facing faces, projected and
simplified) by a prism (``BRepAlgoAPI_Common``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from OCP.BRepAlgoAPI import BRepAlgoAPI_Common
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakePolygon,
    BRepBuilderAPI_MakeSolid,
    BRepBuilderAPI_Sewing,
)
from OCP.BRepFill import BRepFill
from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
from OCP.GeomAPI import GeomAPI_PointsToBSplineSurface
from OCP.gp import gp_Pnt, gp_Vec
from OCP.OCP.collections import Array2_gp_Pnt as TColgp_Array2OfPnt
from OCP.TopAbs import TopAbs_SHELL
from OCP.TopExp import TopExp_Explorer
from OCP.TopoDS import TopoDS
from scipy.interpolate import LSQBivariateSpline

from ..errors import ReconstructionFailed
from ..mesh import Mesh

__all__ = ["Frame", "sheet_frame", "outline_loops", "thick_sheet"]

#: Interior spline knots about every this fraction of the outline's larger side.
KNOT_SPACING_FRACTION = 0.2
#: Grid of the top/bottom B-spline interpolation (points per side, larger side).
SURFACE_GRID = 24
#: The slab extends this fraction of the outline size beyond it (trimmed by the prism).
SLAB_MARGIN_FRACTION = 0.03
#: Outline simplification (Douglas-Peucker) tolerance, fraction of the bbox diagonal.
OUTLINE_TOLERANCE_FRACTION = 0.004
#: Radius samples more than this fraction below the thickness fit are left out of it.
RADIUS_LOW_OUTLIER = 0.05
RADIUS_REFITS = 5
#: Faces whose normal is within acos(this) of the sheet normal form the footprint.
UP_FACING_COS = 0.3
#: Footprint loops smaller than this fraction of the outer loop's area are dropped.
MIN_LOOP_AREA_FRACTION = 1e-3
#: Sewing tolerance of the slab faces (mm).
SLAB_SEWING_MM = 1e-3


@dataclass(frozen=True)
class Frame:
    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    n: np.ndarray

    def uvw(self, p: np.ndarray) -> np.ndarray:
        d = p - self.origin
        return np.column_stack([d @ self.e1, d @ self.e2, d @ self.n])

    def xyz(self, u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        return (self.origin + u[..., None] * self.e1 + v[..., None] * self.e2
                + w[..., None] * self.n)


def sheet_frame(centers: np.ndarray) -> Frame:
    """Principal frame of the sheet's medial points (n: least-variance direction)."""
    origin = centers.mean(axis=0)
    _, _, vt = np.linalg.svd(centers - origin, full_matrices=False)
    e1, e2 = vt[0], vt[1]
    n = np.cross(e1, e2)
    return Frame(origin, e1, e2, n / np.linalg.norm(n))


def outline_loops(mesh: Mesh, frame: Frame, tol_mm: float) -> tuple[list[np.ndarray], float]:
    """Closed (k, 2) uv loops of the part's footprint, outer first, and the ratio
    (projected area of the up-facing faces) / (footprint area): ~1 for a thickened
    height field, larger where the surface folds over itself."""
    tri = mesh.triangles
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]
    projected = 0.5 * float((cross @ frame.n).clip(min=0).sum())
    # Near-vertical faces (sides, hole walls) are left out of the up-facing region: their
    # slight tilts made tiny loops that the prism then cut as holes.
    up = unit @ frame.n > UP_FACING_COS
    loops = _boundary_loops(mesh.faces[up])
    uv = frame.uvw(mesh.vertices)[:, :2]
    rings = [_simplify(uv[lp], tol_mm) for lp in loops if len(lp) >= 3]
    rings = [r for r in rings if len(r) >= 3]
    if not rings:
        raise ReconstructionFailed("The part has no footprint over its mid-plane.")
    outer = max(abs(_signed_area(r)) for r in rings)
    rings = [r for r in rings if abs(_signed_area(r)) >= MIN_LOOP_AREA_FRACTION * outer]
    areas = [_signed_area(r) for r in rings]
    order = np.argsort(-np.abs(areas))
    rings = [rings[i] if areas[i] > 0 else rings[i][::-1] for i in order]
    footprint = abs(areas[order[0]]) - sum(abs(areas[i]) for i in order[1:])
    if footprint <= 1e-3 * abs(areas[order[0]]):
        raise ReconstructionFailed("not sheet-like: the part has no footprint over the "
                                   "sheet's plane (its outline loops cancel).")
    return rings, projected / footprint


def thick_sheet(centers: np.ndarray, radii: np.ndarray, frame: Frame,
                outline: list[np.ndarray]) -> object:
    """The solid: B-spline top/bottom at mid ± r·n over the outline (outer + holes)."""
    uvw = frame.uvw(centers)
    lo, hi = outline[0].min(axis=0), outline[0].max(axis=0)
    size = float(max(hi - lo))
    margin = SLAB_MARGIN_FRACTION * size
    lo, hi = lo - margin, hi + margin
    w_fit = _lsq_spline(uvw[:, 0], uvw[:, 1], uvw[:, 2], lo, hi, size)
    r_fit = _lsq_spline(uvw[:, 0], uvw[:, 1], radii, lo, hi, size)
    for _ in range(RADIUS_REFITS):
        # Balls near the sheet's rim and at junction feet are smaller than the wall's
        # half thickness: refit without the points well below the fit.
        keep = radii >= (1.0 - RADIUS_LOW_OUTLIER) * r_fit.ev(uvw[:, 0], uvw[:, 1])
        if keep.sum() < 16 or keep.all():
            break
        r_fit = _lsq_spline(uvw[keep, 0], uvw[keep, 1], radii[keep], lo, hi, size)
    nu = max(6, int(SURFACE_GRID * (hi[0] - lo[0]) / size))
    nv = max(6, int(SURFACE_GRID * (hi[1] - lo[1]) / size))
    u, v = np.meshgrid(np.linspace(lo[0], hi[0], nu), np.linspace(lo[1], hi[1], nv),
                       indexing="ij")
    w = w_fit.ev(u, v)
    r = np.maximum(r_fit.ev(u, v), 1e-3)
    wu, wv = w_fit.ev(u, v, dx=1), w_fit.ev(u, v, dy=1)
    normal = (frame.n - wu[..., None] * frame.e1 - wv[..., None] * frame.e2)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    mid = frame.xyz(u, v, w)
    top = _bspline(mid + r[..., None] * normal)
    bottom = _bspline(mid - r[..., None] * normal)
    slab = _slab(top, bottom)
    depth = float(np.abs(w).max() + r.max()) * 2 + size
    return _cut_to_outline(slab, frame, outline, depth)


def _lsq_spline(x: np.ndarray, y: np.ndarray, z: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                size: float) -> LSQBivariateSpline:
    spacing = KNOT_SPACING_FRACTION * size
    tx = np.linspace(lo[0], hi[0], max(2, int((hi[0] - lo[0]) / spacing) + 1))[1:-1]
    ty = np.linspace(lo[1], hi[1], max(2, int((hi[1] - lo[1]) / spacing) + 1))[1:-1]
    try:
        return LSQBivariateSpline(x, y, z, tx, ty, bbox=[lo[0], hi[0], lo[1], hi[1]],
                                  kx=3, ky=3)
    except ValueError as exc:
        raise ReconstructionFailed(f"The sheet's spline fit failed: {exc}") from exc


def _bspline(grid: np.ndarray):  # noqa: ANN202
    nu, nv = grid.shape[:2]
    arr = TColgp_Array2OfPnt(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            arr.SetValue(i + 1, j + 1, gp_Pnt(*map(float, grid[i, j])))
    fit = GeomAPI_PointsToBSplineSurface()
    fit.Interpolate(arr)
    if not fit.IsDone():
        raise ReconstructionFailed("B-spline interpolation of a sheet surface failed.")
    return fit.Surface()


def _slab(top, bottom):  # noqa: ANN001, ANN202
    """Top, bottom and four ruled sides between their boundary iso-curves, sewn, a solid."""
    sewing = BRepBuilderAPI_Sewing(SLAB_SEWING_MM)
    for surf in (top, bottom):
        sewing.Add(BRepBuilderAPI_MakeFace(surf, 1e-6).Face())
    for iso in ("U0", "U1", "V0", "V1"):
        edges = []
        for surf in (top, bottom):
            a, b, c, d = surf.Bounds()
            curve = {"U0": surf.UIso(a), "U1": surf.UIso(b),
                     "V0": surf.VIso(c), "V1": surf.VIso(d)}[iso]
            edges.append(BRepBuilderAPI_MakeEdge(curve).Edge())
        sewing.Add(BRepFill.Face_s(edges[0], edges[1]))
    sewing.Perform()
    exp = TopExp_Explorer(sewing.SewedShape(), TopAbs_SHELL)
    if not exp.More():
        raise ReconstructionFailed("Sewing the sheet's faces gave no shell.")
    maker = BRepBuilderAPI_MakeSolid(TopoDS.Shell(exp.Current()))
    if not maker.IsDone():
        raise ReconstructionFailed("The sheet's shell did not make a solid.")
    from ..brep import fix_orientation

    return fix_orientation(maker.Solid())


def _cut_to_outline(slab, frame: Frame, outline: list[np.ndarray], depth: float):  # noqa: ANN001, ANN202
    base = -0.5 * depth
    wires = []
    for ring in outline:
        poly = BRepBuilderAPI_MakePolygon()
        for p in frame.xyz(ring[:, 0], ring[:, 1], np.full(len(ring), base)):
            poly.Add(gp_Pnt(*map(float, p)))
        poly.Close()
        wires.append(poly.Wire())
    face_maker = BRepBuilderAPI_MakeFace(wires[0], True)
    for hole in wires[1:]:
        face_maker.Add(TopoDS.Wire(hole.Reversed()))
    if not face_maker.IsDone():
        raise ReconstructionFailed("The sheet's outline did not make a planar face.")
    prism = BRepPrimAPI_MakePrism(face_maker.Face(), gp_Vec(*map(float, frame.n * depth))).Shape()
    common = BRepAlgoAPI_Common(slab, prism)
    common.Build()
    if not common.IsDone() or common.Shape().IsNull():
        raise ReconstructionFailed("Trimming the sheet to its outline failed.")
    return common.Shape()


def _boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    directed = edges[counts[inverse.ravel()] == 1]
    nxt: dict[int, list[int]] = {}
    for a, b in directed.tolist():
        nxt.setdefault(a, []).append(b)
    loops = []
    while nxt:
        start = next(iter(nxt))
        chain, cur = [start], start
        while cur in nxt:
            b = nxt[cur].pop()
            if not nxt[cur]:
                del nxt[cur]
            if b == start:
                break
            chain.append(b)
            cur = b
        loops.append(np.asarray(chain, np.int64))
    return loops


def _simplify(ring: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker on a closed ring (split at its two farthest-apart points)."""
    if len(ring) < 4:
        return ring
    i = 0
    j = int(np.argmax(np.linalg.norm(ring - ring[i], axis=1)))
    a = _dp(ring[i:j + 1], tol)
    b = _dp(np.r_[ring[j:], ring[:1]], tol)
    return np.r_[a[:-1], b[:-1]]


def _dp(pts: np.ndarray, tol: float) -> np.ndarray:
    if len(pts) < 3:
        return pts
    a, b = pts[0], pts[-1]
    ab = b - a
    length = np.linalg.norm(ab)
    if length < 1e-12:
        d = np.linalg.norm(pts - a, axis=1)
    else:
        d = np.abs(ab[0] * (pts[:, 1] - a[1]) - ab[1] * (pts[:, 0] - a[0])) / length
    k = int(np.argmax(d))
    if d[k] <= tol:
        return np.array([a, b])
    return np.r_[_dp(pts[:k + 1], tol)[:-1], _dp(pts[k:], tol)]


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

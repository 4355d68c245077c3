"""B-spline geometry (OCP): patches through point grids sewn into solids, lofts.

Polygonal's patches and analytical's strut sweeps are built here, so that the strategies
hand arrays to the kernel and get checked shapes back.

Patches: one tensor-product cubic B-spline per patch, interpolated through its grid of

limit points with ``GeomAPI_PointsToBSplineSurface.Interpolate`` and
``Approx_IsoParametric`` parameters: the parameters then depend only on the
grid indices, so two patches with the same boundary points have the same
boundary curve and the sewing joins them exactly (DESIGN §5). At a T-junction
of the layout the longer side is a different interpolant through the same
points; ``BRepBuilderAPI_Sewing`` (cutting mode) splits it there within the
sewing tolerance.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from OCP.BRep import BRep_Builder
from OCP.BRepAdaptor import BRepAdaptor_Curve
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakePolygon,
    BRepBuilderAPI_MakeSolid,
    BRepBuilderAPI_MakeVertex,
    BRepBuilderAPI_MakeWire,
    BRepBuilderAPI_Sewing,
)
from OCP.BRepFill import BRepFill
from OCP.BRepOffsetAPI import BRepOffsetAPI_ThruSections
from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
from OCP.Geom import Geom_BSplineSurface
from OCP.Geom2d import Geom2d_Line
from OCP.GeomAPI import GeomAPI_PointsToBSplineSurface
from OCP.gp import gp_Ax2, gp_Circ, gp_Dir, gp_Dir2d, gp_Pnt, gp_Pnt2d, gp_Vec
from OCP.OCP.collections import Array1_double as TColStd_Array1OfReal
from OCP.OCP.collections import Array1_int as TColStd_Array1OfInteger
from OCP.OCP.collections import Array2_gp_Pnt as TColgp_Array2OfPnt
from OCP.ShapeFix import ShapeFix_Shell
from OCP.TopAbs import TopAbs_SHELL
from OCP.TopExp import TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import (
    TopoDS,
    TopoDS_Face,
    TopoDS_Shape,
    TopoDS_Solid,
    TopoDS_Vertex,
    TopoDS_Wire,
)

from pipeline.errors import ReconstructionFailed
from pipeline.kernels.occ import fix_orientation, shape_volume

__all__ = ["bspline_face", "sew_solid", "FreeEdges", "loft_through_circles", "interpolated_surface",
           "slab_between", "prism_of_rings"]


def bspline_face(grid: np.ndarray, k: int,
                 breaks: list[list[int]] | None = None) -> TopoDS_Face:
    """A face on the cubic B-spline interpolating ``grid`` (nu, nv, 3) mm, ``k`` samples per quad.

    breaks : per side (0: j = 0, i rising; 1: i = nu−1, j rising; 2: j = nv−1, i falling;
        3: i = 0, j falling) the sample indices, strictly inside the side, where the
        boundary is split into separate edges (T-junctions of the layout), so that
        every edge meets exactly one edge of the neighbouring patch. None: natural bounds.
    """
    surface = _interpolate(grid, k)
    if breaks is None:
        maker = BRepBuilderAPI_MakeFace(surface, 1e-7)
        if not maker.IsDone():
            raise ReconstructionFailed("Could not make a face on an interpolated B-spline patch.")
        return maker.Face()
    return _split_face(surface, grid.shape[:2], breaks)


def _split_face(surface, shape: tuple[int, int], breaks: list[list[int]]) -> TopoDS_Face:
    """The patch face bounded by iso-parametric edges split at ``breaks``.

    Each edge's 3D curve is the exact iso curve of the surface (``UIso``/``VIso``, no
    approximation) and its p-curve the matching straight line, both parameterised
    by the running surface parameter, so the edge is same-parameter by construction.
    """
    nu, nv = shape
    u0, u1, v0, v1 = surface.Bounds()
    us = [u0 + (u1 - u0) * i / (nu - 1) for i in range(nu)]
    vs = [v0 + (v1 - v0) * j / (nv - 1) for j in range(nv)]
    # (fixed-parameter axis, fixed index, running indices in traversal order)
    sides = [("v", 0, [0, *breaks[0], nu - 1]), ("u", nu - 1, [0, *breaks[1], nv - 1]),
             ("v", nv - 1, [nu - 1, *breaks[2], 0]), ("u", 0, [nv - 1, *breaks[3], 0])]
    builder = BRep_Builder()
    corner: dict[tuple[int, int], TopoDS_Vertex] = {}

    def vertex(i: int, j: int) -> TopoDS_Vertex:
        if (i, j) not in corner:
            corner[(i, j)] = BRepBuilderAPI_MakeVertex(surface.Value(us[i], vs[j])).Vertex()
        return corner[(i, j)]

    wire = TopoDS_Wire()
    builder.MakeWire(wire)
    for axis, fixed, run in sides:
        for a, b in zip(run[:-1], run[1:], strict=True):
            lo, hi = min(a, b), max(a, b)
            if axis == "v":  # v fixed, u runs
                curve, t0, t1 = surface.VIso(vs[fixed]), us[lo], us[hi]
                line = Geom2d_Line(gp_Pnt2d(0.0, vs[fixed]), gp_Dir2d(1.0, 0.0))
                v_lo, v_hi = vertex(lo, fixed), vertex(hi, fixed)
            else:  # u fixed, v runs
                curve, t0, t1 = surface.UIso(us[fixed]), vs[lo], vs[hi]
                line = Geom2d_Line(gp_Pnt2d(us[fixed], 0.0), gp_Dir2d(0.0, 1.0))
                v_lo, v_hi = vertex(fixed, lo), vertex(fixed, hi)
            maker = BRepBuilderAPI_MakeEdge(curve, v_lo, v_hi, t0, t1)
            if not maker.IsDone():
                raise ReconstructionFailed("Could not make a patch boundary edge.")
            edge = maker.Edge()
            builder.UpdateEdge(edge, line, surface, TopLoc_Location(), 1e-7)
            builder.Add(wire, edge if a < b else edge.Reversed())
    wire.Closed(True)
    face = TopoDS_Face()
    builder.MakeFace(face, surface, 1e-7)
    builder.Add(face, wire)
    return face


def _interpolate(grid: np.ndarray, k: int):  # noqa: ANN202 - Geom_BSplineSurface
    """Tensor-product B-spline interpolating ``grid`` with a C0 knot line every ``k`` samples.

    Each quad of the layout spans k samples per direction; the knot vector is the
    concatenation of one clamped interpolation knot vector per quad (interior
    knots of multiplicity = degree), so the interpolation decouples per quad and
    the boundary curve over every quad edge depends on that edge's k + 1 points
    alone: neighbouring patches share their boundary exactly, also at the
    T-junctions of the layout (where ``GeomAPI_PointsToBSplineSurface.Interpolate``
    left gaps of up to 2 mm between patches over the same points). The surface is
    C0 across quad lines in the basis; the limit points it passes through lie on a
    smooth surface, so the kinks are small.
    """
    nu, nv = grid.shape[:2]
    (ku, du, bu), (kv, dv, bv) = _basis(nu, k), _basis(nv, k)
    poles = np.linalg.solve(bu, grid.reshape(nu, -1)).reshape(nu, nv, 3)
    poles = np.linalg.solve(bv, poles.transpose(1, 0, 2).reshape(nv, -1))
    poles = poles.reshape(nv, nu, 3).transpose(1, 0, 2)
    arr = TColgp_Array2OfPnt(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            x, y, z = poles[i, j]
            arr.SetValue(i + 1, j + 1, gp_Pnt(float(x), float(y), float(z)))
    uk, um = _knots(ku)
    vk, vm = _knots(kv)
    return Geom_BSplineSurface(arr, uk, vk, um, vm, du, dv, False, False)


def _basis(n: int, k: int) -> tuple[np.ndarray, int, np.ndarray]:
    """Knot vector, degree and (n, n) collocation matrix at the parameters i / (n − 1)
    for ``(n − 1) / k`` quads of ``k`` samples each (see :func:`_interpolate`)."""
    from scipy.interpolate import BSpline

    degree = min(3, k)
    n_quads = (n - 1) // k
    t = np.linspace(0.0, 1.0, n)
    local = np.linspace(0.0, 1.0, k + 1)
    inner = [float(np.mean(local[j + 1:j + degree + 1])) for j in range(k - degree)]
    knots = [0.0] * (degree + 1)
    for q in range(n_quads):
        knots += [(q + x) / n_quads for x in inner]
        knots += [(q + 1) / n_quads] * (degree if q < n_quads - 1 else degree + 1)
    knots_arr = np.asarray(knots)
    matrix = BSpline.design_matrix(t, knots_arr, degree).toarray()
    return knots_arr, degree, matrix


def _knots(knots: np.ndarray):  # noqa: ANN202 - (TColStd_Array1OfReal, ..._Integer)
    values, mults = np.unique(np.round(knots, 12), return_counts=True)
    k = TColStd_Array1OfReal(1, len(values))
    m = TColStd_Array1OfInteger(1, len(values))
    for i, (v, c) in enumerate(zip(values, mults, strict=True)):
        k.SetValue(i + 1, float(v))
        m.SetValue(i + 1, int(c))
    return k, m


class FreeEdges(ReconstructionFailed):
    """Sewing left free edges: ``shell`` is the index of the shell in ``sew_solid``'s
    list, ``midpoints`` (n, 3) mm the middle of each free edge (for an in-place repair
    of the faces there)."""

    def __init__(self, message: str, *, shell: int, midpoints: np.ndarray) -> None:
        super().__init__(message)
        self.shell = shell
        self.midpoints = midpoints


def sew_solid(shell_faces: list[list[TopoDS_Face]], tolerance_mm: float, *,
              retry_tolerance_mm: float | None = None) -> TopoDS_Solid:
    """One solid from the faces of its shells (outer first, then cavities), mm.

    Each shell is sewn on its own (cutting mode splits edges at T-junctions); the
    outer shell is oriented outward and every cavity shell inward. A shell that
    sewing leaves with free edges is sewn again at ``retry_tolerance_mm`` (if
    given); free edges after that raise :class:`FreeEdges` here, before the
    candidate reaches the (much dearer) judge, whose no-free-edges gate it would fail.
    """
    builder = BRep_Builder()
    solid = TopoDS_Solid()
    builder.MakeSolid(solid)
    for k, faces in enumerate(shell_faces):
        try:
            shell = _sew_shell(faces, tolerance_mm, retry_tolerance_mm)
        except FreeEdges as exc:
            exc.shell = k
            raise
        probe = TopoDS_Solid()
        builder.MakeSolid(probe)
        builder.Add(probe, shell)
        outward = shape_volume(probe) > 0
        if outward != (k == 0):
            shell = shell.Reversed()
        builder.Add(solid, shell)
    return solid


def _sew_shell(faces: list[TopoDS_Face], tolerance_mm: float,
               retry_tolerance_mm: float | None = None) -> TopoDS_Shape:
    tolerances = [tolerance_mm]
    if retry_tolerance_mm is not None and retry_tolerance_mm > tolerance_mm:
        tolerances.append(retry_tolerance_mm)
    for tolerance in tolerances:
        sewing = BRepBuilderAPI_Sewing(tolerance, True, True, True, False)
        for face in faces:
            sewing.Add(face)
        sewing.Perform()
        n_free = sewing.NbFreeEdges()
        if n_free == 0:
            break
    if n_free:
        midpoints = []
        for i in range(1, n_free + 1):
            curve = BRepAdaptor_Curve(sewing.FreeEdge(i))
            p = curve.Value(0.5 * (curve.FirstParameter() + curve.LastParameter()))
            midpoints.append((p.X(), p.Y(), p.Z()))
        raise FreeEdges(f"Sewing {len(faces)} patches left {n_free} free edges "
                        f"(tolerance {tolerance:.3g} mm).", shell=-1,
                        midpoints=np.array(midpoints).reshape(-1, 3))
    sewed = sewing.SewedShape()
    exp = TopExp_Explorer(sewed, TopAbs_SHELL)
    shells = []
    while exp.More():
        shells.append(TopoDS.Shell(exp.Current()))
        exp.Next()
    if len(shells) != 1:
        raise ReconstructionFailed(f"Sewing {len(faces)} patches gave {len(shells)} shells, "
                                   "not one.")
    fix = ShapeFix_Shell(shells[0])
    fix.Perform()
    return fix.Shell()


def loft_through_circles(centers: np.ndarray, directions: np.ndarray,
                         radii: np.ndarray) -> TopoDS_Shape:
    """A smooth solid loft (``BRepOffsetAPI_ThruSections``) through circles of ``radii``
    (k,) mm centred at ``centers`` (k, 3) mm, square to unit ``directions`` (k, 3).

    Raises
    ------
    ReconstructionFailed
        If OCC does not build the loft.
    """
    loft = BRepOffsetAPI_ThruSections(True, False, 1e-6)
    loft.CheckCompatibility(False)
    for p, t, radius in zip(centers, directions, radii, strict=True):
        circle = gp_Circ(gp_Ax2(gp_Pnt(*map(float, p)), gp_Dir(*map(float, t))), float(radius))
        edge = BRepBuilderAPI_MakeEdge(circle)
        if not edge.IsDone():
            raise ReconstructionFailed(f"A loft section (circle r = {radius:.3g} mm) failed.")
        wire = BRepBuilderAPI_MakeWire(edge.Edge())
        if not wire.IsDone():
            raise ReconstructionFailed("A loft section's wire failed.")
        loft.AddWire(wire.Wire())
    loft.Build()
    if not loft.IsDone() or loft.Shape().IsNull():
        raise ReconstructionFailed("The loft through the circles failed.")
    return loft.Shape()


def interpolated_surface(grid: np.ndarray) -> Any:
    """The B-spline surface (``Geom_BSplineSurface``) interpolating ``grid`` (nu, nv, 3)
    mm with OCC's default parametrisation (``GeomAPI_PointsToBSplineSurface``)."""
    nu, nv = grid.shape[:2]
    arr = TColgp_Array2OfPnt(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            arr.SetValue(i + 1, j + 1, gp_Pnt(*map(float, grid[i, j])))
    fit = GeomAPI_PointsToBSplineSurface()
    fit.Interpolate(arr)
    if not fit.IsDone():
        raise ReconstructionFailed("B-spline interpolation of a surface failed.")
    return fit.Surface()


def slab_between(top: Any, bottom: Any, *, sewing_mm: float) -> TopoDS_Shape:
    """The solid between two B-spline surfaces over the same (u, v) rectangle: both
    faces and four ruled sides between their boundary iso-curves, sewn within
    ``sewing_mm``, outward."""
    sewing = BRepBuilderAPI_Sewing(sewing_mm)
    for surf in (top, bottom):
        face = BRepBuilderAPI_MakeFace(surf, 1e-6)
        if not face.IsDone():
            raise ReconstructionFailed("A slab surface did not make a face.")
        sewing.Add(face.Face())
    for iso in ("U0", "U1", "V0", "V1"):
        edges = []
        for surf in (top, bottom):
            a, b, c, d = surf.Bounds()
            curve = {"U0": surf.UIso(a), "U1": surf.UIso(b),
                     "V0": surf.VIso(c), "V1": surf.VIso(d)}[iso]
            edge = BRepBuilderAPI_MakeEdge(curve)
            if not edge.IsDone():
                raise ReconstructionFailed("A slab side's boundary curve did not make an edge.")
            edges.append(edge.Edge())
        sewing.Add(BRepFill.Face_s(edges[0], edges[1]))
    sewing.Perform()
    exp = TopExp_Explorer(sewing.SewedShape(), TopAbs_SHELL)
    if not exp.More():
        raise ReconstructionFailed("Sewing the slab's faces gave no shell.")
    maker = BRepBuilderAPI_MakeSolid(TopoDS.Shell(exp.Current()))
    if not maker.IsDone():
        raise ReconstructionFailed("The slab's shell did not make a solid.")
    return fix_orientation(maker.Solid())


def prism_of_rings(rings: list[np.ndarray], extrusion: np.ndarray) -> TopoDS_Shape:
    """The prism swept by the planar face bounded by ``rings`` ((n, 3) mm each, in one
    plane; the first is the outer boundary, the others holes) along ``extrusion`` (mm)."""
    wires = []
    for ring in rings:
        poly = BRepBuilderAPI_MakePolygon()
        for p in ring:
            poly.Add(gp_Pnt(*map(float, p)))
        poly.Close()
        if not poly.IsDone():
            raise ReconstructionFailed("An outline ring did not make a closed polygon.")
        wires.append(poly.Wire())
    face_maker = BRepBuilderAPI_MakeFace(wires[0], True)
    for hole in wires[1:]:
        face_maker.Add(TopoDS.Wire(hole.Reversed()))
    if not face_maker.IsDone():
        raise ReconstructionFailed("The outline did not make a planar face.")
    prism = BRepPrimAPI_MakePrism(face_maker.Face(), gp_Vec(*map(float, extrusion)))
    prism.Build()
    if not prism.IsDone():
        raise ReconstructionFailed("The outline's prism failed.")
    return prism.Shape()

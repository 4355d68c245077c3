"""The quality gates' face-crossing check (pipeline/reconstruct/gates.py with
core/crossings.py and kernels/facecheck.py) on B-spline solids with known answers: a box
whose top face is pushed down through its bottom face passes BRepCheck and is caught;
two overlapping B-spline boxes are caught; the same box unpushed is clean."""

from __future__ import annotations

import numpy as np
from OCP.BRep import BRep_Builder
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakeSolid,
    BRepBuilderAPI_NurbsConvert,
    BRepBuilderAPI_Sewing,
    BRepBuilderAPI_Transform,
)
from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
from OCP.GeomAPI import GeomAPI_PointsToBSplineSurface
from OCP.gp import gp_Pnt, gp_Trsf, gp_Vec
from OCP.OCP.collections import Array2_gp_Pnt as TColgp_Array2OfPnt
from OCP.TopAbs import TopAbs_SHELL
from OCP.TopExp import TopExp_Explorer
from OCP.TopoDS import TopoDS, TopoDS_Compound

from pipeline.core.meshops import merge_vertices
from pipeline.kernels.occ import (
    check_shape,
    fix_orientation,
    read_step,
    shape_faces,
    tessellate,
    tessellate_faces,
    write_step,
)
from pipeline.reconstruct.gates import Judge, face_crossing_gate

N = 9  # grid points a side of every face
DIAG = float(np.sqrt(20.0**2 + 20.0**2 + 10.0**2))  # the box's


def _patch(corner: np.ndarray, du: np.ndarray, dv: np.ndarray, lift: float = 0.0):
    """A B-spline face through an N x N grid over corner + u du + v dv, its interior
    moved by ``lift`` x sin(pi u) sin(pi v) along z."""
    grid = TColgp_Array2OfPnt(1, N, 1, N)
    for i, u in enumerate(np.linspace(0.0, 1.0, N)):
        for j, v in enumerate(np.linspace(0.0, 1.0, N)):
            p = corner + u * du + v * dv
            p = p + np.array([0.0, 0.0, lift * np.sin(np.pi * u) * np.sin(np.pi * v)])
            grid.SetValue(i + 1, j + 1, gp_Pnt(*map(float, p)))
    surface = GeomAPI_PointsToBSplineSurface(grid).Surface()
    return BRepBuilderAPI_MakeFace(surface, 1e-6).Face()


def _box_of_patches(size=(20.0, 20.0, 10.0), top_lift: float = 0.0):
    """A closed box of six B-spline faces; the top one lifted (negative: pushed down)."""
    sx, sy, sz = size
    ex, ey, ez = np.array([sx, 0, 0.0]), np.array([0, sy, 0.0]), np.array([0, 0, sz])
    o = np.zeros(3)
    faces = [_patch(o, ey, ex), _patch(o + ez, ex, ey, top_lift),
             _patch(o, ex, ez), _patch(o + ey, ez, ex),
             _patch(o, ez, ey), _patch(o + ex, ey, ez)]
    sewing = BRepBuilderAPI_Sewing(1e-4)
    for f in faces:
        sewing.Add(f)
    sewing.Perform()
    shell = TopExp_Explorer(sewing.SewedShape(), TopAbs_SHELL)
    return fix_orientation(BRepBuilderAPI_MakeSolid(TopoDS.Shell(shell.Current())).Solid())


def _judge(shape, n_bodies: int = 1) -> Judge:
    """A judge whose reference is the shape's own tessellation (volume, distance hold)."""
    surface = tessellate(shape, 0.01)
    return Judge(merge_vertices(surface.vertices, surface.faces, tolerance_mm=1e-6)[0],
                 n_bodies)


def _crossing_gate(judged) -> dict:
    return next(g for g in judged.gates_as_dicts() if g["name"] == "no_face_crossings")


def test_a_top_face_pushed_through_the_bottom_passes_brepcheck_and_is_caught() -> None:
    pushed = read_step(write_step(_box_of_patches(top_lift=-11.0)))  # top's middle at -1
    assert check_shape(pushed).valid  # BRepCheck does not look
    gate = face_crossing_gate(pushed, *tessellate_faces(pushed, DIAG * 1e-3), diag_mm=DIAG)
    assert not gate.passed and gate.value == 1
    faces = shape_faces(pushed)
    z_mid = [np.mean(np.asarray(tessellate(faces[k], 0.05).vertices)[:, 2])
             for k in gate.detail["crossing_faces"]]
    assert min(z_mid) < 1e-6 < max(z_mid)  # the bottom (z = 0) and the pushed top
    assert gate.detail["crossing_reach_mm"] == np.inf  # they share no edge
    assert gate.detail["n_checked"] == 1


def test_two_overlapping_bspline_boxes_are_caught() -> None:
    box = BRepBuilderAPI_NurbsConvert(BRepPrimAPI_MakeBox(10.0, 10.0, 10.0).Shape(),
                                      True).Shape()
    move = gp_Trsf()
    move.SetTranslation(gp_Vec(5.0, 5.0, 5.0))
    builder, both = BRep_Builder(), TopoDS_Compound()
    builder.MakeCompound(both)
    builder.Add(both, box)
    builder.Add(both, BRepBuilderAPI_Transform(box, move, True).Shape())
    gate = _crossing_gate(_judge(both, n_bodies=2)(both))
    assert not gate["passed"] and gate["detail"]["n_suspect_face_pairs"] >= 6


def test_the_same_box_unpushed_is_clean() -> None:
    flat = _box_of_patches()
    judged = _judge(flat)(flat)
    gate = _crossing_gate(judged)
    assert gate["passed"] and gate["value"] == 0, gate
    assert gate["detail"]["n_checked"] == 0 and gate["detail"]["n_unconfirmed"] == 0
    assert judged.passed, judged.gates_as_dicts()

"""OpenCASCADE (OCP) wrappers: faceted solids, face merging, STEP I/O, checks, tessellation.

Every OCC status is turned into an exception here so that callers never see a
silent failure: ``ReconstructionFailed`` for modelling, ``ExportFailed`` for
STEP I/O. Shapes are OCP ``TopoDS_Shape`` objects and never leave the pipeline.

The faceted solid is built topologically rather than sewn: one ``TopoDS_Vertex``
per mesh vertex, one ``TopoDS_Edge`` per undirected mesh edge, shared by its
two faces with opposite orientations, one planar face per triangle whose plane
normal follows the triangle's winding. A closed, consistently wound input thus
gives a closed shell without any tolerance-based sewing; sewing
(``BRepBuilderAPI_Sewing``) is kept as the fallback. Measured on two 3000-face
corpus parts: 0.42–0.48 s topological vs 1.74–1.87 s sewn, identical volume,
both valid with no free edges.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from OCP.APIHeaderSection import APIHeaderSection_MakeHeader
from OCP.BRep import BRep_Builder, BRep_Tool
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.BRepAlgoAPI import BRepAlgoAPI_Common, BRepAlgoAPI_Cut, BRepAlgoAPI_Fuse
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakePolygon,
    BRepBuilderAPI_MakeVertex,
    BRepBuilderAPI_Sewing,
)
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.BRepGProp import BRepGProp
from OCP.BRepMesh import BRepMesh_IncrementalMesh
from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
from OCP.Geom import Geom_Plane
from OCP.GeomAbs import GeomAbs_SurfaceType
from OCP.gp import gp_Ax2, gp_Ax3, gp_Dir, gp_Pnt
from OCP.GProp import GProp_GProps
from OCP.IFSelect import IFSelect_RetDone
from OCP.Interface import Interface_Static
from OCP.Message import Message, Message_Gravity
from OCP.OCP.collections import (
    IndexedDataMap_TopoDS_Shape_List_TopoDS_Shape_TopTools_ShapeMapHasher as _EdgeFaceMap,
)
from OCP.OCP.collections import List_TopoDS_Shape as TopTools_ListOfShape
from OCP.ShapeUpgrade import ShapeUpgrade_UnifySameDomain
from OCP.STEPControl import STEPControl_AsIs, STEPControl_Reader
from OCP.TCollection import TCollection_HAsciiString
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_REVERSED, TopAbs_SHELL, TopAbs_SOLID
from OCP.TopExp import TopExp, TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import (
    TopoDS,
    TopoDS_Compound,
    TopoDS_Edge,
    TopoDS_Face,
    TopoDS_Shape,
    TopoDS_Shell,
    TopoDS_Solid,
    TopoDS_Wire,
)

from pipeline.core.mesh import Mesh
from pipeline.errors import ExportFailed, ReconstructionFailed
from pipeline.kernels.step import named_document_writer
from pipeline.tolerances import (
    SEWING_TOLERANCE_MM,
    TESSELLATION_ANGULAR_DEFLECTION_RAD,
    UNIFY_ANGULAR_TOLERANCE_RAD,
    UNIFY_LINEAR_TOLERANCE_MM,
    VOLUME_INTEGRATION_EPS,
)

if TYPE_CHECKING:  # only a type here: the OCC children (kernels.edits) start without numba
    from pipeline.core.topology import Body

__all__ = [
    "Shape",
    "BooleanFailed",
    "ShapeCheck",
    "boolean",
    "cylinder_solid",
    "count_solids",
    "faceted_solid",
    "sewn_solid",
    "unify_faces",
    "write_step",
    "read_step",
    "check_shape",
    "shape_volume",
    "tessellate",
    "tessellate_faces",
    "shape_faces",
]

#: The type of every shape the kernels hand out (opaque to the stages).
Shape = TopoDS_Shape

_SURFACE_NAMES = {
    GeomAbs_SurfaceType.GeomAbs_Plane: "plane",
    GeomAbs_SurfaceType.GeomAbs_Cylinder: "cylinder",
    GeomAbs_SurfaceType.GeomAbs_Cone: "cone",
    GeomAbs_SurfaceType.GeomAbs_Sphere: "sphere",
    GeomAbs_SurfaceType.GeomAbs_Torus: "torus",
    GeomAbs_SurfaceType.GeomAbs_BezierSurface: "bezier",
    GeomAbs_SurfaceType.GeomAbs_BSplineSurface: "bspline",
    GeomAbs_SurfaceType.GeomAbs_SurfaceOfRevolution: "revolution",
    GeomAbs_SurfaceType.GeomAbs_SurfaceOfExtrusion: "extrusion",
    GeomAbs_SurfaceType.GeomAbs_OffsetSurface: "offset",
}


@dataclass(frozen=True)
class ShapeCheck:
    """Facts about a shape, as the quality gates need them."""

    valid: bool
    n_solids: int
    n_shells: int
    n_faces: int
    n_free_edges: int
    volume_mm3: float
    faces_by_type: dict[str, int] = field(default_factory=dict)

    @property
    def closed(self) -> bool:
        return self.n_free_edges == 0


# --- building ---------------------------------------------------------------------


def faceted_solid(mesh: Mesh, bodies: Sequence[Body]) -> TopoDS_Shape:
    """One planar face per triangle, one solid per body (cavities as inner shells).

    Parameters
    ----------
    mesh : closed, consistently wound, outward-oriented mesh (mm).
    bodies : bodies of ``mesh`` (see :func:`pipeline.core.topology.split_bodies`).

    Returns
    -------
    The solid, or a compound of solids when there are several bodies.
    """
    builder = BRep_Builder()
    vertices = mesh.vertices
    topo_vertices = [BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, p))).Vertex() for p in vertices]
    edges: dict[tuple[int, int], TopoDS_Edge] = {}

    def edge(a: int, b: int) -> TopoDS_Shape:
        key = (a, b) if a < b else (b, a)
        e = edges.get(key)
        if e is None:
            maker = BRepBuilderAPI_MakeEdge(topo_vertices[key[0]], topo_vertices[key[1]])
            if not maker.IsDone():
                raise ReconstructionFailed(f"Could not make an edge between vertices {key}.")
            e = edges[key] = maker.Edge()
        return e if a < b else e.Reversed()

    def shell(face_ids: np.ndarray) -> TopoDS_Shell:
        sh = TopoDS_Shell()
        builder.MakeShell(sh)
        for f in mesh.faces[face_ids]:
            p = vertices[f]
            normal = np.cross(p[1] - p[0], p[2] - p[0])
            x_dir = p[1] - p[0]
            wire = TopoDS_Wire()
            builder.MakeWire(wire)
            for i in range(3):
                builder.Add(wire, edge(int(f[i]), int(f[(i + 1) % 3])))
            wire.Closed(True)
            plane = Geom_Plane(gp_Ax3(gp_Pnt(*p[0]), gp_Dir(*normal), gp_Dir(*x_dir)))
            face = TopoDS_Face()
            builder.MakeFace(face, plane, 1e-7)
            builder.Add(face, wire)
            builder.Add(sh, face)
        sh.Closed(True)
        return sh

    solids = []
    for body in bodies:
        solid = TopoDS_Solid()
        builder.MakeSolid(solid)
        builder.Add(solid, shell(body.outer))
        for cavity in body.cavities:
            builder.Add(solid, shell(cavity))
        solids.append(solid)
    return as_compound(solids)


def sewn_solid(mesh: Mesh, bodies: Sequence[Body]) -> TopoDS_Shape:
    """Fallback: independent triangle faces sewn with ``BRepBuilderAPI_Sewing`` (a
    triangle too small to make a face of is left out)."""
    builder = BRep_Builder()
    solids = []
    for body in bodies:
        solid = TopoDS_Solid()
        builder.MakeSolid(solid)
        for shell_ids in (body.outer, *body.cavities):
            sewing = BRepBuilderAPI_Sewing(SEWING_TOLERANCE_MM)
            for f in mesh.faces[shell_ids]:
                corners = [gp_Pnt(*map(float, mesh.vertices[i])) for i in f]
                poly = BRepBuilderAPI_MakePolygon(*corners, True)
                face = BRepBuilderAPI_MakeFace(poly.Wire(), True) if poly.IsDone() else None
                if face is None or not face.IsDone():
                    continue  # a collapsed triangle: sewing closes the gap it leaves
                sewing.Add(face.Face())
            sewing.Perform()
            sewed = sewing.SewedShape()
            exp = TopExp_Explorer(sewed, TopAbs_SHELL)
            if not exp.More():
                raise ReconstructionFailed("Sewing the triangles did not produce a shell.")
            builder.Add(solid, TopoDS.Shell(exp.Current()))
        solids.append(solid)
    return as_compound(solids)


def fix_orientation(shape: TopoDS_Shape) -> TopoDS_Shape:
    """Reverse solids whose volume is negative (inside-out)."""
    solids = _solids(shape)
    fixed = [s.Reversed() if shape_volume(s) < 0 else s for s in solids]
    return as_compound(fixed) if fixed else shape


def unify_faces(shape: TopoDS_Shape) -> TopoDS_Shape:
    """Merge coplanar neighbouring faces (``ShapeUpgrade_UnifySameDomain``)."""
    unifier = ShapeUpgrade_UnifySameDomain(shape, True, True, False)
    unifier.SetLinearTolerance(UNIFY_LINEAR_TOLERANCE_MM)
    unifier.SetAngularTolerance(UNIFY_ANGULAR_TOLERANCE_RAD)
    unifier.Build()
    result = unifier.Shape()
    if result.IsNull():
        raise ReconstructionFailed("Merging coplanar faces returned an empty shape.")
    return result


# --- STEP -----------------------------------------------------------------------


#: Write edge p-curves into the STEP? Every face here is planar, where a reader
#: recomputes them exactly; omitting them halves the file (7.0 → 3.1 MB for
#: 3000 faces) and speeds up the re-read, and the round trip stays valid.
STEP_WRITE_PCURVES = False


#: STEP schemas ``write_step`` can write, as ``write.step.schema`` values.
STEP_SCHEMAS = {"AP214": "AP214IS", "AP242": "AP242DIS"}


def write_step(shape: TopoDS_Shape, *, product_name: str = "to2cad_part",
               file_name: str = "model.step", pcurves: bool = STEP_WRITE_PCURVES,
               face_names: Mapping[str, Sequence[Any]] | None = None,
               schema: str = "AP214") -> bytes:
    """STEP bytes of ``shape`` in millimetres, schema ``AP214`` or ``AP242``.

    The product is named ``product_name``; the header's FILE_NAME is ``file_name``,
    author/organisation/originating system say to2cad. ``face_names`` maps a
    name (``bolt_hole_1``) to faces of ``shape``; each face entity is written
    with that name (XCAF sub-shape names, read back by
    :func:`pipeline.kernels.step.read_face_names`). ``pcurves`` writes edge p-curves.
    """
    if schema not in STEP_SCHEMAS:
        raise ExportFailed(f"Unknown STEP schema {schema!r}; use one of {sorted(STEP_SCHEMAS)}.")
    _quiet_occ()
    caf, doc = named_document_writer(shape, product_name, face_names)
    # Interface_Static options take effect only once a writer exists (DESIGN §5).
    for key, value in (("write.step.schema", STEP_SCHEMAS[schema]), ("write.step.unit", "MM"),
                       ("write.step.product.name", product_name)):
        if not Interface_Static.SetCVal_s(key, value):
            raise ExportFailed(f"The STEP writer rejected the option {key}={value}.")
    if not Interface_Static.SetIVal_s("write.surfacecurve.mode", int(pcurves)):
        raise ExportFailed("The STEP writer rejected the option write.surfacecurve.mode.")
    if not caf.Transfer(doc, STEPControl_AsIs):
        raise ExportFailed("The STEP writer could not translate the shape.")
    header = APIHeaderSection_MakeHeader(caf.ChangeWriter().Model())
    header.SetName(TCollection_HAsciiString(file_name))
    header.SetAuthorValue(1, TCollection_HAsciiString("to2cad"))
    header.SetOrganizationValue(1, TCollection_HAsciiString("to2cad"))
    header.SetOriginatingSystem(TCollection_HAsciiString("to2cad (Open CASCADE STEP processor)"))
    header.SetDescriptionValue(1, TCollection_HAsciiString(
        f"{product_name}; schema: {schema}; units: mm"))
    with tempfile.TemporaryDirectory(prefix="to2cad_step_") as tmp:
        path = os.path.join(tmp, "model.step")
        if caf.Write(path) != IFSelect_RetDone:
            raise ExportFailed("Writing the STEP file failed.")
        with open(path, "rb") as fh:
            return fh.read()


def read_step(data: bytes) -> TopoDS_Shape:
    """Shape from STEP bytes (all roots, as one shape)."""
    _quiet_occ()
    with tempfile.TemporaryDirectory(prefix="to2cad_step_") as tmp:
        path = os.path.join(tmp, "model.step")
        with open(path, "wb") as fh:
            fh.write(data)
        reader = STEPControl_Reader()
        if reader.ReadFile(path) != IFSelect_RetDone:
            raise ExportFailed("The STEP file could not be read back.")
        if reader.TransferRoots() == 0:
            raise ExportFailed("The STEP file has no transferable shape.")
        shape = reader.OneShape()
    if shape.IsNull():
        raise ExportFailed("The STEP file read back as an empty shape.")
    return shape


# --- checks ------------------------------------------------------------------------


def check_shape(shape: TopoDS_Shape) -> ShapeCheck:
    """Validity (BRepCheck), solids, shells, faces by type, free edges, volume."""
    faces_by_type: dict[str, int] = {}
    n_faces = 0
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        kind = BRepAdaptor_Surface(TopoDS.Face(exp.Current())).GetType()
        name = _SURFACE_NAMES.get(kind, "other")
        faces_by_type[name] = faces_by_type.get(name, 0) + 1
        n_faces += 1
        exp.Next()
    return ShapeCheck(
        valid=bool(BRepCheck_Analyzer(shape).IsValid()),
        n_solids=len(_solids(shape)),
        n_shells=_count(shape, TopAbs_SHELL),
        n_faces=n_faces,
        n_free_edges=_free_edges(shape),
        volume_mm3=shape_volume(shape),
        faces_by_type=faces_by_type,
    )


def face_area(face: Any) -> float:
    """A face's area in mm² (GProp)."""
    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, props)
    return float(props.Mass())


def shape_volume(shape: TopoDS_Shape, *, eps: float = VOLUME_INTEGRATION_EPS) -> float:
    """Volume in mm^3, negative for an inside-out solid: BRepGProp's adaptive Gauss
    integration to the relative precision ``eps`` per face (the default, non-adaptive
    integration was 0.65 % off on a 51-face B-spline solid, DESIGN §5, and 0.43 % on the
    nacelle hinge's 216 faces)."""
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props, eps)
    return float(props.Mass())


def tessellate(shape: TopoDS_Shape, deflection_mm: float) -> Mesh:
    """Triangulate every face (``BRepMesh_IncrementalMesh``) into one outward-wound Mesh
    (see :func:`tessellate_faces`)."""
    return tessellate_faces(shape, deflection_mm)[0]


def tessellate_faces(shape: TopoDS_Shape, deflection_mm: float) -> tuple[Mesh, np.ndarray]:
    """Every face triangulated (``BRepMesh_IncrementalMesh``) into one outward-wound Mesh,
    and (m,) int64 the face of each triangle (its index in :func:`shape_faces` order).

    Each face has its own vertices (neighbours' copies of an edge's nodes coincide).
    A face BRepMesh leaves without triangles is skipped when its area is below
    ``deflection_mm``² (a boolean's sliver: on the nacelle hinge's 1.25 variant a
    3-edge B-spline face of 0.005 mm² beside a cut hole failed the whole judge); a
    larger one is an ``ExportFailed``.
    """
    mesher = BRepMesh_IncrementalMesh(shape, deflection_mm, False,
                                      TESSELLATION_ANGULAR_DEFLECTION_RAD, True)
    if not mesher.IsDone():
        raise ExportFailed("Tessellating the shape failed.")
    all_vertices, all_faces, labels, offset = [], [], [], 0
    for index, face in enumerate(shape_faces(shape)):
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None:
            area = face_area(face)
            if area < deflection_mm ** 2:
                continue
            raise ExportFailed(f"A face of the shape ({area:.3g} mm²) has no triangulation.")
        trsf = loc.Transformation()
        nodes = np.array([_xyz(tri.Node(i).Transformed(trsf)) for i in range(1, tri.NbNodes() + 1)])
        tris = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)]) - 1
        if face.Orientation() == TopAbs_REVERSED:
            tris = tris[:, ::-1]
        all_vertices.append(nodes)
        all_faces.append(tris + offset)
        labels.append(np.full(len(tris), index, np.int64))
        offset += len(nodes)
    if not all_faces:
        raise ExportFailed("The shape has no faces to tessellate.")
    return Mesh(np.concatenate(all_vertices), np.concatenate(all_faces)), np.concatenate(labels)


def shape_faces(shape: TopoDS_Shape) -> list[TopoDS_Face]:
    """The faces of ``shape`` in explorer order (the order face indices refer to)."""
    faces = []
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        faces.append(TopoDS.Face(exp.Current()))
        exp.Next()
    return faces


# --- helpers -----------------------------------------------------------------------


def _quiet_occ() -> None:
    """Keep OCC's translator statistics off stdout (worker logs are structured)."""
    printers = Message.DefaultMessenger_s().Printers()
    for i in range(1, printers.Size() + 1):
        printers.Value(i).SetTraceLevel(Message_Gravity.Message_Fail)


def _xyz(p: gp_Pnt) -> tuple[float, float, float]:
    return (p.X(), p.Y(), p.Z())


class BooleanFailed(ReconstructionFailed):
    """An OCC boolean reported failure or gave a null shape (code
    ``reconstruction_failed``: the strategy that asked for it loses)."""


def boolean(kind: str, shape: TopoDS_Shape, tool: TopoDS_Shape, *, what: str,
            fuzzy_mm: float = 0.0) -> TopoDS_Shape:
    """``shape`` fused with (``kind="fuse"``), cut by (``"cut"``) or intersected with
    (``"common"``) ``tool``.

    ``fuzzy_mm`` : OCC's fuzzy value (mm; 0 = exact): faces closer than it are treated
    as coincident. ``what`` names the operation in the error.

    Raises
    ------
    BooleanFailed
        If OCC does not report "done" or returns a null shape.
    """
    makers = {"fuse": BRepAlgoAPI_Fuse, "cut": BRepAlgoAPI_Cut, "common": BRepAlgoAPI_Common}
    if kind not in makers:
        raise ValueError(f"boolean kind must be 'fuse', 'cut' or 'common', not {kind!r}")
    op = makers[kind]()
    args, tools = TopTools_ListOfShape(), TopTools_ListOfShape()
    args.Append(shape)
    tools.Append(tool)
    op.SetArguments(args)
    op.SetTools(tools)
    if fuzzy_mm > 0.0:
        op.SetFuzzyValue(fuzzy_mm)
    op.Build()
    if not op.IsDone() or op.Shape().IsNull():
        raise BooleanFailed(f"The {kind} of {what} failed in OpenCASCADE.")
    return op.Shape()


def cylinder_solid(base: np.ndarray, axis_dir: np.ndarray, radius_mm: float,
                   height_mm: float) -> TopoDS_Shape:
    """A solid cylinder (mm) from ``base`` along unit ``axis_dir``."""
    if radius_mm <= 0 or height_mm <= 0:
        raise ReconstructionFailed(f"A cylinder needs a positive radius and height "
                                   f"(r = {radius_mm:.3g} mm, h = {height_mm:.3g} mm).")
    ax = gp_Ax2(gp_Pnt(*map(float, base)), gp_Dir(*map(float, axis_dir)))
    maker = BRepPrimAPI_MakeCylinder(ax, float(radius_mm), float(height_mm))
    maker.Build()
    if not maker.IsDone():
        raise ReconstructionFailed("OpenCASCADE could not make a cylinder.")
    return maker.Shape()


def as_compound(solids: list) -> TopoDS_Shape:
    """The shape itself when there is one, else a compound of them."""
    if len(solids) == 1:
        return solids[0]
    builder = BRep_Builder()
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    for s in solids:
        builder.Add(compound, s)
    return compound


def _solids(shape: TopoDS_Shape) -> list:
    out = []
    exp = TopExp_Explorer(shape, TopAbs_SOLID)
    while exp.More():
        out.append(TopoDS.Solid(exp.Current()))
        exp.Next()
    return out


def count_solids(shape: TopoDS_Shape) -> int:
    """Solids in ``shape`` (a solid, a compound of them, ...)."""
    return _count(shape, TopAbs_SOLID)


def _count(shape: TopoDS_Shape, kind) -> int:  # noqa: ANN001
    n = 0
    exp = TopExp_Explorer(shape, kind)
    while exp.More():
        n += 1
        exp.Next()
    return n


def _free_edges(shape: TopoDS_Shape) -> int:
    """Edges bounded by fewer than two faces (degenerate edges excluded)."""
    edge_faces = _EdgeFaceMap()
    TopExp.MapShapesAndAncestors_s(shape, TopAbs_EDGE, TopAbs_FACE, edge_faces)
    n_free = 0
    for i in range(1, edge_faces.Extent() + 1):
        edge = TopoDS.Edge(edge_faces.FindKey(i))
        if BRep_Tool.Degenerated_s(edge):
            continue
        if edge_faces.FindFromIndex(i).Size() < 2:
            n_free += 1
    return n_free

"""What a B-Rep's faces are, and where rays cross it (OCP queries, no construction).

:func:`face_surfaces` lists every face of a shape with its surface kind and, for planes
and cylinders, the parameters (axis, radius, normal) and the face's area centroid:
enough for the ideal geometry to name faces, without OCC types leaving the kernel room
(the face handles themselves travel on, opaque, to the STEP writer).
:func:`ray_crossings` intersects lines with a shape.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.BRepGProp import BRepGProp
from OCP.GeomAbs import GeomAbs_Cylinder, GeomAbs_Plane
from OCP.gp import gp_Dir, gp_Lin, gp_Pnt
from OCP.GProp import GProp_GProps
from OCP.IntCurvesFace import IntCurvesFace_ShapeIntersector
from OCP.TopAbs import TopAbs_FACE
from OCP.TopExp import TopExp_Explorer
from OCP.TopoDS import TopoDS

__all__ = ["FaceSurface", "face_surfaces", "face_centroid", "ray_crossings"]


@dataclass(frozen=True)
class FaceSurface:
    """One face and the surface it lies on (mm).

    face : the OCC face (opaque outside the kernels).
    kind : "plane", "cylinder" or "other".
    axis_point, axis_dir : a cylinder's axis, or a plane's point and unit normal.
    radius_mm : a cylinder's radius (0 for other kinds).
    """

    face: Any
    kind: str
    axis_point: np.ndarray
    axis_dir: np.ndarray
    radius_mm: float = 0.0

    @property
    def centroid(self) -> np.ndarray:
        """The face's area centroid (mm)."""
        return face_centroid(self.face)


def face_surfaces(shape: Any) -> list[FaceSurface]:
    """Every face of ``shape`` in explorer order, with its surface."""
    out = []
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        face = TopoDS.Face(exp.Current())
        surf = BRepAdaptor_Surface(face)
        kind = surf.GetType()
        if kind == GeomAbs_Cylinder:
            cyl = surf.Cylinder()
            out.append(FaceSurface(face, "cylinder", _xyz(cyl.Axis().Location()),
                                   _xyz(cyl.Axis().Direction()), float(cyl.Radius())))
        elif kind == GeomAbs_Plane:
            ax = surf.Plane().Axis()
            out.append(FaceSurface(face, "plane", _xyz(ax.Location()), _xyz(ax.Direction())))
        else:
            out.append(FaceSurface(face, "other", np.zeros(3), np.zeros(3)))
        exp.Next()
    return out


def face_centroid(face: Any) -> np.ndarray:
    """Area centroid (mm) of one face."""
    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, props)
    return _xyz(props.CentreOfMass())


def ray_crossings(shape: Any, origins: np.ndarray, direction: np.ndarray, *,
                  tolerance_mm: float = 1e-6) -> list[np.ndarray]:
    """Per origin (k, 3) mm, the sorted line parameters (mm along the unit ``direction``)
    where the line through it crosses a face of ``shape``; empty where OCC finds none."""
    hit = IntCurvesFace_ShapeIntersector()
    hit.Load(shape, tolerance_mm)
    d = gp_Dir(*map(float, direction))
    out = []
    for origin in np.asarray(origins, dtype=np.float64).reshape(-1, 3):
        hit.Perform(gp_Lin(gp_Pnt(*map(float, origin)), d), -1e6, 1e6)
        ts = [hit.WParameter(i) for i in range(1, hit.NbPnt() + 1)] if hit.IsDone() else []
        out.append(np.sort(np.asarray(ts, dtype=np.float64)))
    return out


def _xyz(p: Any) -> np.ndarray:
    return np.array([p.X(), p.Y(), p.Z()], dtype=np.float64)

"""Synthetic parts with known holes for the ideal-geometry tests (exact and voxelised)."""

from __future__ import annotations

import numpy as np

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import weld

#: (x, y, radius) of the three drilled holes, mm; the plate is 60 x 40 x 5 mm.
PLATE_HOLES = ((12.0, 10.0, 3.0), (45.0, 12.0, 4.0), (30.0, 28.0, 2.5))
PLATE_SIZE = (60.0, 40.0, 5.0)


def drilled_plate_mesh(deflection_mm: float = 0.02, radius_offset_mm: float = 0.0) -> Mesh:
    """The plate with its three through holes (z axis, radii grown by
    ``radius_offset_mm``), tessellated by OCC and welded."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.kernels.occ import tessellate

    shape = BRepPrimAPI_MakeBox(*PLATE_SIZE).Shape()
    for x, y, r in PLATE_HOLES:
        cyl = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(x, y, -1.0), gp_Dir(0, 0, 1)),
                                       r + radius_offset_mm, 7.0)
        cut = BRepAlgoAPI_Cut(shape, cyl.Shape())
        cut.Build()
        shape = cut.Shape()
    return weld(tessellate(shape, deflection_mm).triangles)


def voxel_surface(occupied: np.ndarray, h: float, origin: np.ndarray) -> Mesh:
    """Outward boundary (two triangles per exposed voxel face) of a boolean voxel grid."""
    occ = np.pad(occupied, 1)
    tris = []
    unit = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    for axis in range(3):
        for sign in (1, -1):
            nb = np.roll(occ, -sign, axis=axis)
            idx = np.argwhere(occ & ~nb)
            # the face's square in the two other axes, at the cell's far (+) or near (-) side
            u, v = [a for a in range(3) if a != axis]
            corners = np.zeros((4, 3))
            corners[:, u], corners[:, v] = unit[:, 0], unit[:, 1]
            corners[:, axis] = 1.0 if sign > 0 else 0.0
            quad = (idx[:, None, :] - 1 + corners[None]) * h + origin
            order = [0, 1, 2, 0, 2, 3]
            tri = quad[:, order].reshape(-1, 3, 3)
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, axis]
            flip = (n * sign) < 0
            tri[flip] = tri[flip][:, ::-1]
            tris.append(tri)
    return weld(np.concatenate(tris))


def voxel_drilled_plate(h: float = 0.25, size=(30.0, 20.0, 3.0),
                        holes=((8.0, 8.0, 2.5), (21.0, 7.0, 3.0), (15.0, 14.5, 2.0))) -> Mesh:
    """A voxelised (binary staircase) plate with three z holes; voxel edge ``h`` mm."""
    n = np.round(np.asarray(size) / h).astype(int)
    centres = [(np.arange(k) + 0.5) * h for k in n]
    x, y, _ = np.meshgrid(*centres, indexing="ij")
    occupied = np.ones(tuple(n), bool)
    for cx, cy, r in holes:
        occupied &= (x - cx) ** 2 + (y - cy) ** 2 > r ** 2
    return voxel_surface(occupied, h, np.zeros(3))


def clevis_mesh(deflection_mm: float = 0.02) -> Mesh:
    """A base plate 60 x 40 x 5 with two bolt holes (r 3, z axis) and two lugs
    (8 mm thick, 16 mm high, at y 8-16 and 24-32) with one pin bore (r 4, y axis,
    at x 45, z 15) through both, tessellated by OCC and welded."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut, BRepAlgoAPI_Fuse
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.kernels.occ import tessellate

    shape = BRepPrimAPI_MakeBox(60.0, 40.0, 5.0).Shape()
    for y0 in (8.0, 24.0):
        lug = BRepPrimAPI_MakeBox(gp_Pnt(37.0, y0, 5.0), 16.0, 8.0, 16.0).Shape()
        shape = BRepAlgoAPI_Fuse(shape, lug).Shape()
    tools = [BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(x, y, -1.0), gp_Dir(0, 0, 1)), 3.0, 7.0)
             for x, y in ((12.0, 10.0), (12.0, 30.0))]
    tools.append(BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(45.0, -1.0, 15.0), gp_Dir(0, 1, 0)),
                                          4.0, 42.0))
    for tool in tools:
        shape = BRepAlgoAPI_Cut(shape, tool.Shape()).Shape()
    return weld(tessellate(shape, deflection_mm).triangles)

"""Synthetic shapes with known answers for the pipeline unit tests (helpers + fixtures)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

BOX_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # z = 0 (outward -z)
        [4, 5, 6], [4, 6, 7],  # z = 1
        [0, 1, 5], [0, 5, 4],  # y = 0
        [2, 3, 7], [2, 7, 6],  # y = 1
        [1, 2, 6], [1, 6, 5],  # x = 1
        [0, 4, 7], [0, 7, 3],  # x = 0
    ],
    dtype=np.int64,
)


def box_triangles(size=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(12, 3, 3) outward-wound triangles of an axis-aligned box."""
    unit = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
        dtype=np.float64,
    )
    return (unit * np.asarray(size) + np.asarray(origin))[BOX_FACES]


def to_binary_stl(triangles: np.ndarray) -> bytes:
    tris = np.asarray(triangles, dtype="<f4").reshape(-1, 3, 3)
    records = np.zeros(len(tris), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    records["v"] = tris
    return b"\0" * 80 + struct.pack("<I", len(tris)) + records.tobytes()


def plate_with_holes_triangles() -> tuple[np.ndarray, float]:
    """Tessellated 60 x 40 x 5 mm plate with two r=5 through holes, and its exact volume."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    from pipeline.brep import tessellate

    shape = BRepPrimAPI_MakeBox(60.0, 40.0, 5.0).Shape()
    for x in (15.0, 45.0):
        cyl = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(x, 20.0, -1.0), gp_Dir(0, 0, 1)), 5.0, 7.0)
        cut = BRepAlgoAPI_Cut(shape, cyl.Shape())
        cut.Build()
        shape = cut.Shape()
    mesh = tessellate(shape, 0.01)
    exact = 60 * 40 * 5 - 2 * np.pi * 25 * 5
    return mesh.triangles.copy(), float(exact)


@pytest.fixture(scope="session")
def box_stl() -> bytes:
    return to_binary_stl(box_triangles((40.0, 20.0, 10.0), (5.0, -3.0, 2.0)))


@pytest.fixture(scope="session")
def plate_stl() -> tuple[bytes, float]:
    tris, exact = plate_with_holes_triangles()
    return to_binary_stl(tris), exact

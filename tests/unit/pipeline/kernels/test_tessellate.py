"""pipeline.kernels.occ.tessellate on a face BRepMesh cannot triangulate: a boolean's sliver
(tests/data/hinge_variant_sliver_face.brep.gz) is skipped when its area is below the
deflection squared, and fails the tessellation when it is not."""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest
from OCP.BRep import BRep_Builder
from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
from OCP.BRepTools import BRepTools
from OCP.TopoDS import TopoDS_Compound, TopoDS_Shape

from pipeline.errors import ExportFailed
from pipeline.kernels.occ import face_area, tessellate

SLIVER = Path(__file__).resolve().parents[3] / "data" / "hinge_variant_sliver_face.brep.gz"


def _box_and_sliver(tmp_path: Path) -> tuple[TopoDS_Compound, float]:
    path = tmp_path / "sliver.brep"
    path.write_bytes(gzip.decompress(SLIVER.read_bytes()))
    sliver = TopoDS_Shape()
    assert BRepTools.Read_s(sliver, str(path), BRep_Builder())
    builder = BRep_Builder()
    both = TopoDS_Compound()
    builder.MakeCompound(both)
    builder.Add(both, BRepPrimAPI_MakeBox(10.0, 10.0, 10.0).Shape())
    builder.Add(both, sliver)
    return both, face_area(sliver)


def test_a_sliver_below_the_deflection_squared_is_skipped(tmp_path: Path) -> None:
    shape, area = _box_and_sliver(tmp_path)
    assert 0.004 < area < 0.006  # 0.005 mm², 3 edges, ~3 mm long
    mesh = tessellate(shape, deflection_mm=0.1)
    assert mesh.n_faces >= 12  # the box's six faces
    assert abs(mesh.volume_mm3 - 1000.0) < 1e-6  # and nothing of the sliver


def test_an_untriangulated_face_above_it_fails_the_tessellation(tmp_path: Path) -> None:
    # BRepMesh triangulates this face from 0.06 mm down; at 0.07 mm it still fails, and
    # 0.07² = 0.0049 mm² is below the face's area
    shape, _ = _box_and_sliver(tmp_path)
    with pytest.raises(ExportFailed, match="has no triangulation"):
        tessellate(shape, deflection_mm=0.07)

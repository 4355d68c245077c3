"""A self-intersecting tessellation rebuilt on a voxel grid so gmsh can fill it
(export's third FEA fallback): real gmsh, real pymeshlab, compiled kernels."""

from __future__ import annotations

import numpy as np
import pytest
from ideal_shapes import PLATE_SIZE, drilled_plate_mesh
from pipeline_shapes import box_triangles

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import self_intersecting_faces, weld
from pipeline.errors import ExportFailed
from pipeline.export.fea.resurface import resurfaced
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.export.stage import export


def _tet_volume(nodes: np.ndarray, tets: np.ndarray) -> float:
    a, b, c, d = (nodes[tets[:, i]] for i in range(4))
    return float(np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))).sum() / 6.0)


@pytest.fixture(scope="module")
def folded_plate() -> Mesh:
    """The drilled plate with its 4 mm hole's wall pushed out to 13 mm: the wall cuts
    through the plate's y = 0 side, one connected surface that intersects itself."""
    mesh = drilled_plate_mesh(0.05)
    v = mesh.vertices.copy()
    centre = np.array([45.0, 12.0])
    wall = np.abs(np.linalg.norm(v[:, :2] - centre, axis=1) - 4.0) < 1e-3
    v[wall, :2] = centre + (v[wall, :2] - centre) * (13.0 / 4.0)
    return Mesh(v, mesh.faces)


def test_overlapping_boxes_become_their_union():
    boxes = weld(np.concatenate([box_triangles((20, 20, 20)),
                                 box_triangles((20, 20, 20), (10, 10, 10))]))
    assert self_intersecting_faces(boxes) > 0
    surface, report = resurfaced(boxes, edge_mm=2.0)
    assert self_intersecting_faces(surface) == 0
    assert surface.volume_mm3 == pytest.approx(15000.0, rel=0.015)  # 2 × 8000 − 1000
    assert surface.n_vertices - surface.n_faces // 2 == 2  # one closed shell of genus 0
    assert surface.vertices.min(axis=0) == pytest.approx([0, 0, 0], abs=0.05)
    assert surface.vertices.max(axis=0) == pytest.approx([30, 30, 30], abs=0.05)
    assert report["voxel_mm"] == pytest.approx(0.6)


def test_gmsh_refuses_a_folded_surface_and_fills_its_rebuild(folded_plate):
    with pytest.raises(ExportFailed):
        surface_tet_mesh(folded_plate, element_size_mm=2.0)
    surface, report = resurfaced(folded_plate, edge_mm=2.0)
    fea = surface_tet_mesh(surface, element_size_mm=2.0)
    assert fea.stats["n_inverted"] == 0
    assert fea.stats["min_sicn"] >= fea.stats["min_sicn_before_optimise"]
    assert fea.nodes.min(axis=0) == pytest.approx([0, 0, 0], abs=0.1)
    assert fea.nodes.max(axis=0) == pytest.approx(PLATE_SIZE, abs=0.1)
    assert _tet_volume(fea.nodes, fea.tets) == pytest.approx(report["volume_mm3"], rel=0.01)


def test_an_open_surface_is_refused():
    with pytest.raises(ExportFailed, match="not closed"):
        resurfaced(weld(box_triangles((10, 10, 10))[2:]), edge_mm=2.0)


def test_export_fills_the_rebuild_when_the_step_and_tessellation_fail(folded_plate):
    clean = drilled_plate_mesh()
    out = export(b"not a STEP file", folded_plate, clean, fea_element_size_mm=2.0,
                 fallback_surface=clean)
    fea = out.report["fea"]
    assert any("voxel grid" in w for w in fea["warnings"]), fea["warnings"]
    assert not any("prepared input mesh" in w for w in fea["warnings"])
    assert fea["resurfaced"]["n_faces"] > 0 and fea["n_tets"] == len(out.fea.tets)
    # the folded hole (r = 13 mm, not the clean plate's 4 mm) is what was meshed
    assert _tet_volume(out.fea.nodes, out.fea.tets) < clean.volume_mm3 - 2000.0

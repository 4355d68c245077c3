"""Known answers of the stiffness check, through the path verify runs (proposal_analysis /
stiffness_check: surfaces at the element size, gmsh tets, straight-sided P2, the error
estimate by stress recovery).

- The same geometry twice: the staircase bolt plate of issue 16 (1 mm voxels, a coarser
  staircase than the issue's 0.5 mm that keeps its point: tens of thousands of tiny
  coplanar facets against the faceted reconstruction's few large faces) as proposal,
  and its faceted STEP meshed by gmsh as the reconstruction → energy ratio 1.00 ± 0.01
  and a stated discretisation error under 2 % (the recovery estimate says 0.7-0.8 % on
  each side at 2 mm; the same plate at 1.5-1.2-1 mm moves by ±0.5 %, docs/benchmarks.md).
- A cantilever plate (60 x 20 x 4 mm) 10 % thicker than another under the same load:
  bending energy ∝ 1/t³ (the shear part, ∝ 1/t, is 0.35 % at L/t = 15 and moves the
  ratio by 0.1 %), energy × volume ∝ 1/t², within 2 %.
"""

from __future__ import annotations

import pytest
from pipeline_shapes import box_triangles
from stiffness_shapes import bolt_plate, bolt_plate_case, cantilever_plate_case, faceted_step

from pipeline.core.meshops import weld
from pipeline.export.fea.mesh import fea_mesh
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.verify.extras import proposal_surface, stiffness_check

BOLT_ELEMENT_MM = 2.0


@pytest.fixture(scope="module")
def bolt_check():
    plate = bolt_plate(1.0)
    fea = fea_mesh(faceted_step(plate), element_size_mm=BOLT_ELEMENT_MM)
    return plate, fea, stiffness_check(plate, fea, bolt_plate_case(),
                                       element_size_mm=BOLT_ELEMENT_MM)


def test_the_same_geometry_scores_one_within_its_error(bolt_check) -> None:
    plate, fea, check = bolt_check
    st = check.report
    assert st["status"] == "ok", st
    assert st["like_with_like"]["same_element_size"] and st["like_with_like"]["order"] == 2
    # like with like: the proposal's thousands of voxel facets no longer make its mesh finer
    n_p, n_r = st["proposal"]["mesh"]["n_tets"], st["reconstruction"]["mesh"]["n_tets"]
    assert 0.5 < n_p / n_r < 2.0, (n_p, n_r)
    assert st["volume_ratio"] == pytest.approx(1.0, abs=1e-4)
    assert st["energy_ratio"] == pytest.approx(1.0, abs=0.01)
    assert 0 < st["discretisation_error_pct"] < 2.0
    assert st["energy_ratio_uncertainty"] == pytest.approx(
        st["energy_ratio"] * (st["proposal"]["discretisation_error_pct"]
                              + st["reconstruction"]["discretisation_error_pct"]) / 100)
    assert st["differs"] is False and "within" in st["verdict"]


def _plate_fe(thickness_mm: float, element_mm: float):
    surface = weld(box_triangles((60.0, 20.0, thickness_mm)))
    return surface, surface_tet_mesh(proposal_surface(surface, element_mm),
                                     element_size_mm=element_mm)


def test_a_plate_ten_percent_thicker_gives_the_plate_theory_ratio() -> None:
    element_mm = 2.0
    thin, _ = _plate_fe(4.0, element_mm)
    _, thick_fea = _plate_fe(4.4, element_mm)
    check = stiffness_check(thin, thick_fea, cantilever_plate_case(60.0, 20.0),
                            element_size_mm=element_mm)
    st = check.report
    assert st["status"] == "ok", st
    assert st["volume_ratio"] == pytest.approx(1.1, rel=1e-6)
    assert st["energy_ratio"] == pytest.approx(1.1**-3, rel=0.02)
    assert st["energy_volume_ratio"] == pytest.approx(1.1**-2, rel=0.02)
    assert st["discretisation_error_pct"] is not None
    assert st["differs"] is True  # 25 % stiffer is far outside the error bar


def test_a_poor_mesh_is_warned_of_and_the_warning_says_what_sicn_is() -> None:
    from pipeline.verify.extras import _tets_below, mesh_quality_warning

    histogram = {"edges": [0.0, 0.1, 0.2, 1.0], "counts": [77, 3, 900]}
    assert _tets_below(histogram, 0.1) == 77
    text = mesh_quality_warning(0.0028, 77, "FEA mesh")
    assert text is not None and "0.003" in text and "77 tets below 0.1" in text
    assert "signed inverse condition number" in text and "regular tetrahedron" in text
    optimised = mesh_quality_warning(0.09, 3, "FEA mesh", {
        "passes": [{"method": "Netgen", "min_sicn": 0.09, "seconds": 7.0}] * 2,
        "seconds": 14.2, "budget_s": 20.0})
    assert optimised is not None and "2 Netgen passes, 14 s of a 20 s budget" in optimised
    assert mesh_quality_warning(0.2, 0, "FEA mesh") is None
    assert mesh_quality_warning(None, None, "FEA mesh") is None

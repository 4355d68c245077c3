"""The analytical strategy in full (issue 14): plates and ribs as thickened sheets.

Known answers on voxelised parts (0.5 mm voxels, marching cubes, no smoothing;
``member_shapes``): a plate with a rib and four holes, a T-section, the plate's 1.25
thickness variant, and a strut frame the strategy refuses from its volume estimate.
"""

from __future__ import annotations

import numpy as np
import pytest
from member_shapes import (
    HOLE_RADIUS,
    RIB_PLATE_HOLES,
    T_SECTION_HOLES,
)
from pipeline_shapes import to_binary_stl

from pipeline.analysis import Analysis
from pipeline.decompose.stage import run_decompose
from pipeline.ingest.stage import ingest
from pipeline.kernels.faces import face_surfaces
from pipeline.kernels.occ import read_step
from pipeline.medial.stage import run_medial
from pipeline.params import ReconstructParams, Strategy
from pipeline.prepare import prepare
from pipeline.reconstruct.analytical.build import analytical
from pipeline.reconstruct.contract import ReconstructInputs, StrategyRefused
from pipeline.reconstruct.gates import Judge
from pipeline.reconstruct.stage import reconstruct
from pipeline.run import JobInputs, run_variant


def _analysis(shape: str) -> Analysis:
    """The analysis of ``member_shapes.<shape>()``, made in this process. It ran in a
    fresh interpreter while prepare's self-intersection check (then pymeshlab's) answered
    differently after test_analytical's plate job in the same process; run after that
    file, these tests now also check that the answer does not hang on what ran before."""
    import member_shapes

    return _analysis_here(getattr(member_shapes, shape)(), shape)


def _analysis_here(mesh, name: str) -> Analysis:  # noqa: ANN001
    params = ReconstructParams()
    ingested = ingest(to_binary_stl(mesh.triangles), f"{name}.stl", params)
    prepared = prepare(ingested.mesh, params.target_faces)
    medial = run_medial(prepared.reference, params.mat_method)
    parts = run_decompose(prepared.reference, medial.axis, fit_surface=prepared.fit_surface)
    return Analysis(ingested, prepared, medial, parts.ideal, parts.decomposition, {})


def _inputs(analysis: Analysis, strategy: Strategy = Strategy.AUTO) -> ReconstructInputs:
    p = analysis.prepared
    return ReconstructInputs(mesh=p.mesh, bodies=p.bodies, reference=p.reference,
                             params=ReconstructParams(strategy=strategy),
                             medial=analysis.medial.axis, mat_surface=analysis.medial.surface,
                             ideal=analysis.ideal, decomposition=analysis.decomposition)


def _holes(step: bytes) -> list[tuple[np.ndarray, float]]:
    """(axis point, radius) of the z-axis cylinders of a STEP."""
    out = []
    for f in face_surfaces(read_step(step)):
        if f.kind == "cylinder" and abs(f.axis_dir[2]) > 0.99:
            out.append((f.axis_point, f.radius_mm))
    return out


def _hole_set(step: bytes) -> set[tuple[float, float, float]]:
    """The holes of a STEP as (x, y, r) rounded to 0.01 mm."""
    return {(round(float(p[0]), 2), round(float(p[1]), 2), round(r, 2)) for p, r in _holes(step)}


def _surface_hole_radius(mesh, centre) -> float:  # noqa: ANN001
    """The input's own mean hole radius: marching cubes on 0.5 mm voxels leaves the hole
    wall about 0.07 mm outside the drilled r = 4 (its chamfers cut the corners)."""
    v = mesh.vertices
    d = np.hypot(v[:, 0] - centre[0], v[:, 1] - centre[1])
    return float(d[(d < HOLE_RADIUS + 1.0) & (v[:, 2] > 1.0) & (v[:, 2] < 4.0)].mean())


def _check_won(recon, analysis: Analysis, holes) -> None:  # noqa: ANN001
    report = recon.report
    assert recon.strategy == Strategy.ANALYTICAL, report["attempts"]
    assert recon.check.valid and recon.check.n_solids == 1 and recon.check.closed
    assert recon.check.n_faces <= 40
    assert all(g["passed"] for g in report["gates"])
    assert recon.distance["p95_pct_diag"] <= 1.0
    ref = analysis.prepared.reference
    assert abs(recon.check.volume_mm3 / ref.volume_mm3 - 1.0) <= 0.03
    found = _holes(recon.step)
    expected_r = _surface_hole_radius(ref, holes[0])
    for x, y in holes:
        near = [r for p, r in found if np.hypot(p[0] - x, p[1] - y) < 0.2]
        assert near, (x, y, found)
        assert all(abs(r - expected_r) <= 0.05 for r in near)
    members = report["members"]
    assert sum(m["built"] for m in members if m["kind"] == "sheet") == 2
    assert all(m["reason"] for m in members if not m["built"])


@pytest.fixture(scope="module")
def rib_analysis() -> Analysis:
    return _analysis("rib_plate")


@pytest.fixture(scope="module")
def rib_recon(rib_analysis):  # noqa: ANN001, ANN201
    return reconstruct(_inputs(rib_analysis))


def test_rib_plate_is_won_by_analytical_with_exact_holes(rib_analysis, rib_recon):  # noqa: ANN001
    _check_won(rib_recon, rib_analysis, RIB_PLATE_HOLES)


def test_t_section_is_won_by_analytical():
    analysis = _analysis("t_section")
    _check_won(reconstruct(_inputs(analysis)), analysis, T_SECTION_HOLES)


def test_rib_plate_thickness_variant_keeps_its_holes(rib_analysis, rib_recon):  # noqa: ANN001
    out = run_variant(rib_analysis, JobInputs(model=b"", model_filename="rib_plate.stl"),
                      ReconstructParams(strategy=Strategy.ANALYTICAL, thickness_scale=1.25))
    report = out.report
    assert report["strategy"] == "analytical" and report["valid_solid"]
    assert all(g["passed"] for g in report["gates"])
    change = report["thickness_scale"]["volume_change_vs_input_pct"]
    assert 15.0 <= change <= 30.0
    # the parent's exact holes (axes, radii) are all in the variant
    assert _hole_set(rib_recon.step) <= _hole_set(out.artifacts["model.step"])


def test_strut_frame_is_refused_by_its_volume_estimate():
    analysis = _analysis("strut_frame")
    inputs = _inputs(analysis, Strategy.ANALYTICAL)
    judge = Judge(inputs.reference, 1, ideal=inputs.ideal)
    steps: list[str] = []
    with pytest.raises(StrategyRefused, match="volume estimate") as refused:
        analytical(inputs, judge, lambda s, f: steps.append(s))
    # refused from the plan, before any kernel call (no build step was reached)
    assert steps == ["check"]
    assert f"{abs(inputs.reference.volume_mm3):.0f} mm³" in refused.value.message
    assert not any(m["built"] for m in refused.value.details["members"])

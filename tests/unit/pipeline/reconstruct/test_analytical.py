"""The analytical strategy: wins auto on a plate-like part, refuses a non-sheet quickly."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pipeline_shapes import to_binary_stl
from sheet_shapes import varying_plate_mesh

from pipeline.core.mesh import Mesh
from pipeline.core.topology import split_bodies
from pipeline.decompose.sheets import decompose
from pipeline.errors import ReconstructionFailed
from pipeline.medial.compute import medial_axis
from pipeline.medial.stage import run_medial
from pipeline.params import ReconstructParams
from pipeline.reconstruct.analytical.build import analytical
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.gates import Judge
from pipeline.run import JobInputs, run_pipeline


def test_plate_auto_picks_analytical_with_few_faces():
    mesh = varying_plate_mesh()
    out = run_pipeline(JobInputs(model=to_binary_stl(mesh.triangles), model_filename="plate.stl"),
                       ReconstructParams())
    report = out.report
    assert report["strategy"] == "analytical"
    assert report["n_faces"] <= 50
    assert all(g["passed"] for g in report["gates"])
    assert report["faces_by_type"].get("bspline", 0) >= 2
    assert abs(report["volume_deviation_pct"]) <= 3.0
    assert report["decomposition"]["n_sheets"] >= 1
    assert out.artifacts["model.step"].startswith(b"ISO-10303-21")


def _inputs(mesh) -> ReconstructInputs:  # noqa: ANN001
    """Inputs with the medial axis of ``mesh``'s own vertices (no remesh: fast)."""
    tm = mesh.to_trimesh()
    medial = medial_axis(mesh, np.asarray(tm.vertex_normals)).axis
    return ReconstructInputs(mesh=mesh, bodies=tuple(split_bodies(mesh)), reference=mesh,
                             medial=medial, decomposition=decompose(medial))


def _subdivided_box(size: float, levels: int):  # noqa: ANN202
    import trimesh

    tm = trimesh.creation.box(extents=(size, size, size))
    for _ in range(levels):
        tm = tm.subdivide()
    return Mesh(tm.vertices, tm.faces)


def test_cube_is_refused_fast_with_a_reason():
    mesh = _subdivided_box(20.0, 4)
    inputs = _inputs(mesh)
    t0 = time.process_time()
    with pytest.raises(ReconstructionFailed, match="volume estimate"):
        analytical(inputs, Judge(mesh, 1), lambda s, f: None)
    # refused before any build: CPU seconds (wall time is the machine's load), far below
    # the tens of seconds one OCC build of the cube takes
    assert time.process_time() - t0 < 5.0


def test_two_bodies_refused():
    one = _subdivided_box(10.0, 3)
    two = Mesh(np.r_[one.vertices, one.vertices + 30.0],
               np.r_[one.faces, one.faces + one.n_vertices])
    inputs = _inputs(two)
    with pytest.raises(ReconstructionFailed, match="2 bodies"):
        analytical(inputs, Judge(two, 2), lambda s, f: None)


def test_strut_sweep_of_a_tapered_rod():
    from strut_shapes import ROD_LENGTH, ROD_R0, ROD_R1, ROD_VOLUME, tapered_rod_mesh

    from pipeline.kernels.occ import check_shape
    from pipeline.reconstruct.analytical.strut import strut_solid

    mesh = tapered_rod_mesh()
    medial = run_medial(mesh)
    dec = decompose(medial.axis)
    strut = max(dec.struts, key=lambda t: t.length_mm)
    assert strut.length_mm > 0.8 * ROD_LENGTH
    # the radius field follows the taper: thick end ~3, thin end ~2 mm
    ends = sorted([float(np.median(strut.radii[:20])), float(np.median(strut.radii[-20:]))])
    assert ends[0] == pytest.approx(ROD_R1, abs=0.3) and ends[1] == pytest.approx(ROD_R0, abs=0.3)
    check = check_shape(strut_solid(strut.centers, strut.radii))
    assert check.valid and check.n_solids == 1 and check.faces_by_type.get("bspline") == 1
    assert check.volume_mm3 == pytest.approx(ROD_VOLUME, rel=0.15)
    inputs = ReconstructInputs(mesh=mesh, bodies=tuple(split_bodies(mesh)), reference=mesh,
                               medial=medial.axis, decomposition=dec)
    result = analytical(inputs, Judge(mesh, 1), lambda s, f: None)
    judged, report = result.judged, result.as_dict()
    assert report["n_struts_built"] == 1 and report["n_sheets_built"] == 0
    assert judged.check.valid and judged.check.n_solids == 1


def test_sheet_spline_over_a_triangular_footprint_is_full_rank_and_tame():
    # Samples cover only the lower-left half of their bounding square (a triangle), as
    # the corner tetrahedron's sheet did: before the ghost samples the fit was rank
    # deficient and its coefficients in the empty half reached 10^6 mm.
    import warnings

    from pipeline.reconstruct.analytical.sheet import _lsq_spline

    rng = np.random.default_rng(7)
    xy = rng.uniform(0.0, 20.0, size=(4000, 2))
    xy = xy[xy.sum(axis=1) <= 20.0]
    z = 0.5 * np.sin(xy[:, 0] / 3.0) + rng.normal(0.0, 0.3, len(xy))
    lo, hi = np.array([-0.6, -0.6]), np.array([20.6, 20.6])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy warns of a rank-deficient system
        fit = _lsq_spline(xy[:, 0], xy[:, 1], z, lo, hi, 20.0)
    u, v = np.meshgrid(np.linspace(lo[0], hi[0], 30), np.linspace(lo[1], hi[1], 30))
    values = fit.ev(u, v)
    assert values.min() > z.min() - 2.0 and values.max() < z.max() + 2.0
    inside = xy.sum(axis=1) <= 15.0
    assert np.sqrt(np.mean((fit.ev(xy[inside, 0], xy[inside, 1]) - z[inside]) ** 2)) < 0.4


"""Thickness scaling from the medial axis (pipeline/reconstruct/thicken.py) on shapes with a
known MAT: a 100 x 60 x 4 mm plate (mid-plane, r = 2) and a torus (core circle, r = minor
radius)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pipeline_shapes import box_triangles

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import check_closed_mesh, weld
from pipeline.errors import InvalidInput
from pipeline.export.fea.sizing import ray_thickness_mm
from pipeline.kernels.occ import read_step, tessellate
from pipeline.medial.stage import MedialStage, run_medial
from pipeline.params import ReconstructParams, Strategy
from pipeline.progress import guard
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.stage import reconstruct
from pipeline.reconstruct.thicken import scale_axis, thicken
from pipeline.run import JobInputs, _analyse, _shape_to_cover, _Tracker

PLATE = (100.0, 60.0, 4.0)
MAJOR, MINOR = 30.0, 6.0


def _torus_mesh(n_u: int = 120, n_v: int = 32) -> Mesh:
    u, v = np.meshgrid(np.arange(n_u) * 2 * np.pi / n_u, np.arange(n_v) * 2 * np.pi / n_v,
                       indexing="ij")
    x = np.stack([(MAJOR + MINOR * np.cos(v)) * np.cos(u),
                  (MAJOR + MINOR * np.cos(v)) * np.sin(u), MINOR * np.sin(v)],
                 axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a, b = i * n_v + j, ((i + 1) % n_u) * n_v + j
    c, d = ((i + 1) % n_u) * n_v + (j + 1) % n_v, i * n_v + (j + 1) % n_v
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    return Mesh(x, faces)


def _plate_thickness(surface: Mesh) -> float:
    """Top minus bottom face height (mm) over the plate's interior (area-weighted medians
    of the up- and down-facing triangles' centroid heights)."""
    tris = surface.triangles
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    nz = cross[:, 2] / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)
    centre = tris.mean(axis=1)
    inner = (centre[:, 0] > 10) & (centre[:, 0] < PLATE[0] - 10) & (centre[:, 1] > 10) & \
        (centre[:, 1] < PLATE[1] - 10)
    top = centre[inner & (nz > 0.9), 2]
    bottom = centre[inner & (nz < -0.9), 2]
    return float(np.median(top) - np.median(bottom))


@pytest.fixture(scope="module")
def plate() -> MedialStage:
    return run_medial(weld(box_triangles(PLATE)))


@pytest.fixture(scope="module")
def torus() -> MedialStage:
    return run_medial(_torus_mesh())


def test_plate_thickness_grows_by_the_factor_and_the_outline_stays(plate: MedialStage) -> None:
    thick = thicken(plate.surface, plate.axis, 1.25)
    thickness = float(np.median(ray_thickness_mm(thick.mesh)))
    print(f"plate s=1.25: median ray thickness {thickness:.4f} mm, report {thick.report}")
    assert thickness == pytest.approx(5.0, rel=0.02)
    lo, hi = thick.mesh.bbox
    assert (lo[2] + hi[2]) / 2 == pytest.approx(PLATE[2] / 2, abs=0.05)  # mid-plane stays
    # in-plane outline (the section at mid-height): the side faces' balls (r = t/2) move
    # them out by (s - 1) r = 0.5 mm; corners may bulge a little more
    x = thick.mesh.vertices
    mid = x[np.abs(x[:, 2] - PLATE[2] / 2) < 0.5]
    print(f"  mid-height outline {mid.min(axis=0)[:2].round(3)} {mid.max(axis=0)[:2].round(3)}, "
          f"bbox {lo.round(3)} {hi.round(3)}")
    for axis in (0, 1):
        assert mid[:, axis].min() == pytest.approx(-0.5, abs=0.15)
        assert mid[:, axis].max() == pytest.approx(PLATE[axis] + 0.5, abs=0.15)
        assert -1.0 <= lo[axis] and hi[axis] <= PLATE[axis] + 1.0
    assert thick.surface.n_vertices == plate.surface.n_vertices


@pytest.mark.parametrize("scale", [0.5, 2.0])
@pytest.mark.parametrize("shape", ["plate", "torus"])
def test_closed_and_not_self_intersecting_over_the_range(
        shape: str, scale: float, request: pytest.FixtureRequest) -> None:
    medial: MedialStage = request.getfixturevalue(shape)
    thick = thicken(medial.surface, medial.axis, scale)
    assert check_closed_mesh(thick.mesh) is None
    assert thick.mesh.volume_mm3 > 0
    ratio = thick.mesh.volume_mm3 / thick.report["source_volume_mm3"]
    assert (ratio > 1.0) if scale > 1 else (ratio < 1.0)


def test_torus_minor_radius_scales(torus: MedialStage) -> None:
    thick = thicken(torus.surface, torus.axis, 1.25)
    x = thick.mesh.vertices
    minor = np.hypot(np.hypot(x[:, 0], x[:, 1]) - MAJOR, x[:, 2])
    before = torus.surface.vertices
    minor_before = np.hypot(np.hypot(before[:, 0], before[:, 1]) - MAJOR, before[:, 2])
    print(f"torus s=1.25: minor radius median {np.median(minor):.4f} "
          f"(before {np.median(minor_before):.4f})")
    assert np.median(minor) == pytest.approx(1.25 * np.median(minor_before), rel=0.02)
    assert np.percentile(np.abs(minor / (1.25 * MINOR) - 1), 95) <= 0.03


def test_scale_axis_scales_radii_and_spokes_only(torus: MedialStage) -> None:
    axis = torus.axis
    scaled = scale_axis(axis, 1.5)
    np.testing.assert_allclose(scaled.radii, 1.5 * axis.radii)
    np.testing.assert_array_equal(scaled.centers, axis.centers)
    spoke = np.linalg.norm(scaled.feature_points - scaled.centers[:, None], axis=2)
    np.testing.assert_allclose(spoke, 1.5 * np.linalg.norm(
        axis.feature_points - axis.centers[:, None], axis=2))


def test_refuses_bad_scale_and_keeps_its_input(plate: MedialStage) -> None:
    before = plate.surface.vertices.copy()
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInput):
            thicken(plate.surface, plate.axis, bad)
    thicken(plate.surface, plate.axis, 1.5)
    np.testing.assert_array_equal(plate.surface.vertices, before)


@pytest.mark.parametrize("strategy", [Strategy.FACETED, Strategy.POLYGONAL, Strategy.AUTO])
def test_reconstructed_plate_is_thicker_by_the_factor(strategy: Strategy) -> None:
    """The reconstruct stage's inputs for s = 1.25 through faceted, polygonal and auto
    (analytical first: it builds no solid from the scaled plate, so auto falls back)."""
    from pipeline_shapes import to_binary_stl

    params = ReconstructParams(strategy=strategy, thickness_scale=1.25)
    analysis = _analyse(JobInputs(to_binary_stl(box_triangles(PLATE))), params,
                        _Tracker(guard(None)))
    shape = _shape_to_cover(analysis, params, guard(None))
    recon = reconstruct(ReconstructInputs(
        mesh=shape.prepared.mesh, bodies=shape.prepared.bodies,
        reference=shape.prepared.reference, params=params, medial=shape.axis,
        mat_surface=shape.surface, ideal=analysis.ideal, decomposition=shape.decomposition))
    surface = tessellate(read_step(recon.step), 1e-3 * recon.surface.bbox_diagonal_mm)
    thickness = _plate_thickness(surface)
    lo, hi = surface.bbox
    print(f"{strategy.value}: thickness {thickness:.4f} mm, bbox {lo.round(3)} {hi.round(3)}, "
          f"{recon.check.n_faces} faces, volume {recon.check.volume_mm3:.1f} mm3 "
          f"(+{100 * (recon.check.volume_mm3 / np.prod(PLATE) - 1):.1f} %)")
    assert thickness == pytest.approx(5.0, rel=0.02)
    assert hi[0] - lo[0] == pytest.approx(PLATE[0] + 1.0, abs=0.3)
    assert hi[1] - lo[1] == pytest.approx(PLATE[1] + 1.0, abs=0.3)
    assert shape.report["scaled_reference_volume_change_pct"] == pytest.approx(26.5, abs=1.5)


def test_variant_of_a_polygonal_job_reuses_its_quad_layout() -> None:
    """The first job stores the quads its polygonal solid was built on; the s = 1.25
    variant carries them onto the thicker plate instead of running QuadriFlow, so it
    has the parent's patches, and still passes every gate."""
    from pipeline_shapes import to_binary_stl

    from pipeline.analysis import analysis_from_bytes
    from pipeline.run import run_pipeline, run_variant

    inputs = JobInputs(to_binary_stl(box_triangles(PLATE)), "plate.stl")
    params = ReconstructParams(strategy=Strategy.POLYGONAL, fea_element_size_mm=8.0)
    first = run_pipeline(inputs, params)
    assert first.state is not None
    analysis = analysis_from_bytes(first.state)
    assert analysis.quad_layout is not None and len(analysis.quad_layout.shells) == 1
    n_quads = len(analysis.quad_layout.shells[0].quads)
    variant = run_variant(analysis, inputs, dataclasses.replace(params, thickness_scale=1.25))
    attempts = variant.report["attempts"][0]["attempts"]
    print(f"first: {first.report['n_faces']} faces; variant: {variant.report['n_faces']} "
          f"faces, attempts {[a['params']['quads'] for a in attempts]}, "
          f"{variant.report['thickness_scale']['volume_change_vs_input_pct']:+.1f} % volume")
    assert attempts[0]["params"]["quads"] == "parent layout"
    assert attempts[0]["shells"][0] == {**attempts[0]["shells"][0], "n_quads": n_quads,
                                        "quad_method": "parent_layout"}
    assert variant.report["valid_solid"]
    assert variant.report["n_faces"] == first.report["n_faces"]
    surface = tessellate(read_step(variant.artifacts["model.step"]), 0.05)
    assert _plate_thickness(surface) == pytest.approx(5.0, rel=0.02)


def test_pinned_vertices_stay_and_the_rest_thickens(plate: MedialStage) -> None:
    """Ideal geometry keeps its size in a variant: pinned vertices (here the plate's
    bottom face) do not move, the top still moves out by (s - 1) r."""
    z = plate.surface.vertices[:, 2]
    pinned = z < 1e-6
    thick = thicken(plate.surface, plate.axis, 1.25, pinned)
    moved = thick.surface.vertices
    np.testing.assert_array_equal(moved[pinned], plate.surface.vertices[pinned])
    x, y = plate.surface.vertices[:, 0], plate.surface.vertices[:, 1]
    inner_top = (z > PLATE[2] - 1e-6) & (x > 20) & (x < PLATE[0] - 20) & (y > 20) & \
        (y < PLATE[1] - 20)
    assert np.median(moved[inner_top, 2]) == pytest.approx(PLATE[2] + 0.5, abs=0.05)
    assert thick.report["n_vertices_pinned"] == len(np.unique(plate.surface.vertices[pinned],
                                                              axis=0))


def test_points_on_primitives_are_found() -> None:
    from pipeline.decompose.ideal import Cylinder, IdealGeometry, Plane, on_primitives

    hole = Cylinder(name="bolt_hole_1", kind="hole", axis_point=np.zeros(3),
                    axis_dir=np.array([0.0, 0.0, 1.0]), radius_mm=3.0, extent_mm=(0.0, 5.0),
                    coverage_deg=360.0, faces=np.arange(3), rms_mm=0.01, area_mm2=94.0)
    pad = Plane(name="flange_1", point=np.array([0.0, 0.0, 10.0]),
                normal=np.array([0.0, 0.0, 1.0]),
                outline=np.array([[-5.0, -5, 10], [5, -5, 10], [5, 5, 10], [-5, 5, 10]]),
                faces=np.arange(2), rms_mm=0.01, area_mm2=100.0)
    points = np.array([[3.0, 0, 2], [0, -3.02, 4.9], [3.5, 0, 2], [3.0, 0, 7],  # hole
                       [1.0, 1, 10.01], [6.0, 0, 10], [1.0, 1, 11]])             # pad
    got = on_primitives(points, IdealGeometry((hole, pad)))
    assert got.tolist() == [True, True, False, False, False, False, False]  # planes: never

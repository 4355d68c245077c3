"""strategy=polygonal on a shell QuadriFlow cannot cover: the sliver cavity the
union-of-balls rebuild left in the pillow block at thickness scale 1.25.

QuadriFlow returns an empty mesh with NULL buffers (and no error flag) for it; the
wrapper used to dereference them ("ValueError: NULL pointer access") and every
polygonal attempt failed. Now an empty result is a ``ReconstructionFailed`` the
QuadriFlow tries record, and a cavity smaller than one quad is left out and reported.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.mesh import Mesh
from pipeline.core.topology import split_bodies
from pipeline.errors import ReconstructionFailed
from pipeline.reconstruct.polygonal import build
from pipeline.reconstruct.polygonal.quadmesh import _remesh_quadriflow, quadriflow

#: The 4-triangle void of the pillow block's 1.25 variant (mm, moved near the origin):
#: 0.75 mm across, 1e-4 mm³, outward-wound as a closed shell of its own.
SLIVER_V = np.array([[-0.00773116, -0.02315089, 0.00875991],
                     [0.00322401, 0.01001487, 0.05519205],
                     [0.00413488, 0.54381222, 0.02032246],
                     [0.01412735, -0.19963507, 0.01929495]])
SLIVER_F = np.array([[0, 1, 3], [1, 0, 2], [3, 2, 0], [1, 2, 3]])


def test_quadriflow_empty_result_is_a_reconstruction_failure_not_a_null_pointer():
    v0, f0 = SLIVER_V.copy(), SLIVER_F.copy()
    with pytest.raises(ReconstructionFailed, match="empty quad mesh .* 4 triangles"):
        _remesh_quadriflow(SLIVER_V, SLIVER_F, 64, 0)
    with pytest.raises(ReconstructionFailed, match="empty quad mesh"):
        quadriflow(SLIVER_V, SLIVER_F, 64, seed=1)
    assert np.array_equal(SLIVER_V, v0) and np.array_equal(SLIVER_F, f0)


def test_closed_quads_records_empty_quadriflow_tries_and_gives_up_cleanly():
    """Every seed is tried; the attempt fails with QuadMeshNotClosed naming the
    QuadriFlow error (the retry loop's own failure), not a ctypes ValueError."""
    with pytest.raises(build.QuadMeshNotClosed, match="QuadriFlow produced an empty"):
        build._closed_quads(Mesh(SLIVER_V, SLIVER_F), 1.0, fallback=False)


def _torus_with_sliver_cavity() -> Mesh:
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeTorus

    from pipeline.core.meshops import merge_vertices
    from pipeline.kernels.occ import tessellate

    torus = tessellate(BRepPrimAPI_MakeTorus(30.0, 8.0).Shape(), 0.3)
    welded, _ = merge_vertices(torus.vertices, torus.faces,
                               tolerance_mm=build.SPLIT_COPY_TOLERANCE_MM)
    v, f = welded.vertices, welded.faces
    # The cavity inside the tube (centre on the core circle), wound inward.
    cavity_v = SLIVER_V + [30.0, 0.0, 0.0]
    return Mesh(np.concatenate([v, cavity_v]),
                np.concatenate([f, SLIVER_F[:, ::-1] + len(v)]))


def test_build_leaves_out_a_cavity_smaller_than_a_quad_and_reports_it():
    from pipeline.kernels.occ import check_shape

    surface = _torus_with_sliver_cavity()
    bodies = split_bodies(surface)
    assert len(bodies) == 1 and len(bodies[0].cavities) == 1
    shape, info, layout = build._build(surface, bodies, 4.0, lambda *a: None, (0.0, 1.0))
    check = check_shape(shape)
    assert check.valid and check.closed and check.n_solids == 1 and check.n_shells == 1
    assert check.volume_mm3 == pytest.approx(2 * np.pi**2 * 30.0 * 8.0**2, rel=0.02)
    [dropped] = info["dropped_cavities"]
    assert dropped["n_triangles"] == 4
    assert dropped["diagonal_mm"] == pytest.approx(0.745, abs=0.001)
    assert len(layout.shells) == 1


def test_shells_at_size_keeps_a_cavity_larger_than_a_quad():
    surface = _torus_with_sliver_cavity()
    bodies = split_bodies(surface)
    shells, dropped = build._shells_at_size(surface, bodies, 0.5)  # quads below 0.745 mm
    assert [len(s) for s in shells] == [2] and dropped == []
    shells, dropped = build._shells_at_size(surface, bodies, 1.0)
    assert [len(s) for s in shells] == [1] and len(dropped) == 1


def test_polygonal_warns_about_the_void_it_left_out():
    """The strategy's report says the chosen solid lacks the sub-quad void (judge stubbed:
    only the build and the report are under test)."""
    from types import SimpleNamespace

    from pipeline.kernels.occ import check_shape
    from pipeline.params import ReconstructParams, Strategy
    from pipeline.reconstruct.contract import ReconstructInputs

    surface = _torus_with_sliver_cavity()
    inputs = ReconstructInputs(mesh=surface, bodies=tuple(split_bodies(surface)),
                               reference=surface,
                               params=ReconstructParams(strategy=Strategy.POLYGONAL))

    def judge(shape, **_):  # noqa: ANN001, ANN202
        check = check_shape(shape)
        return SimpleNamespace(passed=check.valid and check.closed, check=check,
                               n_passed=int(check.closed),
                               gates_as_dicts=lambda: [{"name": "closed",
                                                        "passed": check.closed}])

    result = build.polygonal(inputs, judge, lambda *a: None)
    judged, report = result.judged, result.as_dict()
    assert judged.passed and judged.check.n_shells == 1
    [warning] = report["warnings"]
    assert "1 internal void(s) smaller than one quad" in warning
    assert report["attempts"][0]["dropped_cavities"][0]["n_triangles"] == 4

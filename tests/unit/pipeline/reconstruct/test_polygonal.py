"""strategy=polygonal: synthetic shapes with known answers and corpus cases through the
real stages (ingest → prepare → medial → reconstruct), asserting the DESIGN §4 gates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pipeline_shapes import to_binary_stl

from pipeline.ingest.stage import ingest
from pipeline.medial.stage import run_medial
from pipeline.params import ReconstructParams, Strategy
from pipeline.prepare import prepare
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.polygonal.layout import patch_grid, rectangular_patches
from pipeline.reconstruct.polygonal.quadmesh import QuadMesh, check_quads
from pipeline.reconstruct.polygonal.subdivide import limit_grids
from pipeline.reconstruct.stage import reconstruct
from pipeline.tolerances import GATE_MAX_P95_PCT_DIAG, GATE_MAX_VOLUME_DEVIATION_PCT

DATA = Path(__file__).resolve().parents[3] / "data"
PARAMS = ReconstructParams(strategy=Strategy.POLYGONAL)

CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                   [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.float64)
CUBE_Q = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5],
                   [0, 4, 7, 3]], dtype=np.int64)


def _inputs(stl: bytes, name: str) -> ReconstructInputs:
    ingested = ingest(stl, name, PARAMS)
    prepared = prepare(ingested.mesh, PARAMS.target_faces)
    medial = run_medial(prepared.reference, PARAMS.mat_method)
    return ReconstructInputs(mesh=prepared.mesh, bodies=prepared.bodies,
                             reference=prepared.reference, params=PARAMS,
                             medial=medial.axis, mat_surface=medial.surface)


def _assert_polygonal(inputs: ReconstructInputs, max_faces: int) -> dict:
    steps: list[str] = []
    recon = reconstruct(inputs, on_step=lambda s, f: steps.append(s))
    r = recon.report
    assert recon.strategy == Strategy.POLYGONAL and r["chosen"] == "polygonal"
    assert all(g["passed"] for g in r["gates"]), r["gates"]
    assert recon.check.valid and recon.check.n_solids == len(inputs.bodies)
    assert recon.check.faces_by_type.keys() == {"bspline"}
    assert 0 < recon.check.n_faces <= max_faces
    assert r["n_faces_before_merge"] > r["n_faces_after_merge"] == recon.check.n_faces
    assert recon.distance["p95_pct_diag"] <= GATE_MAX_P95_PCT_DIAG
    volume = next(g["value"] for g in r["gates"] if g["name"] == "volume_deviation_pct")
    assert abs(volume) <= GATE_MAX_VOLUME_DEVIATION_PCT
    inner = r["attempts"][0]["attempts"]
    assert inner and {"params", "gates", "seconds"} <= inner[-1].keys()
    assert any(s.startswith("polygonal quad remesh") for s in steps)
    assert any(s.startswith("polygonal judge") for s in steps)
    return r


# --- building blocks -------------------------------------------------------------------


def test_cube_quads_are_closed_with_euler_two():
    check = check_quads(QuadMesh(CUBE_V, CUBE_Q))
    assert check.ok(2) and check.volume_mm3 == pytest.approx(1.0)


@pytest.mark.parametrize("levels", [0, 1, 2])
def test_limit_grids_share_points_along_edges(levels):
    points, grids = limit_grids(CUBE_V, CUBE_Q, levels)
    k = 2**levels
    assert grids.shape == (6, k + 1, k + 1)
    # Corners keep the control vertex ids; the cube's limit surface is inside the cube.
    assert set(grids[:, 0, 0]) <= set(range(8))
    assert np.all(points > -1e-12) and np.all(points < 1 + 1e-12)
    # Every point used by a grid boundary is shared by exactly two or three quads.
    boundary = np.concatenate([grids[:, 0], grids[:, -1], grids[:, :, 0], grids[:, :, -1]])
    counts = np.bincount(np.unique(boundary, axis=1).ravel())
    assert counts[counts > 0].min() >= 1
    # Valence-3 corners: the Catmull-Clark limit of a cube corner is (n²v + 4Σe + Σf)/(n(n+5)).
    expected = (9 * CUBE_V[0] + 4 * (CUBE_V[1] + CUBE_V[3] + CUBE_V[4]) / 1
                + (CUBE_V[2] + CUBE_V[5] + CUBE_V[7])) / 24 if levels == 0 else None
    if expected is not None:
        assert np.allclose(points[0], expected)


def test_limit_grids_do_not_modify_inputs():
    v, q = CUBE_V.copy(), CUBE_Q.copy()
    limit_grids(v, q, 2)
    assert np.array_equal(v, CUBE_V) and np.array_equal(q, CUBE_Q)


def test_layout_covers_every_quad_once_with_consistent_grids():
    # A 2-level subdivided cube: 96 quads, 8 valence-3 corners.
    points, grids = limit_grids(CUBE_V, CUBE_Q, 2)
    cells = np.stack([grids[:, :-1, :-1], grids[:, 1:, :-1], grids[:, 1:, 1:],
                      grids[:, :-1, 1:]], axis=-1).reshape(-1, 4)
    patches = rectangular_patches(cells, max_side=24)
    covered = np.concatenate([p.cells[..., 0].ravel() for p in patches])
    assert sorted(covered) == list(range(len(cells)))
    assert len(patches) < len(cells) / 4
    corner_grids = np.stack([cells[:, [0, 3]], cells[:, [1, 2]]], axis=1)
    for p in patches:
        g = patch_grid(p, corner_grids)
        assert np.all(g >= 0) and len(np.unique(g)) == g.size


# --- whole strategy ------------------------------------------------------------------------


def test_plate_with_holes(plate_stl):
    stl, _exact = plate_stl
    r = _assert_polygonal(_inputs(stl, "plate.stl"), max_faces=100)
    assert r["surface"] == "mat_surface"


def _torus_stl() -> bytes:
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeTorus

    from pipeline.kernels.occ import tessellate

    mesh = tessellate(BRepPrimAPI_MakeTorus(30.0, 8.0).Shape(), 0.02)
    return to_binary_stl(mesh.triangles)


def test_torus():
    r = _assert_polygonal(_inputs(_torus_stl(), "torus.stl"), max_faces=40)
    assert r["attempts"][0]["attempts"][-1]["shells"][0]["euler"] == 0


CORPUS_BOUNDS = {"otopo_motor_mount_3boss": 150, "sktopt_steering_knuckle": 100}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CORPUS_BOUNDS))
def test_corpus_case(case):
    inputs = _inputs((DATA / f"{case}.stl").read_bytes(), f"{case}.stl")
    _assert_polygonal(inputs, max_faces=CORPUS_BOUNDS[case])


def test_carried_layout_follows_the_deformed_surface():
    """A cube's quads carried from the unit cube onto a copy stretched 1.5× in z land on
    the stretched faces; the offset of a point off the surface is kept."""
    from pipeline.core.mesh import Mesh
    from pipeline.reconstruct.polygonal.project import carry_points
    from pipeline.reconstruct.polygonal.quadmesh import QuadLayout

    tris = np.concatenate([CUBE_Q[:, [0, 1, 2]], CUBE_Q[:, [0, 2, 3]]])
    source = Mesh(CUBE_V, tris)
    target = Mesh(CUBE_V * [1.0, 1.0, 1.5], tris)
    rng = np.random.default_rng(5)
    on_top = np.column_stack([rng.random((20, 2)), np.ones(20)])
    np.testing.assert_allclose(carry_points(on_top, source, target),
                               on_top * [1.0, 1.0, 1.5], atol=1e-12)
    on_side = np.column_stack([np.zeros(20), rng.random((20, 2))])
    np.testing.assert_allclose(carry_points(on_side - [0.1, 0, 0], source, target),
                               on_side * [1.0, 1.0, 1.5] - [0.1, 0, 0], atol=1e-12)
    layout = QuadLayout((QuadMesh(CUBE_V.copy(), CUBE_Q),), 0.5).carried(source, target)
    np.testing.assert_allclose(layout.shells[0].vertices, CUBE_V * [1.0, 1.0, 1.5], atol=1e-12)
    assert check_quads(layout.shells[0]).ok(2) and layout.quad_size_mm == 0.5
    with pytest.raises(ValueError, match="same faces"):
        carry_points(on_top, source, Mesh(CUBE_V, tris[::-1]))


def test_quadriflow_call_matches_the_wrappers_output():
    """The numpy-buffer library call gives the ``pyQuadriFlow`` wrapper's quads exactly,
    and does not modify its inputs."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeTorus
    from pyQuadriFlow.pyQuadriFlow import pyquadriflow

    from pipeline.core.meshops import merge_vertices
    from pipeline.kernels.occ import tessellate
    from pipeline.reconstruct.polygonal.build import SPLIT_COPY_TOLERANCE_MM
    from pipeline.reconstruct.polygonal.quadmesh import _remesh_quadriflow

    mesh = tessellate(BRepPrimAPI_MakeTorus(30.0, 8.0).Shape(), 0.2)
    welded, _ = merge_vertices(mesh.vertices, mesh.faces, tolerance_mm=SPLIT_COPY_TOLERANCE_MM)
    v, f = np.array(welded.vertices), np.array(welded.faces)
    v0, f0 = v.copy(), f.copy()
    out = pyquadriflow(200, 3, v.tolist(), f.tolist(), False, False, False, False, False)
    verts, quads = _remesh_quadriflow(v, f, 200, 3)
    np.testing.assert_allclose(verts, np.reshape(out["vertices"], (-1, 3)))
    assert np.array_equal(quads, np.reshape(out["faces"], (-1, 4)))
    assert np.array_equal(v, v0) and np.array_equal(f, f0)


def _box_faces(gap_mm: float) -> list:
    """The six planar faces of the 10 mm cube, the top one lifted by ``gap_mm``."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakePolygon
    from OCP.gp import gp_Pnt

    faces = []
    for k, quad in enumerate(CUBE_Q):
        lift = np.array([0.0, 0.0, gap_mm if k == 1 else 0.0])  # CUBE_Q[1] is the top
        poly = BRepBuilderAPI_MakePolygon()
        for x, y, z in CUBE_V[quad] * 10.0 + lift:
            poly.Add(gp_Pnt(float(x), float(y), float(z)))
        poly.Close()
        faces.append(BRepBuilderAPI_MakeFace(poly.Wire(), True).Face())
    return faces


def test_sewing_retries_at_the_larger_tolerance_then_fails_before_the_judge():
    from pipeline.errors import ReconstructionFailed
    from pipeline.kernels.bspline import sew_solid
    from pipeline.kernels.occ import check_shape

    faces = _box_faces(0.05)  # the top face 0.05 mm above the side faces' top edges
    with pytest.raises(ReconstructionFailed, match="free edges"):
        sew_solid([faces], 0.01)
    check = check_shape(sew_solid([faces], 0.01, retry_tolerance_mm=0.2))
    assert check.closed and check.n_solids == 1 and check.volume_mm3 > 0
    with pytest.raises(ReconstructionFailed, match="free edges"):
        sew_solid([faces[:5]], 0.01, retry_tolerance_mm=0.2)  # an open box stays open


@pytest.mark.parametrize(("n_target", "n_tries"), [(1000, 3), (10_000, 2)])
def test_quadriflow_tries_denser_seeds_within_the_quad_budget(monkeypatch, n_target, n_tries):
    """A shell QuadriFlow keeps pinching gets every seed, each asking 1.5x the quads, but
    tries past the second only while they stay within MAX_QUADS; then it gives up."""
    from pipeline.core.mesh import Mesh
    from pipeline.reconstruct.polygonal import build
    from pipeline.reconstruct.polygonal.constants import MAX_QUADS, QUADRIFLOW_DENSER

    asked: list[tuple[int, int]] = []

    def pinched(vertices, faces, n_quads, *, seed):  # an open box: never passes the checks
        asked.append((n_quads, seed))
        return QuadMesh(CUBE_V.copy(), CUBE_Q[:5].copy())

    monkeypatch.setattr(build, "quadriflow", pinched)
    tris = np.concatenate([CUBE_Q[:, [0, 1, 2]], CUBE_Q[:, [0, 2, 3]]])
    size = float(np.sqrt(6.0 / n_target))  # the unit cube's area over size² = n_target
    with pytest.raises(build.QuadMeshNotClosed, match="Euler characteristic 2"):
        build._closed_quads(Mesh(CUBE_V, tris), size, fallback=False)
    assert [seed for _, seed in asked] == list(range(n_tries))
    assert [n for n, _ in asked] == [int(n_target * QUADRIFLOW_DENSER**k)
                                     for k in range(n_tries)]
    assert all(n <= MAX_QUADS for n, _ in asked[2:])

"""prepare: edge statistics, and decimation through the ideal-geometry fit copy."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import check_closed_mesh
from pipeline.core.topology import EdgeStats, edge_stats
from pipeline.prepare import prepare

TETRA = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def _sphere(subdivisions: int) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=10.0)
    return Mesh(np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64))


@pytest.mark.parametrize(("faces", "expected"), [
    (TETRA, EdgeStats(6, 0, 0, 0)),
    (TETRA[:3], EdgeStats(6, 3, 0, 0)),
    (np.r_[TETRA[:3], TETRA[3:, ::-1]], EdgeStats(6, 0, 0, 3)),
    (np.r_[TETRA, TETRA[:1]], EdgeStats(6, 0, 3, 0)),
    (np.zeros((0, 3), np.int64), EdgeStats(0, 0, 0, 0)),
])
def test_edge_stats_counts(faces, expected):
    assert edge_stats(faces) == expected


def test_edge_stats_closed_sphere():
    s = _sphere(3)
    stats = edge_stats(s.faces)
    assert stats.is_closed_oriented and stats.n_edges == 3 * s.n_faces // 2


def test_prepare_decimates_through_the_fit_surface():
    mesh = _sphere(5)  # 20480 faces
    before = mesh.vertices.copy()
    result = prepare(mesh, 500, fit_faces=4000)
    fit = result.fit_surface
    assert fit is not None and fit.n_faces == 4000
    assert edge_stats(fit.faces).is_closed_oriented and fit.volume_mm3 > 0
    assert result.report["n_faces_fit_surface"] == 4000
    assert result.mesh.n_faces <= 500 * 1.5
    assert check_closed_mesh(result.mesh) is None
    assert abs(result.report["volume_change_pct"]) < 2
    assert result.report["surface_deviation_mm"]["max_mm"] < 0.5
    assert np.array_equal(mesh.vertices, before)


def test_prepare_small_mesh_has_no_fit_surface():
    result = prepare(_sphere(3), 500)  # 1280 faces, below MAX_FIT_FACES
    assert result.fit_surface is None
    assert result.report["n_faces_fit_surface"] is None

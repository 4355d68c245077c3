"""Thin members keep their volume through prepare (repair, decimation) and the MAT
surface (remesh, Taubin smoothing): a voxel frame of bars three voxels thick,
marching cubes of its cells, no smoothing (#15) — each stage's change is bounded
(≤ 1 %) and reported step by step."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from skimage.measure import marching_cubes

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import merge_vertices, orient_outward
from pipeline.core.topology import edge_stats
from pipeline.medial.remesh import remesh_for_mat, restore_volume
from pipeline.prepare import prepare
from pipeline.tolerances import MAT_MAX_VOLUME_CHANGE_PCT, PREPARE_MAX_VOLUME_CHANGE_PCT


def _voxel_frame() -> Mesh:
    """60 x 2 x 20 mm of 1 mm voxels: two chords 3 voxels deep, six verticals and five
    diagonals 3 voxels wide, 2 voxels through; marching cubes at the cells' boundary."""
    cells = np.zeros((60, 2, 20), bool)
    cells[:, :, 0:3] = cells[:, :, 17:20] = True
    for x0 in range(0, 60, 12):
        cells[x0:x0 + 3] = True
        for z in range(20):
            x = x0 + round(z * 12 / 20)
            cells[x:x + 3, :, z] = True
    cells[57:60] = True
    vertices, faces, _, _ = marching_cubes(np.pad(cells, 1).astype(float), 0.5)
    mesh, _ = merge_vertices(vertices - 1.0, faces[:, ::-1], tolerance_mm=1e-9)
    return orient_outward(mesh)


@pytest.fixture(scope="module")
def frame() -> Mesh:
    mesh = _voxel_frame()
    stats = edge_stats(mesh.faces)
    assert stats.is_closed_oriented
    assert mesh.n_vertices - stats.n_edges + mesh.n_faces <= 2 - 2 * 6  # genus >= 6
    return mesh


def test_decimation_stops_where_the_volume_would_go(frame: Mesh) -> None:
    prepared = prepare(frame, 600)
    report = prepared.report
    assert abs(report["volume_change_pct"]) <= PREPARE_MAX_VOLUME_CHANGE_PCT
    first = report["decimation_attempts"][0]
    # 600 faces lose more than the limit: refused, a finer mesh kept
    assert first["target_faces"] == 600 and "the volume changed by" in first["problem"]
    assert abs(first["volume_change_pct"]) > PREPARE_MAX_VOLUME_CHANGE_PCT
    assert 600 < prepared.mesh.n_faces < frame.n_faces
    steps = report["volume_change_pct_by_step"]
    assert set(steps) == {"repair", "decimate"}
    assert sum(steps.values()) == pytest.approx(report["volume_change_pct"], abs=1e-3)


def test_the_mat_surface_keeps_the_frames_volume(frame: Mesh) -> None:
    report = remesh_for_mat(frame).report
    steps = report["volume_change_pct_by_step"]
    # Taubin smoothing grows the staircase (+2.1 % when measured); the walls move back
    assert steps["smooth"] > MAT_MAX_VOLUME_CHANGE_PCT
    assert abs(report["volume_change_pct"]) <= MAT_MAX_VOLUME_CHANGE_PCT
    assert -0.05 < report["volume_restore_offset_mm"] < 0.0


def test_restore_volume_moves_every_wall_by_one_offset() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    grown = Mesh(sphere.vertices * 1.03, sphere.faces)
    target = float(Mesh(sphere.vertices, sphere.faces).volume_mm3)
    restored, offset = restore_volume(grown, target)
    assert restored.volume_mm3 == pytest.approx(target, rel=1e-4)
    assert offset == pytest.approx(-0.3, abs=0.01)
    radii = np.linalg.norm(restored.vertices, axis=1)
    assert np.ptp(radii) < 1e-4  # every vertex moved alike (normals nearly radial)
    within = Mesh(sphere.vertices * 1.002, sphere.faces)
    assert restore_volume(within, target) == (within, 0.0)

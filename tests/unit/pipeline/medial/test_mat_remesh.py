"""The MAT input remesh of large facets: short-edge collapse, coarse-to-fine stages.

Known answers: the 60 x 40 x 10 mm box with a d = 10 mm through hole (box_hole_shapes)
has its medial sheet at z = 5 with r = 5 away from the walls and the hole.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from box_hole_shapes import (
    BOX_SIZE,
    FINE_AROUND,
    HOLE_CENTRE,
    HOLE_RADIUS,
    box_with_hole_mesh,
    box_with_hole_volume_mm3,
)

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import weld
from pipeline.core.topology import edge_stats
from pipeline.medial.collapse import collapse_short_edges
from pipeline.medial.compute import medial_axis
from pipeline.medial.remesh import remesh_for_mat, remesh_stages
from pipeline.tolerances import (
    MAT_COARSE_LEVELS,
    MAT_COARSE_STAGE_SCALE,
    MAT_MAX_VERTICES,
    MAT_REMESH_ITERATIONS,
    MAT_SHARP_EDGE_DEG,
)


def _euler(mesh: Mesh) -> int:
    return mesh.n_vertices - edge_stats(mesh.faces).n_edges + mesh.n_faces


@pytest.fixture(scope="module")
def coarse_box_mat():
    mesh = box_with_hole_mesh()
    return mesh, remesh_for_mat(mesh)


def test_box_helper_is_a_closed_solid_with_the_exact_volume():
    for n_around in (158, FINE_AROUND):
        mesh = box_with_hole_mesh(n_around)
        assert edge_stats(mesh.faces).is_closed_oriented
        assert _euler(mesh) == 0  # one through hole: genus 1
        chord_loss = np.pi * HOLE_RADIUS**2 * BOX_SIZE[2] * (2 * np.pi / n_around) ** 2 / 6
        assert mesh.volume_mm3 == pytest.approx(box_with_hole_volume_mm3(), abs=2 * chord_loss)
    assert box_with_hole_mesh().n_faces == 1280
    assert box_with_hole_mesh(FINE_AROUND).n_faces == 20016


def test_remesh_of_the_coarse_box_is_within_budget_and_near_the_target(coarse_box_mat):
    mesh, mat_in = coarse_box_mat
    rep = mat_in.report
    target = rep["target_edge_mm"]
    assert len(rep["stages"]) > 1  # the 31 mm facets take the coarse-to-fine route
    assert rep["stages"][-1]["target_edge_mm"] == pytest.approx(target)
    assert rep["n_vertices"] <= MAT_MAX_VERTICES
    edges = mat_in.mesh.edge_lengths
    assert 0.75 * target <= np.median(edges) <= 1.25 * target
    assert edges.max() <= 2.0 * target
    # one closed genus-1 surface once the sharp-edge copies are welded back
    welded = weld(mat_in.mesh.triangles, tolerance_mm=1e-9)
    assert edge_stats(welded.faces).is_closed_oriented and _euler(welded) == 0
    assert set(rep["seconds"]) == {"collapse", "remesh", "smooth", "normals", "report"}
    assert abs(rep["volume_change_pct"]) < 0.1
    assert rep["surface_deviation_mm"]["max_mm"] < 0.1


def test_box_with_hole_medial_radii_are_half_the_thickness(coarse_box_mat):
    _, mat_in = coarse_box_mat
    axis = medial_axis(mat_in.mesh, mat_in.normals).axis
    c, r = axis.centers, axis.radii
    from_hole = np.hypot(c[:, 0] - HOLE_CENTRE[0], c[:, 1] - HOLE_CENTRE[1])
    plate = ((c[:, 0] > 8) & (c[:, 0] < BOX_SIZE[0] - 8) & (c[:, 1] > 8)
             & (c[:, 1] < BOX_SIZE[1] - 8) & (from_hole > 2 * HOLE_RADIUS + 2))
    assert plate.sum() > 1000
    # measured 0.012 mm (p95) on both the old and the new remesh; the bound is 0.5 % of r
    assert np.percentile(np.abs(r[plate] - 5.0), 95) <= 0.025
    assert np.percentile(np.abs(c[plate, 2] - 5.0), 95) <= 0.025
    # the hole wall stays round: its vertices within 0.02 mm of r
    v = np.asarray(mat_in.mesh.vertices)
    radial = np.hypot(v[:, 0] - HOLE_CENTRE[0], v[:, 1] - HOLE_CENTRE[1])
    wall = (radial < HOLE_RADIUS + 0.2) & (v[:, 2] > 1.0) & (v[:, 2] < BOX_SIZE[2] - 1.0)
    assert wall.sum() > 100
    assert np.abs(radial[wall] - HOLE_RADIUS).max() <= 0.02


def test_remesh_of_the_fine_box_collapses_its_slivers_first():
    mesh = box_with_hole_mesh(FINE_AROUND)
    mat_in = remesh_for_mat(mesh)
    rep = mat_in.report
    assert rep["n_collapsed_edges"] > 5000
    edges = mat_in.mesh.edge_lengths
    target = rep["target_edge_mm"]
    assert 0.75 * target <= np.median(edges) <= 1.25 * target
    assert edges.max() <= 2.0 * target
    assert abs(rep["volume_change_pct"]) < 0.1


def test_collapse_keeps_corners_rims_and_topology():
    mesh = box_with_hole_mesh(FINE_AROUND)
    before = np.array(mesh.vertices)
    out, n = collapse_short_edges(mesh, 0.2, sharp_deg=MAT_SHARP_EDGE_DEG, max_turn_deg=10.0)
    assert np.array_equal(mesh.vertices, before)  # input untouched
    assert n > 5000 and out.n_faces < mesh.n_faces / 5
    assert edge_stats(out.faces).is_closed_oriented and _euler(out) == 0
    # kept vertices are input vertices: none moved
    key = {tuple(p) for p in before}
    assert all(tuple(p) in key for p in np.asarray(out.vertices))
    # the box's 8 corners are corners (three sharp edges): all kept
    sx, sy, sz = BOX_SIZE
    for corner in np.array([[x, y, z] for x in (0, sx) for y in (0, sy) for z in (0, sz)]):
        assert np.min(np.linalg.norm(out.vertices - corner, axis=1)) == 0.0
    # rim chords stay short: every hole-wall vertex is a rim vertex of the input
    radial = np.hypot(out.vertices[:, 0] - HOLE_CENTRE[0], out.vertices[:, 1] - HOLE_CENTRE[1])
    assert np.allclose(radial[radial < HOLE_RADIUS + 0.01], HOLE_RADIUS)
    assert out.volume_mm3 == pytest.approx(mesh.volume_mm3, rel=2e-4)
    assert out.edge_lengths.min() >= 0.1  # chains of 0.0126 mm chords merged


def test_collapse_leaves_small_or_coarse_meshes_alone():
    tetra = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
                 np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    assert collapse_short_edges(tetra, 10.0, sharp_deg=45.0, max_turn_deg=10.0) == (tetra, 0)
    box = box_with_hole_mesh()
    assert collapse_short_edges(box, 0.0, sharp_deg=45.0, max_turn_deg=10.0) == (box, 0)
    # nothing shorter than the threshold: the same mesh comes back
    assert collapse_short_edges(box, 0.15, sharp_deg=45.0, max_turn_deg=10.0)[1] == 0


def test_remesh_stages_split_long_edges_on_the_coarse_levels():
    assert remesh_stages(1.5, 1.0) == [(1.0, MAT_REMESH_ITERATIONS)]
    assert remesh_stages(5.0, 1.0) == [(1.0, MAT_REMESH_ITERATIONS)]
    for longest in (6.0, 31.0, 500.0):
        stages = remesh_stages(longest, 1.0)
        assert len(stages) >= 2 and stages[-1][0] == 1.0
        assert len(stages) - 1 <= MAT_COARSE_LEVELS
        coarse, first = stages[0]
        # the first stage's passes halve its long edges down to 4/3 of its target
        assert longest / 2**first <= 4.0 / 3.0 * coarse
        assert [t for t, _ in stages] == sorted((t for t, _ in stages), reverse=True)
        # each coarse stage halves to the next one
        scaled = [t / MAT_COARSE_STAGE_SCALE for t, _ in stages[:-1]]
        assert all(math.log2(t) == pytest.approx(round(math.log2(t))) for t in scaled)
        assert all(a == pytest.approx(2 * b) for a, b in zip(scaled[:-1], scaled[1:], strict=True))


def test_remesh_gives_the_same_mesh_whatever_ran_before():
    """pymeshlab keeps a parameter a call passed as the next call's default
    (tests/unit/pipeline/core/test_meshlab.py): the MAT remesh of a plate must come out
    the same after another remesh and after a raw call with other parameters."""
    import pymeshlab
    from ideal_shapes import voxel_drilled_plate

    from pipeline.core.meshops import to_meshset

    plate = voxel_drilled_plate(h=0.5)
    first = remesh_for_mat(plate)
    assert len(first.report["stages"]) == 1
    remesh_for_mat(box_with_hole_mesh())
    to_meshset(plate).meshing_isotropic_explicit_remeshing(
        iterations=1, targetlen=pymeshlab.PureValue(3.0), featuredeg=10.0, checksurfdist=False,
        maxsurfdist=pymeshlab.PureValue(1e-3), smoothflag=False)
    again = remesh_for_mat(plate)
    assert np.array_equal(first.mesh.vertices, again.mesh.vertices)
    assert np.array_equal(first.mesh.faces, again.mesh.faces)

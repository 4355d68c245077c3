"""The one weld (pipeline/core/meshops.py), the one boundary-loop walk
(pipeline/core/topology.py) and the self-intersection count: known answers on a square,
a tetrahedron and triangles placed through it."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import merge_vertices, self_intersecting_faces, weld
from pipeline.core.topology import boundary_loops

#: the unit square in z = 0 as two triangles sharing the edge (1, 0, 0)-(0, 1, 0)
SQUARE = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                   [[1, 0, 0], [1, 1, 0], [0, 1, 0]]], dtype=float)
TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def test_weld_two_triangles_sharing_an_edge_gives_four_vertices():
    mesh = weld(SQUARE)
    assert mesh.n_vertices == 4 and mesh.n_faces == 2
    # vertices in lexicographic order, faces keep their corners
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(mesh.faces, [[0, 2, 1], [2, 3, 1]])
    np.testing.assert_array_equal(mesh.triangles, SQUARE)


def test_weld_merges_jitter_within_the_tolerance_only():
    jittered = SQUARE.copy()
    jittered[1, 0] += [2e-7, -3e-7, 1e-7]  # the second copy of (1, 0, 0), within 1e-6
    jittered[1, 2] += [0.0, 4e-6, 0.0]  # the second copy of (0, 1, 0), beyond it
    mesh = weld(jittered, tolerance_mm=1e-6)
    assert mesh.n_vertices == 5
    # the first corner of a cell is its position
    np.testing.assert_array_equal(mesh.vertices[mesh.faces[1, 0]], [1, 0, 0])
    assert weld(jittered, tolerance_mm=1e-5).n_vertices == 4
    assert weld(jittered, tolerance_mm=0.0).n_vertices == 6


def test_weld_does_not_modify_its_input():
    soup = SQUARE.copy()
    soup[1, 0] += 1e-7
    before = soup.copy()
    weld(soup)
    np.testing.assert_array_equal(soup, before)
    vertices, faces = TETRA_V.copy(), TETRA_F.copy()
    merge_vertices(vertices, faces, tolerance_mm=1e-9, drop_collapsed=True)
    np.testing.assert_array_equal(vertices, TETRA_V)
    np.testing.assert_array_equal(faces, TETRA_F)


def test_weld_empty_and_bad_input():
    assert weld(np.zeros((0, 3, 3))).n_faces == 0
    with pytest.raises(ValueError):
        merge_vertices(np.zeros((3, 2)), np.array([[0, 1, 2]]), tolerance_mm=1e-6)
    with pytest.raises(ValueError):
        weld(SQUARE, tolerance_mm=-1.0)


def test_merge_vertices_maps_every_input_vertex():
    # the tetrahedron with vertex 1 split in two copies and an unused vertex 5
    vertices = np.concatenate([TETRA_V, [[1, 0, 0], [9, 9, 9]]])
    faces = TETRA_F.copy()
    faces[2, 0] = 4  # face (1, 2, 3) uses the copy
    mesh, old_to_new = merge_vertices(vertices, faces, tolerance_mm=0.0)
    assert mesh.n_vertices == 4 and mesh.n_faces == 4
    assert old_to_new[1] == old_to_new[4] and old_to_new[5] == -1
    np.testing.assert_array_equal(mesh.vertices[old_to_new[:5]], vertices[:5])
    np.testing.assert_array_equal(mesh.faces, old_to_new[faces])


def test_merge_vertices_drops_collapsed_faces_on_request():
    vertices = np.concatenate([TETRA_V, [[1e-12, 0, 0]]])
    faces = np.concatenate([TETRA_F, [[0, 4, 1]]])  # collapses onto vertex 0
    assert merge_vertices(vertices, faces, tolerance_mm=1e-9)[0].n_faces == 5
    mesh, old_to_new = merge_vertices(vertices, faces, tolerance_mm=1e-9, drop_collapsed=True)
    assert mesh.n_faces == 4 and old_to_new[4] == old_to_new[0]


def test_boundary_loops_of_a_square_is_one_loop_of_four():
    mesh = weld(SQUARE)
    loops, closed = boundary_loops(mesh.faces)
    assert len(loops) == 1 and closed == [True]
    assert sorted(loops[0].tolist()) == [0, 1, 2, 3]
    # in the faces' winding: consecutive loop vertices are directed face edges
    directed = {tuple(e) for f in mesh.faces.tolist() for e in zip(f, f[1:] + f[:1], strict=True)}
    ring = loops[0].tolist()
    assert all((a, b) in directed for a, b in zip(ring, ring[1:] + ring[:1], strict=True))


def test_boundary_loops_of_a_closed_tetrahedron_is_none():
    assert boundary_loops(TETRA_F) == ([], [])
    assert boundary_loops(np.zeros((0, 3), dtype=np.int64)) == ([], [])


def test_self_intersecting_faces_counts_the_faces_a_sliver_pierces():
    # a small upright triangle through the bottom face (z = 0) of the tetrahedron, inside
    # it otherwise: it and that face cross, nothing else
    sliver = np.array([[0.2, 0.2, -0.1], [0.3, 0.2, 0.1], [0.2, 0.3, 0.1]])
    mesh = Mesh(np.vstack([TETRA_V, sliver]), np.vstack([TETRA_F, [[4, 5, 6]]]))
    assert self_intersecting_faces(Mesh(TETRA_V, TETRA_F)) == 0
    assert self_intersecting_faces(mesh) == 2


def test_self_intersecting_faces_ignores_coplanar_neighbours_that_do_not_overlap():
    # two disjoint triangles of a flat plate top, as prepare met them on a decimated rib
    # plate (pymeshlab's check flagged them after another pipeline run in the process)
    top = np.array([[51.7613, 14.9806, 6.0], [47.8969, 19.2355, 6.0], [46.9957, 16.9212, 6.0],
                    [54.2227, 20.1396, 6.0], [50.705, 18.6972, 6.0], [55.4761, 16.2871, 6.0]])
    assert self_intersecting_faces(Mesh(top, np.array([[0, 1, 2], [3, 4, 5]]))) == 0
    # an upright triangle through the first one's middle does cross it
    upright = np.vstack([top[:3], [[48.5, 17.0, 5.0], [49.5, 17.0, 5.0], [49.0, 17.0, 7.0]]])
    assert self_intersecting_faces(Mesh(upright, np.array([[0, 1, 2], [3, 4, 5]]))) == 2


def test_planar_regions_of_a_polyhedron_and_a_tessellated_cylinder():
    import trimesh

    from pipeline.core.topology import planar_regions

    assert planar_regions(Mesh(TETRA_V, TETRA_F), max_turn_deg=0.01) == 4
    cube = trimesh.creation.box(extents=(2.0, 3.0, 4.0)).subdivide().subdivide()
    assert planar_regions(Mesh(np.asarray(cube.vertices), np.asarray(cube.faces)),
                          max_turn_deg=0.01) == 6
    rod = trimesh.creation.cylinder(radius=1.0, height=5.0, sections=24)
    rod_mesh = Mesh(np.asarray(rod.vertices), np.asarray(rod.faces))
    assert planar_regions(rod_mesh, max_turn_deg=0.01) == 24 + 2  # each facet, two caps
    assert planar_regions(rod_mesh, max_turn_deg=20.0) == 3  # 15 degrees between facets

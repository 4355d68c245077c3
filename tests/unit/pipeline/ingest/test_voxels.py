"""Voxel-face soups rebuilt into closed oriented surfaces (pipeline.ingest.voxels) and
read through ingest, in the dialect the solvers write."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.mesh import signed_volume
from pipeline.core.topology import edge_stats, mesh_shells
from pipeline.ingest.stage import ingest
from pipeline.ingest.voxels import rebuild_voxel_soup
from pipeline.params import ReconstructParams
from tests.conftest import corpus_file
from tests.unit.pipeline.ingest.voxel_soups import bare_ascii, soup_triangles


def _l_bracket() -> np.ndarray:
    cells = np.zeros((6, 3, 6), dtype=bool)
    cells[:, :, :2] = True  # horizontal leg
    cells[:2, :, :] = True  # vertical leg
    return cells


def _checkerboard_plate(n: int = 8) -> np.ndarray:
    """One cell thick; cells touch only along edges, as a perforated TO plate does."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return ((i + j) % 2 == 0)[:, :, None]


@pytest.mark.parametrize("internal_faces", [False, True])
def test_a_soup_with_random_windings_is_rebuilt_exactly(internal_faces: bool) -> None:
    cells = _l_bracket()
    rng = np.random.default_rng(7)
    tris = soup_triangles(cells, (2.0, 1.5, 2.5), rng=rng, internal_faces=internal_faces,
                          origin=(3.0, -1.0, 0.5))
    assert not edge_stats(np.arange(3 * len(tris)).reshape(-1, 3)).is_closed  # a soup
    rebuilt = rebuild_voxel_soup(tris)
    assert rebuilt is not None
    mesh = rebuilt.mesh
    stats = edge_stats(mesh.faces)
    assert stats.is_closed_oriented and stats.n_nonmanifold == 0
    cell_volume = 2.0 * 1.5 * 2.5
    assert rebuilt.n_cells == int(cells.sum())
    assert signed_volume(mesh.triangles) == pytest.approx(cells.sum() * cell_volume, rel=1e-9)
    assert rebuilt.n_edge_contacts == 0 and rebuilt.filler_volume_mm3 == 0
    internal = 2 * (int((cells[1:] & cells[:-1]).sum()) + int((cells[:, 1:] & cells[:, :-1]).sum())
                    + int((cells[:, :, 1:] & cells[:, :, :-1]).sum()))
    assert rebuilt.n_internal_faces == (internal // 2 if internal_faces else 0)
    np.testing.assert_allclose(mesh.bbox, [[3.0, -1.0, 0.5], [15.0, 3.5, 15.5]])


def test_cells_touching_only_along_edges_are_welded_into_one_body() -> None:
    cells = _checkerboard_plate(6)
    tris = soup_triangles(cells, (1.0, 1.0, 0.3), rng=np.random.default_rng(3))
    rebuilt = rebuild_voxel_soup(tris)
    assert rebuilt is not None
    stats = edge_stats(rebuilt.mesh.faces)
    assert stats.is_closed_oriented and stats.n_nonmanifold == 0
    contacts = 5 * 5  # one edge along z at every inner grid point of the checkerboard
    assert rebuilt.n_edge_contacts == contacts
    quarter = 1.0 * 1.0 * 0.3 / 4
    assert rebuilt.filler_volume_mm3 == pytest.approx(contacts * quarter)
    assert rebuilt.volume_mm3 == pytest.approx(cells.sum() * 0.3 + contacts * quarter)
    assert signed_volume(rebuilt.mesh.triangles) == pytest.approx(rebuilt.volume_mm3)
    assert len(mesh_shells(rebuilt.mesh).bodies()) == 1


def test_what_is_no_voxel_soup_is_left_alone() -> None:
    rng = np.random.default_rng(1)
    tris = soup_triangles(_l_bracket(), rng=rng)
    # half a square missing is no loss (the other half marks it); a whole one is a hole
    assert rebuild_voxel_soup(tris[1:]) is not None
    centre = tris.mean(axis=1)
    axis = int(np.abs(np.cross(tris[0, 1] - tris[0, 0], tris[0, 2] - tris[0, 0])).argmax())
    in_plane = np.abs(tris[:, :, axis] - tris[0, 0, axis]).max(axis=1) < 1e-9
    square = in_plane & np.all(np.abs(centre - centre[0]) < 0.5, axis=1)
    assert square.sum() == 2
    assert rebuild_voxel_soup(tris[~square]) is None
    tilted = tris.copy()
    tilted[0, 0] += [0.0, 0.0, 0.3]
    assert rebuild_voxel_soup(tilted) is None
    off_grid = tris.copy()
    off_grid[tris[:, :, 0] == tris[:, :, 0].max()] += [0.37, 0.0, 0.0]  # one plane moved
    assert rebuild_voxel_soup(off_grid) is None
    assert rebuild_voxel_soup(tris[:4]) is None


def test_a_bare_loop_ascii_plate_in_several_blocks_goes_through_ingest() -> None:
    cells = _checkerboard_plate(8)
    cells[2:6, 2:6] = True  # a solid patch in the middle
    tris = soup_triangles(cells, (1.0, 1.0, 0.3), rng=np.random.default_rng(5),
                          internal_faces=True)
    data = bare_ascii(tris, blocks=3, crlf=True, upper=True)
    result = ingest(data, "toOptix_plate.stl", ReconstructParams())
    r = result.report
    assert r["edges"]["watertight"] and r["n_bodies"] == 1 and r["n_bodies_input"] == 1
    assert r["voxel_rebuild"]["n_cells"] == int(cells.sum())
    assert r["voxel_rebuild"]["n_edge_contacts"] > 0
    assert any("soup of voxel faces" in w and "welded" in w for w in r["warnings"])
    assert r["volume_mm3"] == pytest.approx(r["voxel_rebuild"]["volume_mm3"])


def test_a_closed_voxel_mesh_is_not_rebuilt() -> None:
    tris = soup_triangles(np.ones((2, 2, 2), bool), rng=np.random.default_rng(0),
                          flip_fraction=0.0)
    r = ingest(bare_ascii(tris), "cube.stl", ReconstructParams()).report
    assert r["voxel_rebuild"] is None and r["warnings"] == []


@pytest.mark.slow
def test_the_corpus_voxel_soup_bracket_is_one_closed_body() -> None:
    data = corpus_file("pytopo3d_voxel_soup_bracket.stl").read_bytes()
    r = ingest(data, "pytopo3d_voxel_soup_bracket.stl", ReconstructParams()).report
    assert r["edges"]["watertight"] and r["edges"]["n_nonmanifold"] == 0
    assert r["n_bodies"] == 1
    v = r["voxel_rebuild"]
    assert v["n_cells"] == 1385 and v["cell_mm"] == pytest.approx([2.0, 2.0, 2.0])
    assert v["n_edge_contacts"] == 183  # the edges shared by four triangles
    assert v["volume_mm3"] == pytest.approx(1385 * 8.0 + v["filler_volume_mm3"])

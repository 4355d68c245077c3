"""FEA mesh files: groups in .inp/.msh, .vtu and .bdf read back, quadratic fallback."""

from __future__ import annotations

import numpy as np
import pytest
from fea_shapes import bar, occ_step, thin_tube

from pipeline.core.mesh import Mesh
from pipeline.export.fea.artifacts import fea_artifacts
from pipeline.export.fea.formats import fea_files
from pipeline.export.fea.mesh import fea_mesh
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.export.fea.tets import skin_triangles
from pipeline.ingest.loadcase import parse_load_case
from pipeline.kernels.gmsh import GMSH_LOCK

BAR_CASE = b"""{"supports": [{"type": "fixed", "region": {"box": [-1, -1, -1, 0.01, 5, 5]}}],
 "loads": [{"region": {"box": [39.99, -1, -1, 41, 5, 5]}, "force_N": [0, 0, -10]}],
 "material": {"E_MPa": 70000, "nu": 0.3}}"""


@pytest.fixture(scope="module")
def bar_mesh():
    return fea_mesh(occ_step(bar), element_size_mm=2.0)


@pytest.fixture(scope="module")
def bar_files(bar_mesh):
    files, counts = fea_artifacts(bar_mesh, parse_load_case(BAR_CASE))
    return files, counts


def test_groups_in_inp(bar_files):
    files, counts = bar_files
    inp = files["mesh.inp"].decode()
    for name in ("skin", "support_1", "load_1"):
        assert counts[name]["n_triangles"] > 0
        assert f"*NSET, NSET={name}\n" in inp
        assert f"*SURFACE, NAME={name}, TYPE=ELEMENT" in inp
    assert "*ELSET, ELSET=solid" in inp and "TYPE=C3D4" in inp
    # the support surface is the x = 0 end: 4 x 4 mm
    assert counts["support_1"]["n_triangles"] >= 8


def test_groups_in_msh_read_by_gmsh(bar_files, tmp_path):
    import gmsh

    path = tmp_path / "mesh.msh"
    path.write_bytes(bar_files[0]["mesh.msh"])
    with GMSH_LOCK:
        gmsh.initialize(readConfigFiles=False, interruptible=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.open(str(path))
            groups = {gmsh.model.getPhysicalName(d, t): (d, t)
                      for d, t in gmsh.model.getPhysicalGroups()}
            assert {"solid", "skin", "support_1", "load_1"} <= set(groups)
            for name, (dim, tag) in groups.items():
                n_elem = sum(len(gmsh.model.mesh.getElements(dim, e)[1][0])
                             for e in gmsh.model.getEntitiesForPhysicalGroup(dim, tag))
                assert n_elem > 0, name
        finally:
            gmsh.finalize()


def test_vtu_and_bdf_read_by_meshio(bar_mesh, bar_files, tmp_path):
    import meshio

    files, _ = bar_files
    for name in ("mesh.vtu", "mesh.bdf"):
        (tmp_path / name).write_bytes(files[name])
        mesh = meshio.read(tmp_path / name)
        assert len(mesh.cells_dict["tetra"]) == len(bar_mesh.tets)
        assert np.abs(mesh.points - bar_mesh.nodes).max() < 1e-6


def test_quadratic_mesh_files():
    mesh = fea_mesh(occ_step(bar), element_size_mm=4.0, order=2)
    assert mesh.stats["order"] == 2 and mesh.tets.shape[1] == 10
    files, counts = fea_files(mesh.nodes, mesh.tets, {})
    assert b"TYPE=C3D10" in files["mesh.inp"] and counts["skin"]["n_triangles"] > 0


def test_quadratic_fallback_on_a_case_that_inverts():
    mesh = fea_mesh(occ_step(thin_tube), element_size_mm=4.0, order=2)
    assert mesh.stats["order_requested"] == 2 and mesh.stats["order"] == 1
    assert mesh.tets.shape[1] == 4 and mesh.stats["n_inverted"] == 0
    assert any("fell back to linear" in w for w in mesh.stats["warnings"])


def test_surface_fallback_mesh_of_a_box():
    from pipeline_shapes import box_triangles

    from pipeline.core.meshops import weld

    box = weld(box_triangles(size=(10.0, 4.0, 2.0)))
    mesh = surface_tet_mesh(box, element_size_mm=1.0, reason="test")
    volume = np.abs(np.einsum("ij,ij->i", *(
        [mesh.nodes[mesh.tets[:, k]] - mesh.nodes[mesh.tets[:, 0]] for k in (1,)]
        + [np.cross(mesh.nodes[mesh.tets[:, 2]] - mesh.nodes[mesh.tets[:, 0]],
                    mesh.nodes[mesh.tets[:, 3]] - mesh.nodes[mesh.tets[:, 0]])]))).sum() / 6
    assert volume == pytest.approx(80.0, rel=1e-9)
    assert mesh.stats["source"] == "surface" and mesh.stats["warnings"] == ["test"]
    skin = skin_triangles(mesh.tets, mesh.nodes)
    assert Mesh(mesh.nodes, skin).volume_mm3 == pytest.approx(80.0, rel=1e-9)


def test_tet_boundary_faces_of_one_and_two_tets():
    from pipeline.export.fea.tets import tet_boundary_faces

    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
    one = np.array([[0, 1, 2, 3]])
    faces, owners = tet_boundary_faces(one)
    assert faces.shape == (4, 3) and owners.tolist() == [0, 0, 0, 0]
    assert Mesh(nodes[:4], faces).volume_mm3 == pytest.approx(1 / 6)  # wound outward
    two = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    before = two.copy()
    faces, owners = tet_boundary_faces(two)
    assert faces.shape == (6, 3) and sorted(owners.tolist()) == [0, 0, 0, 1, 1, 1]
    assert not any(set(f) == {1, 2, 3} for f in faces.tolist())  # the shared face is inside
    assert np.array_equal(two, before)
    faces, owners = tet_boundary_faces(np.zeros((0, 4), np.int64))
    assert faces.shape == (0, 3) and owners.shape == (0,)


def test_skin_triangles_of_an_inverted_tet_face_outward():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    skin = skin_triangles(np.array([[0, 2, 1, 3]]), nodes)
    assert Mesh(nodes, skin).volume_mm3 == pytest.approx(1 / 6)

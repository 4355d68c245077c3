"""Mesh, params, ingest (units, welding, cleaning, islands), topology."""

from __future__ import annotations

import numpy as np
import pytest
from pipeline_shapes import box_triangles, to_binary_stl

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import weld
from pipeline.core.topology import edge_stats, point_in_closed_mesh, split_bodies
from pipeline.errors import InvalidInput
from pipeline.ingest.stage import drop_bad_faces, ingest
from pipeline.params import ReconstructParams, Strategy, Units


def test_mesh_is_read_only_and_copies_input():
    v = np.zeros((3, 3))
    v[1, 0] = v[2, 1] = 1
    f = np.array([[0, 1, 2]])
    mesh = Mesh(v, f)
    v[0, 0] = 5
    assert mesh.vertices[0, 0] == 0
    with pytest.raises(ValueError):
        mesh.vertices[0, 0] = 1
    with pytest.raises(ValueError):
        mesh.faces[0, 0] = 1
    assert mesh.triangles.flags.writeable is False


def test_mesh_rejects_bad_shapes_as_programming_errors():
    # a caller's bug, not the user's input: ValueError / TypeError, never InvalidInput
    with pytest.raises(ValueError) as info:
        Mesh(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    assert not isinstance(info.value, InvalidInput)
    with pytest.raises(ValueError):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError):
        Mesh(np.zeros((3, 3)), np.array([0, 1, 2]))
    with pytest.raises(TypeError):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 1.5]]))
    with pytest.raises(TypeError):
        Mesh(np.full((3, 3), "x"), np.array([[0, 1, 2]]))
    assert Mesh(np.zeros((3, 3)), np.array([[0.0, 1.0, 2.0]])).faces.dtype == np.int64


def test_ply_with_a_face_over_a_missing_vertex_is_invalid_input():
    ply = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
           b"end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n")
    with pytest.raises(InvalidInput) as info:
        ingest(ply, "part.ply", ReconstructParams())
    assert info.value.code == "unsupported_format"


def test_params_validation():
    p = ReconstructParams(strategy="faceted", units="in")
    assert p.strategy is Strategy.FACETED and p.units is Units.IN
    assert p.to_dict()["strategy"] == "faceted"
    for bad in (dict(strategy="magic"), dict(units="ft"), dict(target_faces=2),
                dict(target_faces=3.5), dict(min_island_volume_fraction=1.0),
                dict(fea_order=3), dict(fea_element_size_mm=0.0),
                dict(thickness_scale=float("nan")), dict(fea_order=True)):
        with pytest.raises(InvalidInput) as info:
            ReconstructParams(**bad)
        assert info.value.code == "invalid_params"


def test_weld_box():
    mesh = weld(box_triangles())
    assert mesh.n_vertices == 8 and mesh.n_faces == 12
    assert edge_stats(mesh.faces).is_closed_oriented
    assert mesh.volume_mm3 == pytest.approx(1.0)


def test_drop_degenerate_and_duplicate_faces():
    tris = np.concatenate([box_triangles(), box_triangles()[:2, ::-1], [[[0, 0, 0]] * 3]])
    cleaned, n_degenerate, n_duplicate = drop_bad_faces(weld(tris))
    assert (n_degenerate, n_duplicate, cleaned.n_faces) == (1, 2, 12)


@pytest.mark.parametrize("units,scale", [("mm", 1.0), ("m", 1000.0), ("in", 25.4)])
def test_units(units, scale):
    result = ingest(to_binary_stl(box_triangles((2, 3, 4))), "a.stl",
                    ReconstructParams(units=units))
    assert result.mesh.volume_mm3 == pytest.approx(24 * scale**3, rel=1e-6)
    assert result.report["scale_to_mm"] == scale


def test_islands_dropped_and_reported():
    big = box_triangles((10, 10, 10))
    tiny = box_triangles((1, 1, 1), (20, 0, 0))  # 0.1 % of the volume
    data = to_binary_stl(np.concatenate([big, tiny]))
    result = ingest(data, "two.stl", ReconstructParams())
    islands = result.report["islands_dropped"]
    assert islands["count"] == 1 and islands["volume_mm3"] == pytest.approx(1.0, rel=1e-6)
    assert result.report["n_bodies_input"] == 2 and result.report["n_bodies"] == 1
    assert result.mesh.volume_mm3 == pytest.approx(1000.0)
    assert result.raw_mesh.n_faces == 24 and result.report["warnings"]
    kept = ingest(data, "two.stl", ReconstructParams(min_island_volume_fraction=0.0))
    assert kept.report["n_bodies"] == 2 and len(kept.bodies) == 2


def test_cavity_is_part_of_its_body():
    outer = box_triangles((10, 10, 10))
    inner = box_triangles((2, 2, 2), (4, 4, 4))[:, ::-1]  # inward-facing void
    mesh = weld(np.concatenate([outer, inner]))
    bodies = split_bodies(mesh)
    assert len(bodies) == 1 and len(bodies[0].cavities) == 1
    assert bodies[0].volume_mm3 == pytest.approx(992.0)
    assert point_in_closed_mesh(np.array([1.0, 1.0, 1.0]), outer)
    assert not point_in_closed_mesh(np.array([11.0, 1.0, 1.0]), outer)


def test_degenerate_inputs():
    flat = np.array([[[0, 0, 0], [1, 0, 0], [2, 0, 0]]] * 4, dtype=float)
    with pytest.raises(InvalidInput) as info:
        ingest(to_binary_stl(flat), "f.stl", ReconstructParams())
    assert info.value.code == "degenerate_mesh"
    square = box_triangles()[:2]  # open, zero volume
    with pytest.raises(InvalidInput) as info:
        ingest(to_binary_stl(square), "s.stl", ReconstructParams())
    assert info.value.code == "degenerate_mesh"


def test_obj_via_trimesh_and_bad_obj():
    mesh = weld(box_triangles((2, 2, 2)))
    lines = [f"v {x} {y} {z}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    result = ingest("\n".join(lines).encode(), "part.OBJ", ReconstructParams())
    assert result.mesh.volume_mm3 == pytest.approx(8.0)
    assert result.report["format"] == "obj"
    with pytest.raises(InvalidInput):
        ingest(b"", "part.obj", ReconstructParams())


def test_ingest_does_not_modify_input():
    data = bytearray(to_binary_stl(box_triangles((3, 3, 3))))
    before = bytes(data)
    ingest(memoryview(data), "x.stl", ReconstructParams())
    assert bytes(data) == before


def test_crossing_shells_are_flagged_not_cavities():
    import trimesh

    torus = trimesh.creation.torus(major_radius=10.0, minor_radius=3.0)
    ring = np.asarray(torus.vertices)[np.asarray(torus.faces)]
    # a box straddling the tube's inner surface (x = 7), its bbox inside the torus's bbox
    box = box_triangles((4.0, 2.0, 2.0), (5.0, -1.0, -1.0))
    result = ingest(to_binary_stl(np.concatenate([ring, box])), "t.stl",
                    ReconstructParams(min_island_volume_fraction=0.0))
    assert len(result.bodies) == 2 and not any(b.cavities for b in result.bodies)
    assert all(b.intersects_other for b in result.bodies)
    assert any("cross each other" in w for w in result.report["warnings"])


@pytest.mark.parametrize("ext", ["ply", "off", "3mf"])
def test_ply_off_and_3mf_via_trimesh(ext):
    import trimesh

    mesh = weld(box_triangles((2, 2, 2)))
    data = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                           process=False).export(file_type=ext)
    data = data.encode() if isinstance(data, str) else bytes(data)
    result = ingest(data, f"part.{ext}", ReconstructParams())
    assert result.mesh.volume_mm3 == pytest.approx(8.0) and result.report["format"] == ext

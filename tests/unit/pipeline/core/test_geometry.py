"""Distances, prepare (repair + decimation), OCP B-Rep wrappers, FEA and GLB exporters."""

from __future__ import annotations

import numpy as np
import pytest
from pipeline_shapes import box_triangles

from pipeline.core.distance import point_mesh_distance, point_triangle_distance, two_sided_distance
from pipeline.core.mesh import Mesh
from pipeline.core.meshops import check_closed_mesh, orient_outward, weld
from pipeline.core.topology import edge_stats, split_bodies
from pipeline.errors import ExportFailed
from pipeline.kernels.occ import (
    check_shape,
    faceted_solid,
    read_step,
    sewn_solid,
    tessellate,
    unify_faces,
    write_step,
)
from pipeline.prepare import prepare


def sphere(subdivisions: int = 4, radius: float = 10.0) -> Mesh:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(s.vertices, s.faces)


def test_point_triangle_distance_matches_dense_sampling():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b, c = rng.normal(size=(3, 3))
        p = rng.normal(size=(50, 3)) * 2
        d = point_triangle_distance(p, *(np.repeat(x[None], 50, axis=0) for x in (a, b, c)))
        u, v = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 201))
        keep = (u + v) <= 1
        dense = a + u[keep, None] * (b - a) + v[keep, None] * (c - a)
        brute = np.linalg.norm(p[:, None] - dense[None], axis=2).min(axis=1)
        assert np.all(d <= brute + 1e-12)
        assert np.allclose(d, brute, atol=0.02)


def test_point_mesh_distance_box():
    box = weld(box_triangles((10, 10, 10)))
    pts = np.array([[5, 5, 5], [15, 5, 5], [13, 14, 5], [5, 5, 10]], dtype=float)
    np.testing.assert_allclose(point_mesh_distance(pts, box), [5, 5, 5, 0], atol=1e-12)


def test_two_sided_distance_offset_box():
    a = weld(box_triangles((10, 10, 10)))
    b = weld(box_triangles((10, 10, 10.5)))
    same = two_sided_distance(a, a, n_samples=2000)
    assert same["max_mm"] < 1e-9
    d = two_sided_distance(a, b, n_samples=4000)
    assert 0.49 < d["max_mm"] <= 0.5 + 1e-9
    assert d["p95_pct_diag"] == pytest.approx(100 * d["p95_mm"] / np.sqrt(300))


def test_prepare_decimates_to_closed_outward_mesh():
    s = sphere(4)
    inverted = Mesh(s.vertices, s.faces[:, ::-1])
    result = prepare(inverted, 500)
    assert result.mesh.n_faces <= 500 * 1.5
    assert check_closed_mesh(result.mesh) is None
    assert result.mesh.volume_mm3 > 0
    assert abs(result.report["volume_change_pct"]) < 2
    assert result.report["surface_deviation_mm"]["max_mm"] < 0.5
    assert inverted.volume_mm3 < 0  # input untouched


def test_orient_outward_with_cavity():
    outer = box_triangles((10, 10, 10))
    inner = box_triangles((2, 2, 2), (4, 4, 4))  # wrongly outward
    mesh = orient_outward(weld(np.concatenate([outer[:, ::-1], inner])))
    assert mesh.volume_mm3 == pytest.approx(992.0)


def test_faceted_box_unify_and_step_round_trip():
    mesh = weld(box_triangles((40, 20, 10)))
    bodies = split_bodies(mesh)
    shape = faceted_solid(mesh, bodies)
    c = check_shape(shape)
    assert (c.valid, c.n_solids, c.n_faces, c.n_free_edges) == (True, 1, 12, 0)
    assert c.volume_mm3 == pytest.approx(8000.0)
    merged = unify_faces(shape)
    step = write_step(merged, product_name="box_part")
    assert b"AP214" in step.upper() or b"AUTOMOTIVE_DESIGN" in step.upper()
    assert b"box_part" in step and b".MILLI." in step
    assert b"FILE_NAME('model.step'" in step and b"('to2cad')" in step
    back = check_shape(read_step(step))
    assert (back.valid, back.n_solids, back.n_faces, back.closed) == (True, 1, 6, True)
    assert back.faces_by_type == {"plane": 6}
    assert back.volume_mm3 == pytest.approx(8000.0)
    surface = tessellate(read_step(step), 0.1)
    assert edge_stats(surface.faces).n_edges > 0
    assert surface.volume_mm3 == pytest.approx(8000.0)


def test_sewn_fallback_and_cavity_solid():
    outer = box_triangles((10, 10, 10))
    inner = box_triangles((2, 2, 2), (4, 4, 4))[:, ::-1]
    mesh = weld(np.concatenate([outer, inner]))
    bodies = split_bodies(mesh)
    for build in (faceted_solid, sewn_solid):
        c = check_shape(build(mesh, bodies))
        assert c.valid and c.n_solids == 1 and c.n_shells == 2
        assert c.volume_mm3 == pytest.approx(992.0)


def test_two_bodies_give_two_solids():
    mesh = weld(np.concatenate([box_triangles((5, 5, 5)), box_triangles((1, 1, 1), (9, 0, 0))]))
    c = check_shape(read_step(write_step(faceted_solid(mesh, split_bodies(mesh)))))
    assert c.valid and c.n_solids == 2 and c.volume_mm3 == pytest.approx(126.0)


def test_read_step_garbage():
    with pytest.raises(ExportFailed):
        read_step(b"this is not STEP")


def test_fea_mesh_groups_and_quadratic():
    from pipeline.export.fea.formats import fea_files
    from pipeline.export.fea.mesh import fea_mesh
    from pipeline.kernels.gmsh import surface_mesh_ok

    mesh = weld(box_triangles((10, 10, 10)))
    step = write_step(unify_faces(faceted_solid(mesh, split_bodies(mesh))))
    assert surface_mesh_ok(step, 3.0)[0]
    linear = fea_mesh(step, element_size_mm=3.0)
    assert linear.tets.shape[1] == 4 and linear.stats["min_sicn"] > 0
    quad = fea_mesh(step, element_size_mm=3.0, order=2)
    assert quad.stats["order"] == 2 and quad.tets.shape[1] == 10
    assert b"C3D10" in fea_files(quad.nodes, quad.tets, {})[0]["mesh.inp"]
    ok, message = surface_mesh_ok(b"garbage", 1.0)  # a gate answers, it does not raise
    assert ok is False and "import" in message


def test_fea_mesh_bad_step_raises_export_failed():
    from pipeline.export.fea.mesh import fea_mesh

    with pytest.raises(ExportFailed):
        fea_mesh(b"not a step file", element_size_mm=1.0)


def test_fix_orientation_reverses_inside_out_solid():
    from pipeline.kernels.occ import fix_orientation, shape_volume

    mesh = weld(box_triangles((4, 5, 6)))
    inside_out = Mesh(mesh.vertices, mesh.faces[:, ::-1])
    shape = faceted_solid(inside_out, split_bodies(inside_out))
    assert shape_volume(shape) == pytest.approx(-120.0)
    fixed = check_shape(read_step(write_step(fix_orientation(shape))))
    assert fixed.valid and fixed.volume_mm3 == pytest.approx(120.0)


def test_edge_lengths_are_per_face_corner_to_previous_corner():
    # a 3-4-5 right triangle and a unit-height apex: every length is known
    mesh = Mesh(np.array([[0, 0, 0], [3, 0, 0], [0, 4, 0], [0, 0, 1.0]]),
                np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    lengths = mesh.edge_lengths
    np.testing.assert_allclose(lengths[0], [3.0, 4.0, 5.0])  # |c0-c2|, |c1-c0|, |c2-c1|
    assert lengths.shape == (4, 3)
    assert mesh.median_edge_mm == pytest.approx(np.median(
        [3, 4, 5, 1, 3, np.sqrt(10), 4, 1, np.sqrt(17), np.sqrt(10), 5, np.sqrt(17)]))

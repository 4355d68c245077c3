"""Voronoi poles vs shrinking ball, the medial mesh, regularisation, classification, I/O."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from pipeline_shapes import box_surface_samples, torus_samples

from pipeline.core.mesh import Mesh
from pipeline.errors import InvalidInput
from pipeline.medial.axis import (
    MedialAxis,
    axis_from_npz,
    axis_to_npz,
    read_skeleton_ply,
    skeleton_ply,
)
from pipeline.medial.classify import Label
from pipeline.medial.compute import MatMethod, medial_axis
from pipeline.medial.regularise import regularise
from pipeline.medial.remesh import remesh_for_mat
from pipeline.medial.shrinking_ball import shrinking_ball
from pipeline.medial.voronoi_poles import voronoi_poles


def _torus_mesh(n_u: int = 160, n_v: int = 40, major: float = 30.0, minor: float = 6.0) -> Mesh:
    u, v = np.meshgrid(np.arange(n_u) * 2 * np.pi / n_u, np.arange(n_v) * 2 * np.pi / n_v,
                       indexing="ij")
    x = np.stack([(major + minor * np.cos(v)) * np.cos(u), (major + minor * np.cos(v)) * np.sin(u),
                  minor * np.sin(v)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a = i * n_v + j
    b = ((i + 1) % n_u) * n_v + j
    c = ((i + 1) % n_u) * n_v + (j + 1) % n_v
    d = i * n_v + (j + 1) % n_v
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    return Mesh(x, faces)


@pytest.fixture(scope="module")
def torus_axis():
    mesh = _torus_mesh()
    normals = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces),
                              process=False).vertex_normals
    return mesh, medial_axis(mesh, normals)


def test_voronoi_poles_agree_with_shrinking_ball():
    """Same torus sample: radii agree within 1 % of r (p95), centres within 1.5 % of r
    (a pole is not on the normal line: it lies off it by about the sample spacing²/r)."""
    rng = np.random.default_rng(11)
    points, normals = torus_samples(20_000, rng)
    sb = shrinking_ball(points, normals)
    vp = voronoi_poles(points, normals)
    both = sb.valid & vp.valid
    assert both.mean() > 0.99
    assert np.percentile(np.abs(sb.radii[both] - vp.radii[both]) / 6.0, 95) <= 0.01
    dc = np.linalg.norm(sb.centers[both] - vp.centers[both], axis=1)
    assert np.percentile(dc, 95) <= 0.015 * 6.0


def test_voronoi_poles_plate_mid_plane():
    rng = np.random.default_rng(12)
    points, normals = box_surface_samples((40.0, 30.0, 4.0), 0.5, rng)
    vp = voronoi_poles(points, normals)
    inner = ((points[:, 0] > 8) & (points[:, 0] < 32) & (points[:, 1] > 8)
             & (points[:, 1] < 22) & (np.abs(normals[:, 2]) > 0.5))
    assert np.percentile(np.abs(vp.centers[inner, 2] - 2.0), 95) <= 0.04
    assert np.percentile(np.abs(vp.radii[inner] - 2.0), 95) <= 0.04


def test_torus_medial_axis_after_regularisation(torus_axis):
    mesh, result = torus_axis
    axis = result.axis
    c = axis.centers
    diag = mesh.bbox_diagonal_mm
    to_core = np.hypot(np.hypot(c[:, 0], c[:, 1]) - 30.0, c[:, 2])
    assert np.percentile(to_core, 95) <= 0.002 * diag
    assert np.percentile(np.abs(axis.radii - 6.0), 95) <= 0.02 * 6.0
    # the tube core is a medial curve: its balls touch a whole ring
    assert np.mean(axis.labels == Label.CURVE) > 0.9
    assert len(axis.faces) > 0 and axis.faces.max() < axis.n_points


def test_plate_medial_sheet_labels_and_regularisation():
    rng = np.random.default_rng(13)
    points, normals = box_surface_samples((40.0, 30.0, 4.0), 0.5, rng)
    # a bumpy surface (0.05 mm noise along the normals), without the in-loop denoising
    points = points + normals * rng.normal(0.0, 0.05, (len(points), 1))
    balls = shrinking_ball(points, normals, denoise_preserve_deg=0.0)
    reg = regularise(points, balls)
    assert reg.removed["separation_angle"] > 0  # balls pulled into the bumps
    from pipeline.medial.classify import classify

    points, normals = box_surface_samples((40.0, 30.0, 4.0), 0.5, rng)
    balls = shrinking_ball(points, normals)
    reg = regularise(points, balls)

    inner = reg.keep & (np.abs(normals[:, 2]) > 0.5) & (np.abs(points[:, 0] - 20) < 10) & (
        np.abs(points[:, 1] - 15) < 5)
    labels = classify(points, balls.centers[inner], balls.radii[inner], contact_mm=0.15,
                      link_mm=1.25)
    assert np.mean(labels == Label.SHEET) > 0.95


def test_medial_axis_does_not_modify_its_input(torus_axis):
    mesh, _ = torus_axis
    normals = np.array(trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces),
                                       process=False).vertex_normals)
    n0, v0 = normals.copy(), np.array(mesh.vertices)
    medial_axis(mesh, normals, method=MatMethod.VORONOI_POLES)
    assert np.array_equal(normals, n0) and np.array_equal(mesh.vertices, v0)


def test_npz_round_trip(torus_axis):
    axis = torus_axis[1].axis
    back = axis_from_npz(axis_to_npz(axis))
    for name in ("centers", "radii", "feature_points", "source_index", "faces", "labels"):
        assert np.array_equal(getattr(back, name), getattr(axis, name))
    with pytest.raises(InvalidInput):
        axis_from_npz(b"not an npz")


def test_skeleton_ply_readable_with_properties(torus_axis):
    axis = torus_axis[1].axis
    data = skeleton_ply(axis)
    own = read_skeleton_ply(data)
    assert np.allclose(own["radius"], axis.radii, rtol=1e-6)
    assert np.array_equal(own["label"], axis.labels)
    assert np.array_equal(own["faces"], axis.faces)
    import io

    tm = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
    assert len(tm.vertices) == axis.n_points and len(tm.faces) == len(axis.faces)
    props = tm.metadata["_ply_raw"]["vertex"]["data"]
    assert np.allclose(props["radius"], axis.radii, rtol=1e-6)
    assert np.array_equal(props["label"], axis.labels)


def test_medial_axis_dataclass_validates_shapes():
    with pytest.raises(InvalidInput):
        MedialAxis(centers=np.zeros((3, 3)), radii=np.zeros(2), feature_points=np.zeros((3, 2, 3)),
                   source_index=np.zeros(3), faces=np.zeros((0, 3)), labels=np.zeros(3))


def test_empty_or_degenerate_mesh_raises():
    with pytest.raises(InvalidInput):
        medial_axis(Mesh(np.zeros((0, 3)), np.zeros((0, 3))), np.zeros((0, 3)))
    flat = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0], [2, 2, 0]]),
                np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4], [0, 2, 1]]))
    with pytest.raises(InvalidInput):
        medial_axis(flat, np.tile([0, 0, 1.0], (5, 1)))


def test_remesh_for_mat_plate_reports_deviation_and_volume():
    from pipeline_shapes import box_triangles

    plate = Mesh.from_triangles(box_triangles((100.0, 60.0, 4.0)))
    from pipeline.core.meshops import compact

    welded = compact(np.round(plate.vertices, 9), plate.faces)
    mat_in = remesh_for_mat(welded, edges_per_diag=200)
    rep = mat_in.report
    assert rep["n_vertices"] > 10_000
    assert abs(rep["volume_change_pct"]) < 5.0
    # Taubin steps round the box's corners a little (the max); faces stay put (the mean)
    assert rep["surface_deviation_mm"]["mean_mm"] < 0.1
    assert rep["surface_deviation_mm"]["max_mm"] < 2.0
    assert np.allclose(np.linalg.norm(mat_in.normals, axis=1), 1.0)
    result = medial_axis(mat_in.mesh, mat_in.normals)
    c, r = result.axis.centers, result.axis.radii
    inner = (np.abs(c[:, 0] - 50) < 40) & (np.abs(c[:, 1] - 30) < 20)
    assert np.percentile(np.abs(c[inner, 2] - 2.0), 95) <= 0.04
    assert np.percentile(np.abs(r[inner] - 2.0), 95) <= 0.04


def test_a_shared_kd_tree_gives_the_same_balls_and_labels(torus_axis):
    from pipeline.medial.classify import classify
    from pipeline.medial.kdtree import build_tree

    mesh, result = torus_axis
    points = np.asarray(mesh.vertices)
    normals = trimesh.Trimesh(points, np.array(mesh.faces), process=False).vertex_normals
    tree = build_tree(points)
    own, shared = shrinking_ball(points, normals), shrinking_ball(points, normals, tree=tree)
    assert np.array_equal(own.radii, shared.radii)
    assert np.array_equal(own.feature_index, shared.feature_index)
    axis = result.axis
    kwargs = {"contact_mm": 0.3, "link_mm": 1.0}
    assert np.array_equal(classify(points, axis.centers, axis.radii, **kwargs),
                          classify(points, axis.centers, axis.radii, tree=tree, **kwargs))

"""The compiled core (pipeline/core/meshkernels.py behind unique, meshops, topology and
mesh.signed_volume) gives what the numpy code it replaced gave (tests/unit/pipeline/
mesh_reference.py): the same arrays where the contract fixes them, the same counts and
bodies, volumes to 1e-9 relative, on synthetic meshes and the meshes in tests/data."""

from __future__ import annotations

from pathlib import Path

import mesh_reference as ref
import numpy as np
import pytest
from pipeline_shapes import box_triangles

from pipeline.core.mesh import Mesh, signed_volume
from pipeline.core.meshops import compact, merge_vertices, weld
from pipeline.core.topology import (
    edge_stats,
    face_components,
    mesh_shells,
    point_in_closed_mesh,
    split_bodies,
)
from pipeline.core.unique import unique_int_rows, unique_ints
from pipeline.ingest.stl import read_stl

DATA = Path(__file__).resolve().parents[3] / "data"
CORPUS = ("sktopt_steering_knuckle.stl", "otopo_motor_mount_3boss.stl",
          "otopo_motor_mount_3boss_non_design.stl")


def _corpus(name: str) -> np.ndarray:
    return read_stl((DATA / name).read_bytes())


def _nested() -> np.ndarray:
    """A box with a cavity, a solid island inside the cavity with its own cavity, and a
    separate small box: 5 shells, 3 bodies (windings as a mesher would give them)."""
    return np.concatenate([
        box_triangles((20, 20, 20)),
        box_triangles((16, 16, 16), (2, 2, 2))[:, ::-1],
        box_triangles((10, 10, 10), (5, 5, 5)),
        box_triangles((4, 4, 4), (8, 8, 8))[:, ::-1],
        box_triangles((3, 2, 1), (30, 0, 0)),
    ])


def _crossing() -> np.ndarray:
    import trimesh

    torus = trimesh.creation.torus(major_radius=10.0, minor_radius=3.0)
    ring = np.asarray(torus.vertices)[np.asarray(torus.faces)]
    return np.concatenate([ring, box_triangles((4.0, 2.0, 2.0), (5.0, -1.0, -1.0))])


def _sphere(subdivisions: int = 3, radius: float = 10.0) -> Mesh:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(np.asarray(s.vertices), np.asarray(s.faces))


def _soups() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    jittered = _sphere().triangles + rng.normal(scale=3e-7, size=(_sphere().n_faces, 3, 3))
    signed_zero = box_triangles((2, 2, 2), (-1, -1, -1)) * 0.0  # all corners +-0.0
    signed_zero[::2] *= -1.0
    far = _corpus(CORPUS[0]) + np.array([1e5, -2e5, 3e4])
    return {"empty": np.zeros((0, 3, 3)), "one": box_triangles()[:1], "nested": _nested(),
            "crossing": _crossing(), "jittered": jittered, "signed_zero": signed_zero,
            "far": far, **{name: _corpus(name) for name in CORPUS}}


SOUPS = _soups()


def _assert_same_mesh(got: Mesh, expected: Mesh) -> None:
    np.testing.assert_array_equal(got.vertices, expected.vertices)
    np.testing.assert_array_equal(got.faces, expected.faces)


@pytest.mark.parametrize("span", [1, 3, 1000, 2**40, 2**62])
def test_unique_ints_and_rows_match_np_unique(span: int) -> None:
    rng = np.random.default_rng(span)
    for n in (0, 1, 2, 17, 3000):
        for d in (1, 2, 3, 4):
            rows = rng.integers(-span, span, (n, d))
            before = rows.copy()
            expected = np.unique(rows, axis=0, return_index=True, return_inverse=True,
                                 return_counts=True)
            got = unique_int_rows(rows)
            np.testing.assert_array_equal(got[0], expected[0])
            for g, e in zip(got[1:], expected[1:], strict=True):
                np.testing.assert_array_equal(g, np.ravel(e))
            expected = np.unique(rows[:, 0], return_index=True, return_inverse=True,
                                 return_counts=True)
            for g, e in zip(unique_ints(rows[:, 0]), expected, strict=True):
                np.testing.assert_array_equal(g, e)
            np.testing.assert_array_equal(rows, before)


def test_unique_ints_at_the_ends_of_int64_and_on_read_only_input() -> None:
    info = np.iinfo(np.int64)
    values = np.array([info.max, info.min, 0, -1, info.max, info.min + 1, 5, 5])
    values.flags.writeable = False
    expected = np.unique(values, return_index=True, return_inverse=True, return_counts=True)
    for g, e in zip(unique_ints(values), expected, strict=True):
        np.testing.assert_array_equal(g, e)
    rows = np.stack([values, values[::-1]], axis=1)
    expected = np.unique(rows, axis=0, return_index=True, return_inverse=True,
                         return_counts=True)
    for g, e in zip(unique_int_rows(rows), expected, strict=True):
        np.testing.assert_array_equal(g, np.reshape(e, np.shape(g)))


@pytest.mark.parametrize("name", SOUPS)
@pytest.mark.parametrize("tolerance_mm", [1e-6, 1e-3, 0.0])
def test_weld_gives_the_reference_arrays(name: str, tolerance_mm: float) -> None:
    soup = SOUPS[name]
    before = soup.copy()
    _assert_same_mesh(weld(soup, tolerance_mm=tolerance_mm),
                      ref.weld(soup, tolerance_mm=tolerance_mm))
    np.testing.assert_array_equal(soup, before)


def test_weld_merges_signed_zeros_and_keeps_the_first_corner() -> None:
    mesh = weld(SOUPS["signed_zero"], tolerance_mm=0.0)
    assert mesh.n_vertices == 1
    assert np.signbit(mesh.vertices[0]).tolist() == np.signbit(SOUPS["signed_zero"][0, 0]).tolist()


@pytest.mark.parametrize("name", ["nested", "jittered", "far", CORPUS[1]])
@pytest.mark.parametrize("drop_collapsed", [False, True])
def test_merge_vertices_gives_the_reference_arrays(name: str, drop_collapsed: bool) -> None:
    rng = np.random.default_rng(3)
    mesh = ref.weld(SOUPS[name], tolerance_mm=0.0)
    # split copies of some vertices, jitter some, add unused ones: all merge back or drop
    vertices = np.concatenate([mesh.vertices, mesh.vertices[:40] + 1e-7,
                               rng.normal(size=(5, 3))])
    faces = np.array(mesh.faces)
    faces[rng.integers(0, len(faces), 60)] %= 40
    faces[:30] = np.where(faces[:30] < 40, faces[:30] + mesh.n_vertices, faces[:30])
    for tolerance_mm in (0.0, 1e-6, 0.5):
        got, got_map = merge_vertices(vertices, faces, tolerance_mm=tolerance_mm,
                                      drop_collapsed=drop_collapsed)
        expected, expected_map = ref.merge_vertices(vertices, faces, tolerance_mm=tolerance_mm,
                                                    drop_collapsed=drop_collapsed)
        _assert_same_mesh(got, expected)
        np.testing.assert_array_equal(got_map, expected_map)


def test_compact_gives_the_reference_arrays_and_refuses_bad_indices() -> None:
    rng = np.random.default_rng(5)
    vertices = rng.normal(size=(50, 3))
    for m in (0, 1, 7, 40):
        faces = rng.integers(0, 50, (m, 3))
        _assert_same_mesh(compact(vertices, faces), ref.compact(vertices, faces))
    with pytest.raises(IndexError):
        compact(vertices, np.array([[0, 1, 50]]))
    with pytest.raises(IndexError):
        compact(vertices, np.array([[0, -1, 2]]))


def _edge_cases() -> dict[str, np.ndarray]:
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    fan = np.array([[0, k, k + 1] for k in range(1, 120)])  # a hub: one big bucket
    return {
        "tetra": tetra,
        "misoriented": np.concatenate([tetra[:3], tetra[3:, ::-1]]),
        "nonmanifold": np.concatenate([tetra, [[0, 1, 4]]]),
        "open": tetra[:2],
        "fan": fan,
        "fan_twice": np.concatenate([fan, fan[::2, ::-1], fan[::3]]),
        "empty": np.zeros((0, 3), np.int64),
    }


@pytest.mark.parametrize("name", [*_edge_cases(), *SOUPS])
def test_edge_stats_and_components_match_the_reference(name: str) -> None:
    faces = _edge_cases()[name] if name in _edge_cases() else ref.weld(SOUPS[name]).faces
    stats = edge_stats(faces)
    got = (stats.n_edges, stats.n_boundary, stats.n_nonmanifold, stats.n_misoriented)
    assert got == ref.edge_stats(faces)
    n_vertices = int(faces.max()) + 1 if len(faces) else 0
    n, label = face_components(n_vertices, faces)
    n_ref, label_ref = ref.face_components(n_vertices, faces)
    assert n == n_ref
    np.testing.assert_array_equal(label, label_ref)


def test_edge_stats_and_components_refuse_indices_out_of_range() -> None:
    with pytest.raises(ValueError):
        edge_stats(np.array([[0, 1, -1]]))
    with pytest.raises(ValueError):
        face_components(3, np.array([[0, 1, 3]]))


def test_components_of_random_face_subsets_match_the_reference() -> None:
    rng = np.random.default_rng(11)
    faces = _sphere(2).faces
    for _ in range(20):
        subset = faces[rng.random(len(faces)) < rng.random()]
        n, label = face_components(len(faces), subset)
        n_ref, label_ref = ref.face_components(len(faces), subset)
        assert n == n_ref
        np.testing.assert_array_equal(label, label_ref)


@pytest.mark.parametrize("name", [n for n in SOUPS if n != "empty"])
def test_signed_volume_matches_the_reference(name: str) -> None:
    tris = SOUPS[name]
    expected = ref.signed_volume(tris)
    assert signed_volume(tris) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert signed_volume(tris[:, ::-1]) == pytest.approx(-expected, rel=1e-9, abs=1e-12)
    assert signed_volume(np.zeros((0, 3, 3))) == 0.0


@pytest.mark.parametrize("name", [n for n in SOUPS if n != "empty"])
def test_split_bodies_matches_the_reference(name: str) -> None:
    mesh = ref.weld(SOUPS[name])
    ref.assert_same_bodies(split_bodies(mesh), ref.split_bodies(mesh))


def test_nested_shells_and_crossing_shells_are_told_apart() -> None:
    bodies = split_bodies(weld(SOUPS["nested"]))
    assert [len(b.cavities) for b in bodies] == [1, 1, 0]
    assert [b.volume_mm3 for b in bodies] == pytest.approx([8000 - 4096, 1000 - 64, 6])
    crossing = split_bodies(weld(SOUPS["crossing"]))
    assert len(crossing) == 2 and all(b.intersects_other for b in crossing)


def test_shells_of_a_subset_are_the_shells_of_the_subset_mesh() -> None:
    mesh = weld(np.concatenate([SOUPS["nested"], SOUPS["crossing"] + 100.0]))
    shells = mesh_shells(mesh)
    assert len(shells.faces) == 7
    assert not any(f.flags.writeable for f in (*shells.faces, shells.volumes_mm3))
    for keep in ([0, 1], [2, 3], [0, 1, 4, 5], [1, 2, 3, 6], [4], [0, 2, 5, 6]):
        idx = np.sort(np.concatenate([shells.faces[k] for k in keep]))
        alone = mesh_shells(compact(mesh.vertices, mesh.faces[idx]))
        sub = shells.subset(keep)
        assert sub.n_faces == len(idx)
        np.testing.assert_array_equal(sub.volumes_mm3, alone.volumes_mm3)
        assert sub.inside == alone.inside and sub.crossing == alone.crossing
        for a, b in zip(sub.faces, alone.faces, strict=True):
            np.testing.assert_array_equal(a, b)


def test_point_in_closed_mesh_matches_the_reference() -> None:
    rng = np.random.default_rng(2)
    for tris in (SOUPS["nested"][:12], SOUPS[CORPUS[1]]):
        lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
        for p in rng.uniform(lo - 1, hi + 1, (60, 3)):
            assert point_in_closed_mesh(p, tris) == ref.point_in_closed_mesh(p, tris)

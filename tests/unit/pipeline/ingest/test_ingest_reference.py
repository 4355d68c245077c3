"""ingest and drop_bad_faces on the compiled core give what the numpy code they replaced
gave (tests/unit/pipeline/mesh_reference.py): raw and kept meshes array for array,
the same counts and bodies, volumes to 1e-9, on synthetic meshes and tests/data."""

from __future__ import annotations

from pathlib import Path

import mesh_reference as ref
import numpy as np
import pytest
from pipeline_shapes import box_triangles, to_binary_stl

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import compact
from pipeline.errors import InvalidInput
from pipeline.ingest.stage import drop_bad_faces, ingest
from pipeline.ingest.stl import read_stl
from pipeline.params import ReconstructParams, Units

DATA = Path(__file__).resolve().parents[3] / "data"
CORPUS = ("sktopt_steering_knuckle.stl", "otopo_motor_mount_3boss.stl",
          "otopo_motor_mount_3boss_non_design.stl")


def _fan(n: int = 80) -> np.ndarray:
    """A cone of n triangles whose apex comes first in weld's vertex order (so one
    bucket holds all: too many to search pairwise), then every other one again,
    reversed."""
    angle = np.linspace(0.0, 2 * np.pi, n + 1)
    rim = np.stack([np.zeros_like(angle), np.cos(angle), np.sin(angle)], axis=1)
    apex = np.tile([-2.0, 0.0, 0.0], (n, 1))
    fan = np.stack([apex, rim[:-1], rim[1:]], axis=1)
    return np.concatenate([fan, fan[::2, ::-1]])


def _dirty(triangles: np.ndarray, seed: int) -> np.ndarray:
    """``triangles`` with collapsed faces (a corner repeated, a sliver of zero area) and
    duplicates (the same corners, some with reversed winding) mixed in."""
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(triangles), 30, replace=False)
    collapsed = triangles[picks[:10]].copy()
    collapsed[:5, 2] = collapsed[:5, 0]
    collapsed[5:, 2] = 0.5 * (collapsed[5:, 0] + collapsed[5:, 1])
    duplicates = triangles[picks[10:]].copy()
    duplicates[::2] = duplicates[::2, ::-1]
    duplicates[1::4] = np.roll(duplicates[1::4], 1, axis=1)
    out = np.concatenate([triangles, collapsed, duplicates])
    return out[rng.permutation(len(out))]


def _cases() -> dict[str, np.ndarray]:
    corpus = {name: read_stl((DATA / name).read_bytes()) for name in CORPUS}
    islands = np.concatenate([corpus[CORPUS[1]],
                              box_triangles((1, 1, 1), (200, 0, 0)),  # an island to drop
                              box_triangles((30, 30, 30), (300, 0, 0)),
                              box_triangles((20, 20, 20), (305, 5, 5))[:, ::-1],  # cavity
                              box_triangles((2, 2, 2), (310, 10, 10)),  # in the cavity
                              corpus[CORPUS[2]] + np.array([0.0, 400.0, 0.0])])
    return {**corpus, "dirty_knuckle": _dirty(corpus[CORPUS[0]], 1),
            "islands": islands, "dirty_islands": _dirty(islands, 2)}


CASES = _cases()


def _same_mesh(got: Mesh, expected: Mesh) -> None:
    np.testing.assert_array_equal(got.vertices, expected.vertices)
    np.testing.assert_array_equal(got.faces, expected.faces)


@pytest.mark.parametrize("name", [*CASES, "fan"])
def test_drop_bad_faces_gives_the_reference_mesh_and_counts(name: str) -> None:
    welded = ref.weld(_fan() if name == "fan" else CASES[name])
    cleaned, n_degenerate, n_duplicate = drop_bad_faces(welded)
    expected, n_degenerate_ref, n_duplicate_ref = ref.drop_bad_faces(welded)
    _same_mesh(cleaned, expected)
    assert (n_degenerate, n_duplicate) == (n_degenerate_ref, n_duplicate_ref)
    if name == "fan":
        assert n_duplicate == 40
    elif name.startswith("dirty"):
        assert n_degenerate >= 10 and n_duplicate >= 20


def test_compact_of_kept_faces_is_compact_of_those_faces() -> None:
    welded = ref.weld(CASES["dirty_islands"])
    keep = np.random.default_rng(4).random(welded.n_faces) < 0.3
    _same_mesh(compact(welded.vertices, welded.faces, keep=keep),
               ref.compact(welded.vertices, welded.faces[keep]))
    with pytest.raises(ValueError):
        compact(welded.vertices, welded.faces, keep=keep[:-1])


def test_a_clean_mesh_comes_back_as_it_is() -> None:
    welded = ref.weld(CASES[CORPUS[0]])
    assert drop_bad_faces(welded) == (welded, 0, 0)
    # an unused vertex is still removed
    extra = Mesh(np.concatenate([welded.vertices, [[1e3, 0, 0]]]), welded.faces)
    cleaned, _, _ = drop_bad_faces(extra)
    _same_mesh(cleaned, welded)


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("fraction", [0.0, 0.005, 0.2])
def test_ingest_gives_the_reference_meshes_and_bodies(name: str, fraction: float) -> None:
    triangles = CASES[name]
    result = ingest(to_binary_stl(triangles), f"{name}.stl",
                    ReconstructParams(min_island_volume_fraction=fraction))
    raw, mesh, bodies, n_degenerate, n_duplicate = ref.ingest_mesh(
        read_stl(to_binary_stl(triangles)), fraction)
    _same_mesh(result.raw_mesh, raw)
    _same_mesh(result.mesh, mesh)
    ref.assert_same_bodies(list(result.bodies), bodies)
    report = result.report
    assert (report["n_degenerate_faces_dropped"], report["n_duplicate_faces_dropped"]) == \
        (n_degenerate, n_duplicate)
    assert report["n_bodies"] == len(bodies)
    assert report["volume_mm3"] == pytest.approx(sum(b[2] for b in bodies), rel=1e-9)
    if name == "islands":
        assert report["n_bodies_input"] == 5 + 3  # motor mount, 3 boxes, 4 bosses
        assert report["n_cavities"] == 1


def test_one_triangle_and_collapsed_input_are_degenerate_like_before() -> None:
    for triangles in (box_triangles()[:1], np.repeat(box_triangles()[:1, :1], 3, axis=1)):
        with pytest.raises(InvalidInput) as info:
            ingest(to_binary_stl(triangles), "t.stl", ReconstructParams())
        assert info.value.code == "degenerate_mesh"


def test_units_scale_the_triangles_before_welding() -> None:
    box = box_triangles((1, 2, 3))
    result = ingest(to_binary_stl(box), "b.stl", ReconstructParams(units=Units.IN))
    _same_mesh(result.mesh, ref.weld(read_stl(to_binary_stl(box)) * 25.4))
    assert result.report["volume_mm3"] == pytest.approx(6 * 25.4**3, rel=1e-9)

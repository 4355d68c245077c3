"""pipeline/core/crossings.py: crossing triangles found exactly (two spheres meet on a
known circle), touching and shared-vertex contact not counted, and how far a crossing
reaches from the boundary two labelled patches share."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.core.crossings import crossing_pairs, crossing_reach
from pipeline.core.mesh import Mesh


def _spheres(offset: float) -> Mesh:
    a = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    b = a.copy()
    b.apply_translation((offset, 0.0, 0.0))
    return Mesh(np.vstack([a.vertices, b.vertices]),
                np.vstack([a.faces, b.faces + len(a.vertices)]))


def test_two_spheres_cross_on_their_circle() -> None:
    crossings = crossing_pairs(_spheres(1.0))
    assert len(crossings) > 50
    ends = crossings.segments.reshape(-1, 3)
    # the spheres' tessellations meet near x = 0.5, radius sqrt(0.75)
    assert np.abs(ends[:, 0] - 0.5).max() < 0.02
    radius = np.linalg.norm(ends[:, 1:], axis=1)
    assert radius.max() <= np.sqrt(0.75) + 1e-9 and radius.min() > 0.83
    length = np.linalg.norm(crossings.segments[:, 1] - crossings.segments[:, 0], axis=1).sum()
    assert length == pytest.approx(2 * np.pi * np.sqrt(0.75), rel=0.02)
    assert np.all(crossings.tri_a < crossings.tri_b)


def test_apart_touching_and_labelled_alike_do_not_count() -> None:
    assert len(crossing_pairs(_spheres(2.5))) == 0
    one = trimesh.creation.icosphere(subdivisions=4)
    assert len(crossing_pairs(Mesh(one.vertices, one.faces))) == 0
    # the same two spheres as one label: nothing is tested
    mesh = _spheres(1.0)
    assert len(crossing_pairs(mesh, np.zeros(mesh.n_faces, np.int64))) == 0
    # a triangle whose corner lies on another's plane touches it, no more
    touch = Mesh(np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [1, 1, 0], [1, 1, 3], [2, 1, 3.0]]),
                 np.array([[0, 1, 2], [3, 4, 5]]))
    assert len(crossing_pairs(touch)) == 0


def _fold(tip_z: float) -> tuple[Mesh, np.ndarray]:
    """Patch 0: the square [0, 10]² at z = 0; patch 1 shares its edge y = 0, rises to
    z = 1 at y = 5 and ends at z = ``tip_z`` at y = 10."""
    vertices = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0],
                         [0, 5, 1], [10, 5, 1], [0, 10, tip_z], [10, 10, tip_z]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 5, 1], [0, 4, 5], [4, 7, 5], [4, 6, 7]])
    return Mesh(vertices, faces), np.array([0, 0, 1, 1, 1, 1])


def test_reach_is_measured_from_the_shared_edge() -> None:
    mesh, labels = _fold(-1.0)
    crossings = crossing_pairs(mesh, labels)
    assert len(crossings) >= 1
    # patch 1 passes through patch 0 along y = 7.5, 7.5 from the edge they share
    assert np.allclose(crossings.segments[:, :, 1], 7.5)
    assert crossing_reach(mesh, labels, crossings) == {(0, 1): pytest.approx(7.5)}
    mesh, labels = _fold(1.0)  # stays above: no crossing
    assert len(crossing_pairs(mesh, labels)) == 0


def test_patches_that_share_nothing_reach_infinitely_far() -> None:
    mesh = _spheres(1.0)
    labels = np.repeat([3, 7], mesh.n_faces // 2)
    crossings = crossing_pairs(mesh, labels)
    assert crossing_reach(mesh, labels, crossings) == {(3, 7): np.inf}

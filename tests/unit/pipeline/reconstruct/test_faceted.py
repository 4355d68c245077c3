"""The faceted strategy (pipeline/reconstruct/faceted.py) on meshes OCC cannot build
edge by edge: an edge shorter than OCC's confusion distance ("Could not make an edge
between vertices ..." on a public mesh) is collapsed first, and the result is one valid
solid with the mesh's volume."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.core.mesh import Mesh
from pipeline.core.topology import edge_stats, split_bodies
from pipeline.errors import ReconstructionFailed
from pipeline.kernels.occ import faceted_solid
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.faceted import buildable_mesh, faceted
from pipeline.reconstruct.gates import Judge


def _sphere_with_a_tiny_edge() -> tuple[Mesh, Mesh]:
    """(an icosphere of r 10 mm, the same with one edge's ends 1e-8 mm apart)."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    clean = Mesh(s.vertices, s.faces)
    a, b = (int(i) for i in s.faces[0, :2])
    vertices = np.array(s.vertices)
    vertices[b] = vertices[a] + 1e-8
    return clean, Mesh(vertices, s.faces)


def test_an_edge_occ_cannot_make_is_collapsed_and_the_solid_builds() -> None:
    clean, tiny = _sphere_with_a_tiny_edge()
    bodies = tuple(split_bodies(tiny))
    with pytest.raises(ReconstructionFailed, match="Could not make an edge"):
        faceted_solid(tiny, bodies)  # what the strategy used to end with
    fixed, fixed_bodies, note = buildable_mesh(tiny, bodies)
    assert fixed.n_vertices == tiny.n_vertices - 1 and fixed.n_faces == tiny.n_faces - 2
    assert edge_stats(fixed.faces).is_closed_oriented and len(fixed_bodies) == 1
    assert note is not None and "1 vertices, 2 faces fewer" in note
    result = faceted(ReconstructInputs(mesh=tiny, bodies=bodies, reference=clean),
                     Judge(clean, 1), lambda step, fraction: None)
    assert result.judged.passed, result.judged.gates_as_dicts()
    assert result.judged.check.volume_mm3 == pytest.approx(clean.volume_mm3, rel=1e-4)
    assert note in result.warnings


def test_a_clean_mesh_is_built_as_it_is() -> None:
    clean, _ = _sphere_with_a_tiny_edge()
    bodies = tuple(split_bodies(clean))
    assert buildable_mesh(clean, bodies) == (clean, bodies, None)

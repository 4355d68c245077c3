"""The union-of-balls rebuild (pipeline/core/voxel.py) and the thickness variant's fallback
to it when the displaced surface folds (pipeline/reconstruct/thicken.py::scaled_shape)."""

from __future__ import annotations

import numpy as np
import pytest
from pipeline_shapes import box_triangles

from pipeline.core.meshops import check_closed_mesh, weld
from pipeline.core.topology import split_bodies
from pipeline.core.voxel import HoleCut, ball_union_surface
from pipeline.medial.stage import run_medial
from pipeline.reconstruct.thicken import SurfaceFolds, scaled_shape, thicken


def test_one_ball_is_a_closed_outward_sphere_of_its_volume() -> None:
    mesh, report = ball_union_surface(np.array([[1.0, 2.0, 3.0]]), np.array([10.0]))
    assert check_closed_mesh(mesh) is None
    assert abs(mesh.volume_mm3 / (4 / 3 * np.pi * 1000.0) - 1.0) < 0.01  # positive: outward
    radial = np.linalg.norm(mesh.vertices - [1.0, 2.0, 3.0], axis=1)
    assert np.abs(radial - 10.0).max() < 0.5 * report["voxel_mm"]


def test_a_slab_of_balls_with_a_hole_cut_through_it() -> None:
    # balls r = 2 on z = 0 every 1 mm over 40 x 40 mm: a slab 4 mm thick with rounded rims
    g = np.arange(-20.0, 20.01, 1.0)
    x, y = np.meshgrid(g, g, indexing="ij")
    centres = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    radii = np.full(len(centres), 2.0)
    hole = HoleCut(np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]), 5.0, (-2.0, 4.0))
    plain, _ = ball_union_surface(centres, radii, voxel_mm=0.4)
    holed, report = ball_union_surface(centres, radii, holes=(hole,), voxel_mm=0.4)
    assert report["n_holes_cut"] == 1
    for mesh in (plain, holed):
        assert check_closed_mesh(mesh) is None
        top = mesh.vertices[np.abs(mesh.vertices[:, :2]).max(axis=1) < 15, 2]
        assert abs(top.max() - 2.0) < 0.1 and abs(top.min() + 2.0) < 0.1
    # the hole: a handle (Euler characteristic 0 instead of 2), no material inside r = 5
    euler = [m.n_vertices - len(np.unique(np.sort(m.faces[:, [0, 1, 1, 2, 2, 0]]
                                                  .reshape(-1, 2), axis=1), axis=0))
             + m.n_faces for m in (plain, holed)]
    assert euler == [2, 0]
    radial = np.linalg.norm(holed.vertices[:, :2], axis=1)
    assert radial.min() > 5.0 - 0.2
    removed = plain.volume_mm3 - holed.volume_mm3
    assert abs(removed / (np.pi * 25.0 * 4.0) - 1.0) < 0.03


def test_walls_that_grow_into_each_other_are_rebuilt_from_the_balls() -> None:
    # two 4 mm plates 0.6 mm apart: at s = 1.25 each face moves 0.5 mm and they collide
    lower = box_triangles((40.0, 40.0, 4.0))
    upper = box_triangles((40.0, 40.0, 4.0), origin=(0.0, 0.0, 4.6))
    stage = run_medial(weld(np.concatenate([lower, upper])))
    with pytest.raises(SurfaceFolds) as fold:
        thicken(stage.surface, stage.axis, 1.25)
    assert "self-intersecting" in fold.value.problem or "flipped" in fold.value.problem
    hole = HoleCut(np.array([20.0, 20.0, 0.0]), np.array([0.0, 0.0, 1.0]), 4.0, (-1.0, 9.6))
    shape = scaled_shape(stage.surface, stage.axis, 1.25, target_faces=3000, holes=(hole,))
    assert shape.report["method"] == "union_of_balls" and shape.surface is None
    assert any("rebuilt from the scaled medial balls" in w for w in shape.report["warnings"])
    reference = shape.prepared.reference
    assert check_closed_mesh(reference) is None
    assert len(split_bodies(reference)) == 1  # the walls merged
    inner = reference.vertices[np.abs(reference.vertices[:, :2] - 20.0).max(axis=1) < 12]
    # the merged wall spans the two grown plates: z from -0.5 to 8.6 + 0.5
    assert abs(inner[:, 2].min() + 0.5) < 0.15 and abs(inner[:, 2].max() - 9.1) < 0.15
    # built from the union with the hole shut, judged against the union minus the hole
    assert shape.report["n_holes_cut_in_reference"] == 1
    assert np.linalg.norm(reference.vertices[:, :2] - 20.0, axis=1).min() > 4.0 - 0.2
    assert np.linalg.norm(shape.prepared.mesh.vertices[:, :2] - 20.0, axis=1).min() < 1.0
    hole_volume = np.pi * 16.0 * 9.6
    assert abs((shape.prepared.mesh.volume_mm3 - reference.volume_mm3) / hole_volume - 1) < 0.05
    assert len(split_bodies(shape.prepared.mesh)) == 1


def test_a_small_enclosed_gap_is_filled_and_a_large_cavity_kept() -> None:
    # a hollow ball: balls r = 1.5 on a sphere of radius 10 enclose a real cavity
    u = np.linspace(0, np.pi, 40)
    v = np.linspace(0, 2 * np.pi, 80)
    uu, vv = np.meshgrid(u, v)
    shell = 10.0 * np.stack([np.sin(uu) * np.cos(vv), np.sin(uu) * np.sin(vv),
                             np.cos(uu)], axis=-1).reshape(-1, 3)
    hollow, report = ball_union_surface(shell, np.full(len(shell), 1.5), voxel_mm=0.3)
    assert report["n_small_voids_filled"] == 0
    bodies = split_bodies(hollow)
    assert len(bodies) == 1 and len(bodies[0].cavities) == 1
    # a gap about 1 mm across between 38 balls r = 1 around it and a ball r = 6 beside
    # it (without the fill it comes out as a cavity shell)
    ring = np.array([[1.6 * np.cos(a), 1.6 * np.sin(a), z]
                     for a in np.linspace(0, 2 * np.pi, 12) for z in (-1.2, 0.0, 1.2)]
                    + [[0, 0, 1.6], [0, 0, -1.6]])
    centres = np.concatenate([[[6.8, 0.0, 0.0]], ring])
    radii = np.concatenate([[6.0], np.full(len(ring), 1.0)])
    filled, report = ball_union_surface(centres, radii, voxel_mm=0.2)
    assert report["n_small_voids_filled"] == 1
    assert [len(body.cavities) for body in split_bodies(filled)] == [0]

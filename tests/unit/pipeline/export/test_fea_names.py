"""Named STEP faces carried onto a tet mesh that was filled from a surface (export's
fallbacks), by distance: real OCC, real gmsh."""

from __future__ import annotations

import numpy as np
import pytest
from ideal_shapes import PLATE_HOLES, PLATE_SIZE, drilled_plate_mesh

from pipeline.core.distance import nearest_on_mesh
from pipeline.core.meshops import weld
from pipeline.core.topology import split_bodies
from pipeline.decompose.ideal import Cylinder, detect_ideal_geometry
from pipeline.export.fea.artifacts import fea_artifacts
from pipeline.export.fea.mesh import transfer_named_groups
from pipeline.export.fea.surface import surface_tet_mesh
from pipeline.kernels.occ import faceted_solid, fix_orientation, unify_faces
from pipeline.reconstruct.gates import Judge

#: the fallback surface's holes are this much wider than the STEP's exact ones (mm), as
#: a prepared mesh lies off the exact hole by its fit residual
OFFSET_MM = 0.2


@pytest.fixture(scope="module")
def named_plate() -> tuple[bytes, list[Cylinder]]:
    mesh = drilled_plate_mesh()
    ideal = detect_ideal_geometry(mesh)
    judged = Judge(mesh, 1, ideal=ideal)(
        unify_faces(fix_orientation(faceted_solid(mesh, split_bodies(mesh)))))
    assert judged.passed, judged.failed_gates
    holes = [p for p in ideal.primitives if isinstance(p, Cylinder) and p.kind == "hole"]
    assert len(holes) == len(PLATE_HOLES)
    return judged.step, holes


@pytest.fixture(scope="module")
def filled():
    return surface_tet_mesh(drilled_plate_mesh(radius_offset_mm=OFFSET_MM), element_size_mm=2.0)


def test_hole_groups_cover_the_hole_walls_and_nothing_else(named_plate, filled):
    step, holes = named_plate
    fea = transfer_named_groups(step, filled, tolerance_mm=1.0)
    assert {h.name for h in holes} <= set(fea.face_groups)  # the plate's flange_k too
    for hole in holes:
        corners = fea.nodes[fea.face_groups[hole.name]]
        along = corners - hole.axis_point
        radial = np.linalg.norm(along - np.outer(along @ hole.axis_dir, hole.axis_dir)
                                .reshape(along.shape), axis=-1)
        # every corner on the (wider) hole wall: no flange triangle at the rim got in
        assert np.abs(radial - (hole.radius_mm + OFFSET_MM)).max() < 0.05
        area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                             corners[:, 2] - corners[:, 0]), axis=1).sum()
        wall = 2 * np.pi * (hole.radius_mm + OFFSET_MM) * PLATE_SIZE[2]
        assert 0.8 * wall <= area <= 1.01 * wall, (hole.name, area, wall)
        assert fea.stats["named_groups"][hole.name] == len(corners)
    files, counts = fea_artifacts(fea, None)
    for hole in holes:
        assert counts[hole.name]["n_triangles"] == len(fea.face_groups[hole.name])
        assert hole.name.encode() in files["mesh.msh"]
        assert hole.name.upper().encode() in files["mesh.inp"].upper()


def test_a_surface_farther_off_than_the_tolerance_gets_no_groups(named_plate, filled):
    step, holes = named_plate
    fea = transfer_named_groups(step, filled, tolerance_mm=OFFSET_MM / 2)
    assert not {h.name for h in holes} & set(fea.face_groups)  # the flanges did not move
    assert fea.face_groups


def test_a_step_without_names_or_unreadable_leaves_the_mesh_alone(filled):
    assert transfer_named_groups(b"not a STEP file", filled, tolerance_mm=1.0) is filled


def test_nearest_on_mesh_distance_and_normal():
    square = weld(np.array([[[0, 0, 0], [10, 0, 0], [10, 10, 0]],
                            [[0, 0, 0], [10, 10, 0], [0, 10, 0]]], dtype=float))
    points = np.array([[5.0, 5.0, 2.0], [12.0, 5.0, 0.0], [3.0, 7.0, -1.5]])
    dist, normals = nearest_on_mesh(points, square)
    assert dist == pytest.approx([2.0, 2.0, 1.5])
    assert normals == pytest.approx(np.tile([0.0, 0.0, 1.0], (3, 1)))

"""The OpenCASCADE door (pipeline/kernels/occ.py, faces.py, bspline.py) on shapes with known
answers: booleans that raise, cylinders, face surfaces, ray crossings, a loft."""

from __future__ import annotations

import numpy as np
import pytest
from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
from OCP.TopoDS import TopoDS_Shape

from pipeline.errors import ReconstructionFailed
from pipeline.kernels.bspline import loft_through_circles
from pipeline.kernels.faces import face_surfaces, ray_crossings
from pipeline.kernels.occ import (
    BooleanFailed,
    boolean,
    check_shape,
    count_solids,
    cylinder_solid,
    shape_volume,
)


def _box(size: float = 10.0) -> TopoDS_Shape:
    return BRepPrimAPI_MakeBox(size, size, size).Shape()


def test_boolean_cut_and_fuse_have_the_exact_volume() -> None:
    hole = cylinder_solid(np.array([5.0, 5.0, -1.0]), np.array([0.0, 0.0, 1.0]), 2.0, 12.0)
    cut = boolean("cut", _box(), hole, what="a hole")
    assert shape_volume(cut) == pytest.approx(1000.0 - np.pi * 4.0 * 10.0, rel=1e-6)
    boss = cylinder_solid(np.array([5.0, 5.0, 10.0]), np.array([0.0, 0.0, 1.0]), 2.0, 3.0)
    fused = boolean("fuse", _box(), boss, what="a boss")
    assert shape_volume(fused) == pytest.approx(1000.0 + np.pi * 4.0 * 3.0, rel=1e-6)
    assert count_solids(fused) == 1 and check_shape(fused).valid


def test_a_failed_boolean_raises_with_what_was_built() -> None:
    with pytest.raises(BooleanFailed, match="the null tool") as info:
        boolean("fuse", _box(), TopoDS_Shape(), what="the null tool")
    assert isinstance(info.value, ReconstructionFailed)
    assert info.value.code == "reconstruction_failed"
    with pytest.raises(ValueError, match="fuse"):
        boolean("intersect", _box(), _box(), what="two boxes")


def test_cylinder_needs_a_positive_size() -> None:
    with pytest.raises(ReconstructionFailed):
        cylinder_solid(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.0, 1.0)


def test_face_surfaces_of_a_drilled_box() -> None:
    hole = cylinder_solid(np.array([5.0, 5.0, -1.0]), np.array([0.0, 0.0, 1.0]), 2.0, 12.0)
    faces = face_surfaces(boolean("cut", _box(), hole, what="a hole"))
    kinds = sorted(f.kind for f in faces)
    assert kinds.count("plane") == 6 and 1 <= kinds.count("cylinder") <= 2
    for f in faces:
        if f.kind == "cylinder":
            assert f.radius_mm == pytest.approx(2.0)
            assert abs(f.axis_dir[2]) == pytest.approx(1.0)
            np.testing.assert_allclose(f.axis_point[:2], [5.0, 5.0], atol=1e-9)
        else:
            assert np.linalg.norm(f.axis_dir) == pytest.approx(1.0)
    tops = [f for f in faces if f.kind == "plane" and abs(f.axis_dir[2]) > 0.99
            and f.centroid[2] > 9.99]
    assert len(tops) == 1


def test_ray_crossings_through_a_box() -> None:
    origins = np.array([[5.0, 5.0, -20.0], [50.0, 50.0, -20.0]])
    inside, outside = ray_crossings(_box(), origins, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(inside, [20.0, 30.0], atol=1e-7)
    assert outside.size == 0


def test_loft_through_circles_is_a_solid_of_the_frustum_volume() -> None:
    centers = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0], [0.0, 0.0, 10.0]])
    directions = np.tile([0.0, 0.0, 1.0], (3, 1))
    shape = loft_through_circles(centers, directions, np.array([2.0, 2.0, 2.0]))
    assert count_solids(shape) == 1
    assert shape_volume(shape) == pytest.approx(np.pi * 4.0 * 10.0, rel=1e-3)

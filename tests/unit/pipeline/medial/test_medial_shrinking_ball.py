"""Known-answer tests of the shrinking-ball medial axis (pipeline.medial.shrinking_ball)."""

from __future__ import annotations

import numpy as np
import pytest
from pipeline_shapes import box_surface_samples, cylinder_samples, torus_samples

from pipeline.errors import InvalidInput
from pipeline.medial.shrinking_ball import shrinking_ball


@pytest.fixture(scope="module")
def plate():
    rng = np.random.default_rng(1)
    return box_surface_samples((100.0, 60.0, 4.0), 0.5, rng)


def test_plate_mid_plane_and_half_thickness(plate):
    points, normals = plate
    balls = shrinking_ball(points, normals)
    inner = ((points[:, 0] > 10) & (points[:, 0] < 90) & (points[:, 1] > 10)
             & (points[:, 1] < 50) & (np.abs(normals[:, 2]) > 0.5))
    assert balls.valid[inner].all()
    z_err = np.abs(balls.centers[inner, 2] - 2.0)
    r_err = np.abs(balls.radii[inner] - 2.0)
    assert np.percentile(z_err, 95) <= 0.01 * 4.0
    assert np.percentile(r_err, 95) <= 0.02 * 2.0
    # balls are empty: no sample strictly inside any ball (sampled maximality)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(points).query(balls.centers[inner][::50])
    assert (d >= balls.radii[inner][::50] * (1 - 1e-3)).all()


def test_torus_core_circle_and_minor_radius():
    rng = np.random.default_rng(2)
    points, normals = torus_samples(30_000, rng)
    balls = shrinking_ball(points, normals)
    c = balls.centers[balls.valid]
    diag = float(np.linalg.norm(points.max(0) - points.min(0)))
    to_core = np.hypot(np.hypot(c[:, 0], c[:, 1]) - 30.0, c[:, 2])
    assert np.percentile(to_core, 95) <= 0.002 * diag
    assert np.percentile(np.abs(balls.radii[balls.valid] - 6.0), 95) <= 0.02 * 6.0


def test_cylinder_axis():
    rng = np.random.default_rng(3)
    points, normals = cylinder_samples(30_000, rng)
    balls = shrinking_ball(points, normals)
    side = (np.abs(normals[:, 2]) < 0.5) & (points[:, 2] > 10) & (points[:, 2] < 70)
    off_axis = np.hypot(balls.centers[side, 0], balls.centers[side, 1])
    assert np.percentile(off_axis, 95) <= 0.02 * 5.0
    assert np.percentile(np.abs(balls.radii[side] - 5.0), 95) <= 0.02 * 5.0


def test_box_medial_sheets():
    """Cube 20 mm: from a face's middle the ball reaches the centre plane family;
    every centre lies on a known medial sheet: a plane |x_i - 10| = |x_j - 10|
    (diagonal sheets) — i.e. the two largest of |x - 10| components are equal."""
    rng = np.random.default_rng(4)
    points, normals = box_surface_samples((20.0, 20.0, 20.0), 0.4, rng)
    balls = shrinking_ball(points, normals)
    ok = balls.valid & (balls.radii > 1.0)
    d = np.sort(np.abs(balls.centers[ok] - 10.0), axis=1)
    # the ball touches its own face and the nearest other face at equal distance
    dist_own = 10.0 - d[:, 2]
    dist_next = 10.0 - d[:, 1]
    assert np.percentile(np.abs(dist_own - dist_next), 95) <= 0.02 * 20.0
    assert np.percentile(np.abs(balls.radii[ok] - dist_own), 95) <= 0.02 * 20.0


def test_union_of_balls_reproduces_the_surface():
    """Every sample lies on the boundary of the union of balls: its distance to the
    union (min over balls of |x - c| - r) is ~0 (bound: 0.1 % of the diagonal at 30k)."""
    rng = np.random.default_rng(5)
    points, normals = torus_samples(30_000, rng)
    balls = shrinking_ball(points, normals)
    from scipy.spatial import cKDTree

    test = rng.choice(len(points), 2000, replace=False)
    v = balls.valid
    tree = cKDTree(balls.centers[v])
    _, idx = tree.query(points[test], k=64)
    spokes = points[test][:, None] - balls.centers[v][idx]
    gap = np.linalg.norm(spokes, axis=2) - balls.radii[v][idx]
    err = np.abs(gap.min(axis=1))
    diag = float(np.linalg.norm(points.max(0) - points.min(0)))
    assert np.percentile(err, 95) <= 0.001 * diag


def test_input_not_modified(plate):
    points, normals = plate
    p0, n0 = points.copy(), normals.copy()
    points.flags.writeable = False
    shrinking_ball(points, normals, warm_stride=1)
    assert np.array_equal(points, p0) and np.array_equal(normals, n0)


def test_warm_start_matches_cold_start():
    rng = np.random.default_rng(6)
    points, normals = torus_samples(8000, rng)
    warm = shrinking_ball(points, normals)
    cold = shrinking_ball(points, normals, warm_stride=1)
    # equal up to the convergence slack (a ball may end anywhere in its shell)
    from pipeline.tolerances import MAT_CONVERGENCE_FRACTION

    assert np.allclose(warm.radii, cold.radii, rtol=2 * MAT_CONVERGENCE_FRACTION)


@pytest.mark.parametrize("points, normals", [
    (np.zeros((0, 3)), np.zeros((0, 3))),
    (np.zeros((10, 3)), np.ones((10, 3))),
    (np.ones((10, 3)), np.zeros((10, 3))),
    (np.full((10, 3), np.nan), np.ones((10, 3))),
    (np.zeros((10, 2)), np.ones((10, 2))),
])
def test_empty_or_degenerate_input_raises(points, normals):
    with pytest.raises(InvalidInput):
        shrinking_ball(points, normals)

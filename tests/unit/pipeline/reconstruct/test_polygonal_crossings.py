"""In-place repair of polygonal faces that cut through each other (issue 15,
polygonal/crossfix.py): a rounded cube of merged B-spline patches
whose top has the samples of one quad pushed down through the bottom is caught by the
crossing check; the repair lifts the dent out of the bottom, the faces no longer cross
and the solid is valid; the samples away from the crossing are not moved."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.kernels.occ import check_shape, shape_volume
from pipeline.reconstruct.gates import crossing_faults
from pipeline.reconstruct.polygonal import build
from pipeline.reconstruct.polygonal.crossfix import sewn, smooth_near, uncrossed
from pipeline.reconstruct.polygonal.layout import rectangular_patches
from pipeline.reconstruct.polygonal.quadmesh import QuadMesh, check_quads
from pipeline.reconstruct.polygonal.subdivide import limit_grids

SIDE_MM = 10.0
N = 8  # quads a side of every cube face
#: patches at most this many quads a side (the layout would wrap one patch over three
#: cube faces, and a face crossing itself is no pair of faces)
PATCH_MAX_SIDE = 4
QUAD_MM = SIDE_MM / N
DIAG_MM = SIDE_MM * np.sqrt(3.0)


def _cube_quads() -> QuadMesh:
    """A closed, outward N x N quad mesh on every face of the cube [0, SIDE_MM]^3."""
    vertices: list[tuple[float, float, float]] = []
    index: dict[tuple[float, float, float], int] = {}
    quads = []
    t = np.linspace(0.0, SIDE_MM, N + 1)

    def vid(p: np.ndarray) -> int:
        key = tuple(np.round(p, 9).tolist())
        if key not in index:
            index[key] = len(vertices)
            vertices.append(key)
        return index[key]

    for axis in range(3):
        for high in (False, True):
            u_axis, v_axis = (axis + 1) % 3, (axis + 2) % 3
            if high:
                u_axis, v_axis = v_axis, u_axis  # keep every face wound outward
            for i in range(N):
                for j in range(N):
                    corners = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = np.zeros(3)
                        p[axis] = SIDE_MM if high else 0.0
                        p[u_axis], p[v_axis] = t[i + di], t[j + dj]
                        corners.append(vid(p))
                    quads.append(corners)
    mesh = QuadMesh(np.array(vertices), np.array(quads, dtype=np.int64))
    if check_quads(mesh).volume_mm3 < 0:
        mesh = QuadMesh(mesh.vertices, mesh.quads[:, ::-1].copy())
    return mesh


def _pushed_cube() -> tuple[build._ShellPatches, np.ndarray, int]:
    """The cube's limit points with the samples of a top quad near the middle pushed
    from z = SIDE_MM to 0.5 mm below the bottom (a dent three quads wide: BRepMesh
    does not see a one-sample spike); the patches built on them. Returns the shell, the
    unpushed points and the index of the pushed quad's centre sample."""
    quads = _cube_quads()
    check = check_quads(quads)
    assert check.ok(2) and check.volume_mm3 == pytest.approx(SIDE_MM**3)
    points, grids = limit_grids(quads.vertices, quads.quads, 1)
    centres = quads.vertices[quads.quads].mean(axis=1)
    top = np.flatnonzero(np.isclose(centres[:, 2], SIDE_MM))
    f = top[np.argmin(np.linalg.norm(centres[top, :2] - [4.4, 4.4], axis=1))]
    sample = int(grids[f, 1, 1])
    pushed = points.copy()
    pushed[grids[f].ravel(), 2] = -0.5
    patches = rectangular_patches(quads.quads, max_side=PATCH_MAX_SIDE)
    return build._ShellPatches(quads, pushed, grids, 2, patches), points, sample


def test_a_sample_pushed_through_the_bottom_is_found_and_put_back() -> None:
    shell, unpushed, sample = _pushed_cube()
    assert np.isclose(unpushed[sample, 2], SIDE_MM)  # the top is flat in its middle
    budget = build.CpuBudget(float("inf"))
    solid, _ = sewn([shell], QUAD_MM, budget)
    before = crossing_faults(solid, diag_mm=DIAG_MM)
    clean, _ = sewn([build._ShellPatches(shell.quads, unpushed, shell.grids, 2,
                                                shell.patches)], QUAD_MM, budget)
    assert not crossing_faults(clean, diag_mm=DIAG_MM)  # the unpushed cube is clean
    assert before and len(before.points)  # the pushed top cuts through the bottom
    repaired, rounds = uncrossed(solid, [shell], QUAD_MM, budget, diag_mm=DIAG_MM)
    assert rounds[0]["n_suspects"] >= 1 and rounds[0]["n_samples_smoothed"] >= 1
    assert rounds[-1].get("n_crossing", 0) == 0
    assert not crossing_faults(repaired, diag_mm=DIAG_MM)
    # the dent is lifted out of the bottom (smoothing keeps every sample between the
    # lowest and highest of its region: nothing overshoots the top)
    dent = shell.grids[np.flatnonzero((shell.grids == sample).any(axis=(1, 2)))].ravel()
    assert 0.0 < shell.points[dent, 2].min() and shell.points[dent, 2].max() <= SIDE_MM + 1e-9
    assert check_shape(repaired).valid and shape_volume(repaired) > 0.97 * SIDE_MM**3


def test_smoothing_moves_only_the_samples_inside_the_region() -> None:
    shell, _, sample = _pushed_cube()
    points0 = shell.points.copy()
    near = np.array([[shell.points[sample, 0], shell.points[sample, 1], 0.0]])
    new, moved = smooth_near(shell.points, shell.grids, near, radius_mm=QUAD_MM,
                             iterations=10)
    assert np.array_equal(shell.points, points0)  # the input is not modified
    assert moved[sample] and moved.sum() < len(moved) // 10
    assert np.array_equal(new[~moved], points0[~moved])
    per_quad = shell.grids.reshape(len(shell.grids), -1)
    touched = moved[per_quad].any(axis=1)
    # a moved sample belongs to touched quads only: the faces elsewhere stay as built
    assert not moved[per_quad[~touched]].any()

"""Quad layouts that keep a shell's topology by construction (issue 15): the paired and
split fallback where QuadriFlow pinches, the checks before any patch, CPU budgets."""

from __future__ import annotations

import numpy as np
import pytest
from frame_shapes import voxel_frame

from pipeline.core.mesh import Mesh
from pipeline.core.topology import split_bodies
from pipeline.reconstruct.polygonal import build
from pipeline.reconstruct.polygonal.constants import (
    PAIR_MAX_CORNER_DEG,
    PAIR_MAX_FOLD_DEG,
)
from pipeline.reconstruct.polygonal.quadmesh import (
    QuadMesh,
    check_quads,
    decimate,
    euler_characteristic,
    paired_quads,
    split_polygons,
)

CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                   [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.float64)
CUBE_Q = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5],
                   [0, 4, 7, 3]], dtype=np.int64)
CUBE_T = np.concatenate([CUBE_Q[:, [0, 1, 2]], CUBE_Q[:, [0, 2, 3]]])


def _pair(v: np.ndarray, f: np.ndarray) -> QuadMesh:
    return paired_quads(v, f, max_fold_deg=PAIR_MAX_FOLD_DEG, max_corner_deg=PAIR_MAX_CORNER_DEG)


def test_split_polygons_refines_quads_and_triangles_into_a_closed_quad_mesh():
    quads = split_polygons(CUBE_V, CUBE_Q, np.zeros((0, 3), np.int64))
    check = check_quads(quads)
    assert check.n_quads == 24 and check.ok(2) and check.volume_mm3 == pytest.approx(1.0)
    mixed = split_polygons(CUBE_V, CUBE_Q[1:], CUBE_T[[0, 6]])  # the bottom face as triangles
    check = check_quads(mixed)
    assert check.n_quads == 5 * 4 + 2 * 3 and check.ok(2)


def test_pairing_a_cube_gives_back_its_six_squares():
    v0, f0 = CUBE_V.copy(), CUBE_T.copy()
    quads = _pair(CUBE_V, CUBE_T)
    # every pair is a unit square: 6 quads split into 24 (no triangle left over)
    check = check_quads(quads)
    assert check.n_quads == 24 and check.ok(2)
    assert np.array_equal(CUBE_V, v0) and np.array_equal(CUBE_T, f0)


def test_pairing_keeps_the_euler_characteristic_of_a_decimated_voxel_frame():
    frame = voxel_frame()
    euler = euler_characteristic(frame.n_vertices, frame.faces)
    assert euler == -14  # genus 8
    v, f = decimate(frame.vertices, frame.faces, 600)
    assert euler_characteristic(len(v), f) == euler  # decimation kept the topology
    quads = _pair(v, f)
    check = check_quads(quads)
    assert check.ok(euler)
    n_paired = (3 * len(f) - check.n_quads)  # each pair: 6 split quads become 4
    assert n_paired >= 0.5 * len(f)  # at least half the triangles paired


def _pinching(calls: list[int]):
    def quadriflow(vertices, faces, n_quads, *, seed):  # an open box: pinched
        calls.append(n_quads)
        return QuadMesh(CUBE_V.copy(), CUBE_Q[:5].copy())
    return quadriflow


def test_closed_quads_falls_back_to_paired_triangles_where_quadriflow_pinches(monkeypatch):
    calls: list[int] = []
    monkeypatch.setattr(build, "quadriflow", _pinching(calls))
    frame = voxel_frame()
    quads, check, method = build._closed_quads(frame, 1.0)
    assert calls and method == "paired_triangles" and check.ok(-14)
    # coarser than the quad size: fewer quads than QuadriFlow was asked for, and one more
    # subdivision level so that the samples stay as dense
    assert check.n_quads < calls[0] / 2
    assert build.subdivision_levels(quads, 1.0) == 2


def test_quadriflow_tries_that_cannot_fit_the_budget_are_refused(monkeypatch):
    calls: list[int] = []
    monkeypatch.setattr(build, "quadriflow", _pinching(calls))
    quads, check, method = build._closed_quads(voxel_frame(), 1.0,
                                               budget=build.CpuBudget(0.5))
    assert calls == [] and method == "paired_triangles" and check.ok(-14)


def test_an_attempt_over_its_cpu_budget_stops_before_the_patches():
    frame = voxel_frame()
    with pytest.raises(build.AttemptOverBudget, match="stopped before limit points"):
        build._build(frame, split_bodies(frame), 1.0, lambda *a: None, (0.0, 1.0),
                     budget=build.CpuBudget(-1.0))


def test_a_layout_with_the_wrong_topology_is_refused_before_any_patch(monkeypatch):
    """A parent layout of another genus is not used; nothing is built from it."""
    monkeypatch.setattr(build, "quadriflow", _pinching([]))
    frame = voxel_frame()
    wrong = QuadMesh(CUBE_V * 10.0, CUBE_Q)  # closed, genus 0: the frame has genus 8
    quads, check, method = build._closed_quads(frame, 1.0, wrong)
    assert method == "paired_triangles" and check.euler == -14


def test_cube_of_paired_triangles_is_a_mesh_the_layout_accepts():
    mesh = Mesh(CUBE_V * 10.0, CUBE_T)
    quads, check, method = build._closed_quads(mesh, 2.0, fallback=True,
                                               budget=build.CpuBudget(0.0))
    assert method == "paired_triangles" and check.ok(2)


def test_a_shell_quadriflow_could_not_close_skips_it_on_the_next_attempt(monkeypatch):
    calls: list[int] = []
    monkeypatch.setattr(build, "quadriflow", _pinching(calls))
    frame = voxel_frame()
    pinched: set = set()
    layouts = []
    monkeypatch.setattr(build, "_closed_quads",
                        lambda *a, _f=build._closed_quads, **k: layouts.append(k) or _f(*a, **k))

    class Stop(Exception):
        pass

    def stop(*a, **k):  # after the layouts: only they matter here
        raise Stop

    monkeypatch.setattr(build, "limit_grids", stop)
    for size in (1.0, 0.7):
        with pytest.raises(Stop):
            build._build(frame, split_bodies(frame), size, lambda *a: None, (0.0, 1.0),
                         pinched=pinched)
    assert len(calls) == 3 and len(pinched) == 1  # QuadriFlow's seeds on the first only
    assert [k["quadriflow_first"] for k in layouts] == [True, False]

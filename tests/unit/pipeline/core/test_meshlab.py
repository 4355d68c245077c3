"""pymeshlab filter calls independent of what ran before (pipeline/core/meshlab.py).

pymeshlab keeps a value that one call passed as the filter's default for later calls in
the process; the first test shows that this happens (so that the others could fail), the
others that :func:`run_filter` is not moved by it."""

from __future__ import annotations

import numpy as np
import pymeshlab
import pytest
import trimesh

from pipeline.core.mesh import Mesh
from pipeline.core.meshlab import run_filter
from pipeline.core.meshops import from_meshset, to_meshset


def _torus() -> Mesh:
    ring = trimesh.creation.torus(major_radius=30.0, minor_radius=6.0)
    return Mesh(np.asarray(ring.vertices), np.asarray(ring.faces))


def _remeshed(mesh: Mesh, *, raw: bool) -> Mesh:
    ms = to_meshset(mesh)
    params = {"iterations": 2, "targetlen": pymeshlab.PureValue(1.5),
              "maxsurfdist": pymeshlab.PureValue(1e-3)}
    if raw:
        ms.meshing_isotropic_explicit_remeshing(**params)
    else:
        run_filter(ms, "meshing_isotropic_explicit_remeshing", **params)
    return from_meshset(ms)


def _skip_the_distance_check(mesh: Mesh) -> None:
    to_meshset(mesh).meshing_isotropic_explicit_remeshing(
        iterations=1, targetlen=pymeshlab.PureValue(3.0), checksurfdist=False)


def _same(a: Mesh, b: Mesh) -> bool:
    return (a.n_vertices == b.n_vertices and a.n_faces == b.n_faces
            and np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces))


def test_pymeshlab_keeps_a_passed_parameter_as_the_default_for_raw_calls():
    torus = _torus()
    run_filter(to_meshset(torus), "meshing_isotropic_explicit_remeshing", iterations=1,
               targetlen=pymeshlab.PureValue(3.0))  # the documented defaults, for a start
    before = _remeshed(torus, raw=True)
    _skip_the_distance_check(torus)
    after = _remeshed(torus, raw=True)
    # the tight surface-distance check (the default) refuses most edge collapses; a raw
    # call after one that passed checksurfdist=False skips it
    assert after.n_vertices < 0.7 * before.n_vertices


def test_run_filter_remesh_is_the_same_after_other_parameters_were_passed():
    torus = _torus()
    before = _remeshed(torus, raw=False)
    _skip_the_distance_check(torus)
    after = _remeshed(torus, raw=False)
    assert _same(before, after)


def test_run_filter_decimation_is_the_same_after_other_parameters_were_passed():
    torus = _torus()

    def decimated() -> Mesh:
        ms = to_meshset(torus)
        run_filter(ms, "meshing_decimation_quadric_edge_collapse", targetfacenum=300)
        return from_meshset(ms)

    before = decimated()
    to_meshset(torus).meshing_decimation_quadric_edge_collapse(
        targetfacenum=200, planarquadric=True, preservetopology=True, qualitythr=0.9,
        optimalplacement=False)
    after = decimated()
    assert _same(before, after)


def test_run_filter_refuses_an_unknown_parameter_and_filter():
    ms = to_meshset(_torus())
    with pytest.raises(TypeError, match="targetlength"):
        run_filter(ms, "meshing_isotropic_explicit_remeshing", targetlength=1.0)
    with pytest.raises(KeyError):
        run_filter(ms, "meshing_no_such_filter")

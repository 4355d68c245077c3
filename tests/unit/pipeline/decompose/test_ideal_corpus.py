"""Corpus: the motor mount's non-design bolt holes become exact named cylinders (faceted)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.GeomAbs import GeomAbs_Cylinder

from pipeline.decompose.ideal import Cylinder, detect_ideal_geometry
from pipeline.ingest.stage import ingest
from pipeline.kernels.step import read_face_names
from pipeline.params import ReconstructParams, Strategy
from pipeline.prepare import prepare
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.gates import Judge
from pipeline.reconstruct.stage import STRATEGIES

DATA = Path(__file__).resolve().parents[3] / "data"
#: cases.json non_design_features: boss bolt holes r 4.5 about z (2 mm voxel mask).
BOLT_AXES = ((12.0, 12.0), (72.0, 12.0), (42.0, 66.0))
BOLT_RADIUS = 4.5


@pytest.mark.slow
def test_motor_mount_non_design_holes_exact_in_step():
    params = ReconstructParams()
    model = ingest((DATA / "otopo_motor_mount_3boss.stl").read_bytes(), "m.stl", params).mesh
    nd = ingest((DATA / "otopo_motor_mount_3boss_non_design.stl").read_bytes(), "nd.stl",
                params).mesh
    prepared = prepare(model, params.target_faces)
    ideal = detect_ideal_geometry(prepared.reference, non_design=nd)
    assert ideal.report["mode"] == "non_design"
    holes = [p for p in ideal.primitives if isinstance(p, Cylinder) and p.kind == "hole"]
    for x, y in BOLT_AXES:
        near = [h for h in holes if np.hypot(h.axis_point[0] - x, h.axis_point[1] - y) < 0.5]
        assert len(near) == 1, (x, y)
        hole = near[0]
        # the proposal's hole is an otopo marching-cubes + Taubin surface of 2 mm voxels
        assert abs(hole.radius_mm - BOLT_RADIUS) < 0.25
        assert abs(hole.axis_dir[2]) > np.cos(np.radians(2.0))
    inputs = ReconstructInputs(mesh=prepared.mesh, bodies=prepared.bodies,
                               reference=prepared.reference, params=params, ideal=ideal)
    judge = Judge(prepared.reference, len(prepared.bodies), ideal=ideal)
    judged = STRATEGIES[Strategy.FACETED](inputs, judge, lambda step, fraction: None).judged
    assert judged.passed, judged.failed_gates
    names = read_face_names(judged.step)
    for hole in holes:
        assert hole.name in names, hole.name
        for face in names[hole.name]:
            surf = BRepAdaptor_Surface(face)
            assert surf.GetType() == GeomAbs_Cylinder
            assert surf.Cylinder().Radius() == pytest.approx(hole.radius_mm, abs=1e-6)

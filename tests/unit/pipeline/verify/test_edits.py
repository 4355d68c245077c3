"""The edit check (pipeline/verify/edits.py, kernels/edits.py): a CAD user's first edits
(split at the centre plane, a drilled hole) on solids with known answers — a B-spline
box, the faceted solid of a TO result (the corpus's faceted outputs) — and what a
failure or a timeout reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from OCP.BRepBuilderAPI import BRepBuilderAPI_NurbsConvert
from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

from pipeline.core.meshops import decimate, orient_outward
from pipeline.core.topology import split_bodies
from pipeline.ingest.stage import ingest
from pipeline.kernels.occ import faceted_solid, fix_orientation, shape_volume, write_step
from pipeline.params import ReconstructParams
from pipeline.verify.edits import edit_check, edit_failures, edit_warnings, start_edit_check

DATA = Path(__file__).resolve().parents[3] / "data"


def test_a_bspline_box_splits_in_halves_and_takes_a_hole() -> None:
    box = BRepBuilderAPI_NurbsConvert(BRepPrimAPI_MakeBox(30.0, 20.0, 10.0).Shape(),
                                      True).Shape()
    report = edit_check(write_step(box, pcurves=True))
    assert report["passed"], report["failures"]
    split, drill = report["split"], report["drill"]
    assert split["axis"] == "x" and split["at_mm"] == pytest.approx(15.0)
    assert split["common_mm3"] == pytest.approx(3000.0, rel=1e-6)
    assert split["cut_mm3"] == pytest.approx(3000.0, rel=1e-6)
    assert drill["axis"] == "z" and drill["valid"]
    # through the full 10 mm: pi r² h
    assert drill["removed_mm3"] == pytest.approx(np.pi * drill["radius_mm"] ** 2 * 10.0,
                                                 rel=1e-3)
    assert edit_warnings(report) == []


def test_the_faceted_solid_of_a_to_result_passes() -> None:
    # the knuckle (tests/data, SKTopt) decimated like prepare does, as faceted builds it
    mesh = ingest((DATA / "sktopt_steering_knuckle.stl").read_bytes(), "knuckle.stl",
                  ReconstructParams()).mesh
    small = orient_outward(decimate(mesh, 1500))
    solid = fix_orientation(faceted_solid(small, split_bodies(small)))
    report = edit_check(write_step(solid))
    assert report["passed"], report["failures"]
    split = report["split"]
    assert abs(split["sum_error_pct"]) <= 0.01
    assert split["whole_mm3"] == pytest.approx(shape_volume(solid), rel=1e-9)
    assert 0.1 < split["common_mm3"] / split["whole_mm3"] < 0.9
    assert report["drill"]["removed_mm3"] > 0.0


def test_failures_say_what_went_wrong() -> None:
    facts = {"split": {"axis": "x", "at_mm": 5.0, "common_valid": True, "cut_valid": False,
                       "sum_error_pct": 0.2},
             "drill": {"axis": "z", "valid": True, "removed_mm3": 0.0}}
    failures = edit_failures(facts)
    assert len(failures) == 3
    assert "cut" in failures[0] and "not a valid solid" in failures[0]
    assert "+0.2000 %" in failures[1] and "removed no material" in failures[2]
    facts = {"split": {"axis": "y", "at_mm": 1.0, "error": "The common of it failed."},
             "drill": {"axis": "x", "error": "no line across the shortest side meets material"}}
    assert [f.split(":")[0] for f in edit_failures(facts)] == [
        "splitting at the y = 1 mm plane", "drilling along x"]


def test_edits_that_run_out_of_time_fail_the_check_not_the_job() -> None:
    box = BRepPrimAPI_MakeBox(30.0, 20.0, 10.0).Shape()
    report = edit_check(write_step(box), timeout_s=0.05)
    assert report == {"passed": False, "failures": ["the edits did not finish within 0.05 s"],
                      "seconds": report["seconds"], "seconds_waited": report["seconds_waited"]}
    assert edit_warnings(report) == ["a CAD user's first edits fail on the STEP: the edits "
                                     "did not finish within 0.05 s"]


def test_a_started_check_runs_while_the_caller_works_and_dies_with_its_block() -> None:
    import os

    box = BRepPrimAPI_MakeBox(30.0, 20.0, 10.0).Shape()
    step = write_step(box)
    with start_edit_check(step) as pending:
        pid = pending._call.pid
        assert os.path.exists(f"/proc/{pid}")  # started, not waited for
        report = pending.report()
    assert report["passed"] and report["split"]["axis"] == "x"
    assert report["seconds_waited"] <= report["seconds"]
    with start_edit_check(step) as unread:
        pid = unread._call.pid
    assert not os.path.exists(f"/proc/{pid}")  # left unread: killed and reaped

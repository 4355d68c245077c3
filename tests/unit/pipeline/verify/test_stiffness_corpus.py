"""A corpus case with its load case: the stiffness ratio is computed and reported (slow).

The scikit-topt knuckle (5000 triangles, three load cases) with a coarse FE mesh
(3 mm tets) to keep the run short.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.params import ReconstructParams
from pipeline.run import JobInputs, run_pipeline

DATA = Path(__file__).resolve().parents[3] / "data"


@pytest.mark.slow
def test_knuckle_stiffness_ratio_reported():
    inputs = JobInputs(model=(DATA / "sktopt_steering_knuckle.stl").read_bytes(),
                       model_filename="sktopt_steering_knuckle.stl",
                       load_case=(DATA / "sktopt_steering_knuckle_load_case.json").read_bytes())
    out = run_pipeline(inputs, ReconstructParams(fea_element_size_mm=3.0))
    report = json.loads(out.artifacts["report.json"])
    st = report["stiffness"]
    assert st["status"] == "ok", st
    assert len(st["proposal"]["per_load_set_J"]) == 3
    for side in ("proposal", "reconstruction"):
        assert st[side]["strain_energy_J"] > 0 and st[side]["volume_mm3"] > 0
    # the faceted reconstruction is the decimated proposal: nearly the same stiffness
    assert st["energy_ratio"] == pytest.approx(1.0, abs=0.1)
    assert st["energy_volume_ratio"] == pytest.approx(
        st["energy_ratio"] * st["reconstruction"]["volume_mm3"] / st["proposal"]["volume_mm3"])
    assert report["mesh_quality"]["groups"]["support_1"]["n_triangles"] > 0
    assert report["mesh_quality"]["min_sicn"] > 0
    assert report["preview"]["valid"] and report["preview"]["within_budget"]
    assert b"data:image/png;base64," in out.artifacts["report.html"]

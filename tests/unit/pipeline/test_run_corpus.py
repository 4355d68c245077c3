"""Two real TO results end to end through run_pipeline (``auto``), asserting the DESIGN §4
gates: analytical refuses them with a reason, polygonal wins with B-spline patches."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.params import ReconstructParams
from pipeline.run import ARTIFACT_NAMES, JobInputs, run_pipeline
from pipeline.tolerances import GATE_MAX_P95_PCT_DIAG, GATE_MAX_VOLUME_DEVIATION_PCT

DATA = Path(__file__).resolve().parents[2] / "data"
CASES = ["sktopt_steering_knuckle", "otopo_motor_mount_3boss"]


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_corpus_case_passes_gates(case):
    data = (DATA / f"{case}.stl").read_bytes()
    stages = []
    out = run_pipeline(JobInputs(model=data, model_filename=f"{case}.stl"), ReconstructParams(),
                       on_progress=lambda s, f: stages.append(s))
    r = out.report
    assert set(out.artifacts) == set(ARTIFACT_NAMES)
    assert r["strategy"] == "polygonal" and r["valid_solid"] is True
    assert r["n_solids"] == 1 and "bspline" in r["faces_by_type"]
    assert set(r["faces_by_type"]) <= {"bspline", "plane", "cylinder"}
    assert 0 < r["n_faces"] <= 300  # measured 46-62 (knuckle), 82-84 (motor mount)
    first, won = r["attempts"][0], r["attempts"][-1]
    assert first["strategy"] == "analytical" and not first["passed"] and first["error"]
    assert won["strategy"] == "polygonal" and won["passed"]
    assert abs(r["volume_deviation_pct"]) <= GATE_MAX_VOLUME_DEVIATION_PCT
    assert r["distance"]["p95_pct_diag"] <= GATE_MAX_P95_PCT_DIAG
    assert all(g["passed"] for g in r["gates"])
    assert r["fea"]["n_tets"] > 1000 and r["fea"]["min_sicn"] > 0
    assert json.loads(out.artifacts["report.json"])["n_faces"] == r["n_faces"]
    print(case, json.dumps({k: r[k] for k in ("n_faces", "volume_deviation_pct", "distance",
                                              "stages")}))

"""A variant job on the distributed stack (``to2cad api`` + ``to2cad worker``, PostgreSQL +
Redis): a first job, then ``POST /v1/jobs/{id}/variants`` with ``thickness_scale=1.25``
re-runs reconstruct → export → verify from the first job's stored analysis."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import corpus_file
from tests.integration.conftest import TIMINGS, TO2CAD, service_env
from tests.integration.flows import poll, submit

pytestmark = pytest.mark.integration
PARAMS = {"strategy": "faceted", "target_faces": 1500, "fea_element_size_mm": 4.0}


def _seconds(job: dict[str, Any]) -> float:
    """The worker's time on the job: the sum of its recorded stages."""
    return float(sum(s["seconds"] or 0.0 for s in job["stages"]))


def test_thickness_variant_reuses_the_analysis(make_stack, tmp_path: Path, postgres_url: str,
                                               redis_url: str) -> None:
    stl = corpus_file("otopo_motor_mount_3boss.stl")
    env = service_env(data_dir=str(tmp_path / "data"), database_url=postgres_url,
                      broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}")
    stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    stack.start_worker()
    with stack.client() as client:
        # coarser than the defaults to keep the test short; both jobs use the same sizes
        parent = poll(client, submit(client, stl, PARAMS)["id"])
        assert parent["status"] == "succeeded", parent
        r = client.post(f"/v1/jobs/{parent['id']}/variants",
                        json={"params": {"thickness_scale": 1.25}})
        assert r.status_code == 202, r.text
        assert r.json()["parent_id"] == parent["id"]
        variant = poll(client, r.json()["id"])
        assert variant["status"] == "succeeded", variant
        reports = [client.get(f"/v1/jobs/{j['id']}/artifacts/report.json").json()
                   for j in (parent, variant)]
        listed = client.get("/v1/jobs", params={"parent_id": parent["id"]}).json()
    assert [j["id"] for j in listed["items"]] == [variant["id"]]
    assert [s["name"] for s in variant["stages"]] == ["reconstruct", "export", "verify"]
    assert variant["params"] == {**parent["params"], "thickness_scale": 1.25}  # inherited
    volume_ratio = reports[1]["volume_mm3"] / reports[0]["volume_mm3"]
    assert reports[1]["thickness_scale"]["scale"] == 1.25 and volume_ratio > 1.1
    assert reports[1]["valid_solid"] and abs(reports[1]["volume_deviation_pct"]) <= 3.0
    first_s, variant_s = _seconds(parent), _seconds(variant)
    reused_s = sum(s["seconds"] or 0.0 for s in parent["stages"]
                   if s["name"] in ("ingest", "prepare", "medial", "decompose"))
    TIMINGS.append(
        f"variant thickness_scale=1.25 of {stl.name} (faceted): first job {first_s:.1f} s "
        f"(of which ingest..decompose {reused_s:.1f} s, reused by the variant), "
        f"variant {variant_s:.1f} s (ratio {variant_s / first_s:.2f}); volume "
        f"{reports[0]['volume_mm3']:.0f} -> {reports[1]['volume_mm3']:.0f} mm3 "
        f"({100 * (volume_ratio - 1):+.1f} %), faces {reports[0]['n_faces']} -> "
        f"{reports[1]['n_faces']}")
    print(TIMINGS[-1])

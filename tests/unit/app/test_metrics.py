"""``GET /metrics``: Prometheus text format from the ledger (real SQLite, no worker)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

from app.main import create_app
from jobs.settings import Settings
from tests.integration.samples import box_stl

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

_LABELS = r'(\{[a-z_]+="[^"]*"(,[a-z_]+="[^"]*")*\})?'
_SAMPLE = re.compile(rf"^[a-z_][a-z0-9_]*{_LABELS} (-?[0-9.e+]+|NaN)$")


def test_metrics_exposition(tmp_path: Path) -> None:
    with TestClient(create_app(Settings(data_dir=tmp_path / "data"))) as client:
        ids = [client.post("/v1/jobs", files={"file": ("b.stl", box_stl())}).json()["id"]
               for _ in range(3)]
        client.delete(f"/v1/jobs/{ids[0]}")
        ledger = client.app.state.runtime.ledger  # type: ignore[attr-defined]
        ledger.start_attempt(ids[1])
        ledger.record_progress(ids[1], "ingest", 0.1)
        ledger.record_progress(ids[1], "prepare", 0.2)  # closes ingest: one timed stage
        r = client.get("/metrics")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain; version=0.0.4")
    lines = r.text.strip().splitlines()
    for line in lines:
        assert line.startswith("# ") or _SAMPLE.match(line), line
    text = r.text
    assert 'to2cad_jobs{state="queued"} 1' in text and 'to2cad_jobs{state="running"} 1' in text
    assert 'to2cad_jobs{state="cancelled"} 1' in text
    assert 'to2cad_stage_duration_seconds_bucket{stage="ingest",le="+Inf"} 1' in text
    assert 'to2cad_stage_duration_seconds_count{stage="ingest"} 1' in text
    assert 'to2cad_queue_depth{queue="to2cad"} 3' in text  # the broker kept all three messages
    assert 'to2cad_webhook_attempts_total{result="failed"} 0' in text
    assert "to2cad_broker_up 1" in text

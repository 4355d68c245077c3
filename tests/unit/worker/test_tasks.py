"""The worker task body against a real ledger, real storage and the real pipeline.

The task function is called in-process (``_reconstruct``); the Celery path
(broker, acks, re-delivery, revoke) is covered by tests/integration.
"""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path

import pytest

from jobs.runtime import Runtime, open_runtime
from jobs.settings import Settings
from jobs.states import JobStatus
from tests.integration.samples import box_stl
from worker.tasks import _reconstruct

EXPECTED = {"model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.bdf", "mesh.vtu",
            "report.json", "report.html", "skeleton.ply", "medial.npz"}


@pytest.fixture
def rt(tmp_path: Path) -> Runtime:
    return open_runtime(Settings(data_dir=tmp_path / "data"))


def _submit(rt: Runtime, model: bytes, params: dict | None = None) -> str:
    job_id = uuid.uuid4().hex
    rt.storage.put_bytes(job_id, "inputs", "model.stl", model)
    rt.ledger.create(params or {}, {"files": {"model": "model.stl"},
                                    "model_filename": "box.stl"}, job_id=job_id)
    return job_id


def test_success_stores_every_artifact_with_its_hash(rt: Runtime) -> None:
    job_id = _submit(rt, box_stl())
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.SUCCEEDED, job
    assert {a.name for a in job.artifacts} == EXPECTED
    for artifact in job.artifacts:
        import hashlib
        data = rt.storage.read_bytes(job_id, "artifacts", artifact.name)
        assert hashlib.sha256(data).hexdigest() == artifact.sha256 and len(data) == artifact.size
    assert rt.storage.read_bytes(job_id, "artifacts", "model.step").startswith(b"ISO-10303-21")
    assert [s.stage for s in job.stages] == ["ingest", "prepare", "medial", "reconstruct",
                                             "export", "verify"]
    assert job.worker and job.attempts == 1 and job.fraction == 1.0


def test_terminal_job_is_not_rerun_and_redelivery_does_not_duplicate(rt: Runtime) -> None:
    job_id = _submit(rt, box_stl())
    _reconstruct(rt, job_id)
    first = rt.ledger.get(job_id)
    _reconstruct(rt, job_id)  # duplicate delivery of a finished job: a no-op
    assert rt.ledger.get(job_id) == first
    # A re-delivery of a job whose worker died (still "running", heartbeat stale)
    # runs it again, overwriting the artifacts by name.
    with rt.ledger.engine.begin() as conn:
        from sqlalchemy import text
        conn.execute(text("UPDATE jobs SET status='running', heartbeat_at=:t WHERE id=:j"),
                     {"j": job_id, "t": "2000-01-01 00:00:00.000000"})
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.SUCCEEDED and job.attempts == 2
    assert sorted(a.name for a in job.artifacts) == sorted(EXPECTED)
    folder = rt.storage.local_path(job_id, "artifacts", "model.step").parent
    assert {p.name for p in folder.iterdir()} == EXPECTED  # no temp files, no copies


def test_invalid_input_fails_with_its_code(rt: Runtime) -> None:
    job_id = _submit(rt, b"solid x\n garbage \nendsolid x\n")
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.FAILED
    assert job.error_code == "malformed_ascii_stl" and job.artifacts == ()


def test_not_yet_supported_option_fails_fast(rt: Runtime) -> None:
    job_id = _submit(rt, box_stl(), {"thickness_scale": 1.25})
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.FAILED
    assert job.error_code == "not_yet_supported"


def test_bug_becomes_internal_error_and_the_task_returns(rt: Runtime) -> None:
    job_id = _submit(rt, box_stl(), {"strategy": 42})  # cannot happen through the API
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.FAILED
    assert job.error_code == "internal_error"


def test_missing_input_is_a_transient_error_for_retry(rt: Runtime) -> None:
    job_id = _submit(rt, box_stl())
    rt.storage.delete_job(job_id)
    with pytest.raises(OSError):
        _reconstruct(rt, job_id)
    assert rt.ledger.get(job_id).status is JobStatus.RUNNING  # type: ignore[union-attr]


def test_deleted_job_is_dropped(rt: Runtime) -> None:
    _reconstruct(rt, "f" * 32)  # no row: nothing to do, no exception


def test_cancel_mid_run_stops_at_the_next_progress_report(rt: Runtime) -> None:
    job_id = _submit(rt, box_stl())
    seen: list[str] = []

    def cancel_when_prepare_starts() -> None:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            job = rt.ledger.get(job_id)
            if job is not None and job.stage and job.stage.startswith("prepare"):
                seen.append(job.stage)
                rt.ledger.cancel(job_id)
                return
            time.sleep(0.002)

    watcher = threading.Thread(target=cancel_when_prepare_starts)
    watcher.start()
    _reconstruct(rt, job_id)
    watcher.join()
    job = rt.ledger.get(job_id)
    assert seen and job is not None and job.status is JobStatus.CANCELLED
    assert job.artifacts == ()

"""The worker task body against a real ledger, real storage and the real pipeline.

The task function is called in-process (``_reconstruct``); the Celery path
(broker, acks, re-delivery, revoke) is covered by tests/integration.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import numpy as np
import pytest

from jobs.jobjson import job_json
from jobs.runtime import Runtime, open_runtime
from jobs.settings import Settings
from jobs.states import JobStatus
from tests.integration.samples import binary_stl, box_stl, box_triangles
from worker.tasks import _memory_ceiling, _reconstruct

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
    assert [s.stage for s in job.stages] == ["ingest", "prepare", "medial", "decompose",
                                             "reconstruct", "export", "verify"]
    assert job.worker and job.attempts == 1 and job.fraction == 1.0


def test_the_pipeline_warnings_reach_the_job_json(rt: Runtime) -> None:
    """report.json's warnings are the job's (and so the job JSON's and the webhook's)."""
    island = box_triangles(0.5, 0.5, 0.5) + 100.0  # far away, far below the island limit
    job_id = _submit(rt, binary_stl(np.concatenate([box_triangles(), island])))
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.SUCCEEDED, job
    report = json.loads(rt.storage.read_bytes(job_id, "artifacts", "report.json"))
    assert any(w.startswith("dropped 1 island(s)") for w in job.warnings), job.warnings
    assert list(job.warnings) == report["warnings"]
    assert job_json(job, "").warnings == report["warnings"]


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


def test_cancel_mid_run_stops_at_the_next_progress_report(
        rt: Runtime, monkeypatch: pytest.MonkeyPatch) -> None:
    # The user's cancel lands in the ledger right after the task recorded "prepare" (a
    # watcher thread polling for that stage missed it when prepare ran within one GIL
    # slice): the task must stop at its next progress report, with no artifacts.
    job_id = _submit(rt, box_stl())
    seen: list[str] = []
    record = rt.ledger.record_progress

    def record_then_cancel(job: str, stage: str, fraction: float, **fence: int
                           ) -> JobStatus | None:
        status = record(job, stage, fraction, **fence)
        seen.append(stage)
        if stage.startswith("prepare") and len([s for s in seen if s.startswith("prepare")]) == 1:
            rt.ledger.cancel(job)
        return status

    monkeypatch.setattr(rt.ledger, "record_progress", record_then_cancel)
    _reconstruct(rt, job_id)
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.CANCELLED
    assert job.artifacts == ()
    first_prepare = next(i for i, s in enumerate(seen) if s.startswith("prepare"))
    assert len(seen) == first_prepare + 2  # one more report, then it stopped
    assert not any(s.startswith(("medial", "reconstruct")) for s in seen)


def _variant(rt: Runtime, parent_id: str, params: dict) -> str:
    """A variant row as the API makes it (app/variants.py)."""
    parent = rt.ledger.get(parent_id)
    assert parent is not None
    job_id = uuid.uuid4().hex
    rt.ledger.create({**parent.params, **params},
                     {**parent.inputs, "source_job": parent.inputs.get("source_job", parent_id)},
                     job_id=job_id, parent_id=parent_id)
    return job_id


def test_variant_reuses_the_stored_analysis(rt: Runtime) -> None:
    parent_id = _submit(rt, box_stl(), {"strategy": "faceted", "target_faces": 400})
    _reconstruct(rt, parent_id)
    assert rt.storage.exists(parent_id, "state", "analysis.npz")
    assert "analysis.npz" not in {a.name for a in rt.ledger.get(parent_id).artifacts}
    variant_id = _variant(rt, parent_id, {"thickness_scale": 1.25})
    _reconstruct(rt, variant_id)
    job = rt.ledger.get(variant_id)
    assert job is not None and job.status is JobStatus.SUCCEEDED, job
    assert [s.stage for s in job.stages] == ["reconstruct", "export", "verify"]
    assert {a.name for a in job.artifacts} == EXPECTED
    import json
    report = json.loads(rt.storage.read_bytes(variant_id, "artifacts", "report.json"))
    assert report["compared_against"] == "thickness_scaled_input"
    assert report["thickness_scale"]["volume_change_vs_input_pct"] > 20
    assert not rt.storage.exists(variant_id, "state", "analysis.npz")


def test_variant_without_parent_state_fails_parent_state_missing(rt: Runtime) -> None:
    parent_id = _submit(rt, box_stl(), {"strategy": "faceted"})
    rt.ledger.start_attempt(parent_id)
    rt.ledger.finish(parent_id, JobStatus.SUCCEEDED)  # "ran before variants existed"
    variant_id = _variant(rt, parent_id, {"thickness_scale": 1.25})
    _reconstruct(rt, variant_id)
    job = rt.ledger.get(variant_id)
    assert job is not None and job.status is JobStatus.FAILED
    assert job.error_code == "parent_state_missing" and parent_id in (job.error_message or "")


def _mapped_mb() -> int:
    return int(Path("/proc/self/statm").read_text().split()[0]) * 4096 // 2**20


# Headroom that leaves the ceiling close (under tasks.CEILING_HEADROOM_MB) but big enough
# for the interpreter's own small allocations: with 1 MB, CI saw Python's allocator fail
# before libpq did, so the MemoryError had no DatabaseError behind it.
NEAR_CEILING_MB = 12


_LIBPQ_UNDER_THE_CEILING = """
import sys
from pathlib import Path

import sqlalchemy as sa

from worker.tasks import _memory_ceiling

mapped_mb = int(Path("/proc/self/statm").read_text().split()[0]) * 4096 // 2**20
engine = sa.create_engine(sys.argv[1])
with engine.connect() as conn:
    conn.execute(sa.text("select 1"))
    try:
        with _memory_ceiling(mapped_mb + int(sys.argv[2])):
            conn.execute(sa.text("select repeat('x', 64000000)")).all()
    except MemoryError as exc:
        print(type(exc.__cause__).__name__, "memory" in str(exc))
    else:
        print("no error")
"""


def test_memory_ceiling_reports_libpq_out_of_memory_as_memory_error(postgres_url: str) -> None:
    # CI saw this: under the ceiling libpq failed first, and psycopg's DatabaseError
    # "out of memory for query result" failed the job as internal_error. It runs in a
    # fresh interpreter: in the suite's own process, freed heap left from earlier tests
    # held the 64 MB result without any new address space (CI: "DID NOT RAISE").
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _LIBPQ_UNDER_THE_CEILING, postgres_url,
                           str(NEAR_CEILING_MB)], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[3])
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["DatabaseError", "True"], done.stdout


def test_memory_ceiling_reports_enomem_as_memory_error_and_passes_other_errors() -> None:
    import mmap

    with pytest.raises(MemoryError) as caught, _memory_ceiling(_mapped_mb() + NEAR_CEILING_MB):
        mmap.mmap(-1, 2**30)
    assert isinstance(caught.value.__cause__, OSError)
    with pytest.raises(ValueError), _memory_ceiling(_mapped_mb() + 64):
        raise ValueError("not memory")
    with pytest.raises(OSError), _memory_ceiling(_mapped_mb() + 64):
        open("/nonexistent/file")


def test_memory_ceiling_reports_any_failure_at_the_ceiling_as_memory_error() -> None:
    # CI saw a SystemError (a C extension's unchecked malloc) fail a job under the ceiling
    # as internal_error. At the ceiling, whatever fails is the ceiling.
    with pytest.raises(MemoryError) as caught, _memory_ceiling(_mapped_mb() + NEAR_CEILING_MB):
        raise SystemError("error return without exception set")
    assert isinstance(caught.value.__cause__, SystemError)
    assert "SystemError" in str(caught.value)
    with pytest.raises(SystemError), _memory_ceiling(_mapped_mb() + 256):
        raise SystemError("not at the ceiling")

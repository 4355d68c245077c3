"""Ledger transitions on SQLite and on PostgreSQL (a fresh database per session)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import inspect, text

from jobs.db import make_engine, migrate
from jobs.ledger import Ledger
from jobs.states import IllegalTransition, JobStatus, is_legal


@pytest.fixture(params=["sqlite", "postgresql"])
def ledger(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Ledger]:
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'ledger.sqlite3'}"
    else:
        url = request.getfixturevalue("postgres_url")
    engine = make_engine(url)
    migrate(engine, lock_dir=tmp_path)
    led = Ledger(engine)
    yield led
    if request.param == "postgresql":
        with engine.begin() as conn:  # the database is shared by the session: leave it empty
            conn.execute(text("DELETE FROM jobs"))
    engine.dispose()


def _new(led: Ledger) -> str:
    return led.create({"strategy": "auto"}, {"files": {"model": "model.stl"}}).id


def test_migrations_create_the_tables_and_are_idempotent(ledger: Ledger, tmp_path: Path) -> None:
    migrate(ledger.engine, lock_dir=tmp_path)  # second run: no-op
    tables = set(inspect(ledger.engine).get_table_names())
    assert {"jobs", "artifacts", "stage_events", "alembic_version"} <= tables


def test_happy_path_with_stage_timings(ledger: Ledger) -> None:
    job_id = _new(ledger)
    job = ledger.get(job_id)
    assert job is not None and job.status is JobStatus.QUEUED and job.started_at is None
    assert job.created_at.tzinfo is not None
    job = ledger.start_attempt(job_id, worker="host:1")
    assert job.status is JobStatus.RUNNING and job.attempts == 1 and job.worker == "host:1"
    for stage, fraction in (("ingest", 0.0), ("ingest", 0.1), ("prepare", 0.2), ("export", 0.8)):
        assert ledger.record_progress(job_id, stage, fraction) is JobStatus.RUNNING
    job = ledger.finish(job_id, JobStatus.SUCCEEDED)
    assert job.status is JobStatus.SUCCEEDED and job.fraction == 1.0
    assert job.finished_at is not None and job.finished_at >= job.started_at >= job.created_at
    assert [s.stage for s in job.stages] == ["ingest", "prepare", "export"]
    assert all(s.seconds is not None and s.seconds >= 0 for s in job.stages)
    assert job.error_code is None


def test_fraction_is_clamped(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    ledger.record_progress(job_id, "ingest", 7.0)
    assert ledger.get(job_id).fraction == 1.0  # type: ignore[union-attr]
    ledger.record_progress(job_id, "ingest", -1)
    assert ledger.get(job_id).fraction == 0.0  # type: ignore[union-attr]


def test_failure_keeps_code_and_message(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    job = ledger.finish(job_id, JobStatus.FAILED, error_code="degenerate_mesh",
                        error_message="All faces are degenerate.")
    assert (job.status, job.error_code, job.error_message) == (
        JobStatus.FAILED, "degenerate_mesh", "All faces are degenerate.")


@pytest.mark.parametrize("terminal", [JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED])
def test_terminal_states_are_final(ledger: Ledger, terminal: JobStatus) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    ledger.finish(job_id, terminal)
    for new in (JobStatus.RUNNING, JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED):
        with pytest.raises(IllegalTransition):
            if new is JobStatus.RUNNING:
                ledger.start_attempt(job_id)
            else:
                ledger.finish(job_id, new)
    assert ledger.get(job_id).status is terminal  # type: ignore[union-attr]


def test_queued_cannot_succeed_directly(ledger: Ledger) -> None:
    job_id = _new(ledger)
    with pytest.raises(IllegalTransition):
        ledger.finish(job_id, JobStatus.SUCCEEDED)
    with pytest.raises(ValueError):
        ledger.finish(job_id, JobStatus.RUNNING)


def test_cancel_stops_progress_recording(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    ledger.record_progress(job_id, "prepare", 0.3)
    job = ledger.cancel(job_id)
    assert job.status is JobStatus.CANCELLED and job.error_code == "cancelled"
    assert ledger.record_progress(job_id, "reconstruct", 0.5) is JobStatus.CANCELLED
    job = ledger.get(job_id)
    assert job is not None and job.stage == "prepare" and job.fraction == pytest.approx(0.3)
    assert ledger.record_progress("0" * 32, "x", 0.1) is None


def test_redelivery_starts_a_new_attempt(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    ledger.record_progress(job_id, "reconstruct", 0.5)
    job = ledger.start_attempt(job_id)  # the worker died; the task came back
    assert job.attempts == 2 and job.stage is None and job.fraction == 0.0 and job.stages == ()
    ledger.record_progress(job_id, "ingest", 0.0)
    assert [s.stage for s in ledger.get(job_id).stages] == ["ingest"]  # type: ignore[union-attr]


def test_warnings_of_the_holding_attempt_are_kept_in_order_once_each(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.add_warning(job_id, "before the start")  # queued: nothing is written
    first = ledger.start_attempt(job_id).attempts
    for text in ("dropped 1 island(s)", "FEA mesh min SICN 0.03", "dropped 1 island(s)"):
        ledger.add_warning(job_id, text, attempt=first)
    assert ledger.get(job_id).warnings == ("dropped 1 island(s)",  # type: ignore[union-attr]
                                           "FEA mesh min SICN 0.03")
    second = ledger.start_attempt(job_id).attempts  # a new attempt starts with none
    assert ledger.get(job_id).warnings == ()  # type: ignore[union-attr]
    ledger.add_warning(job_id, "from the lost attempt", attempt=first)  # fenced off
    ledger.add_warning(job_id, "nul\0byte", attempt=second)
    ledger.finish(job_id, JobStatus.SUCCEEDED, attempt=second)
    ledger.add_warning(job_id, "after the end", attempt=second)
    assert ledger.get(job_id).warnings == ("nul\\0byte",)  # type: ignore[union-attr]


def test_artifacts_are_upserted_by_name(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.put_artifact(job_id, "model.step", size=10, media_type="model/step", sha256="a" * 64)
    ledger.put_artifact(job_id, "model.step", size=12, media_type="model/step", sha256="b" * 64)
    ledger.put_artifact(job_id, "preview.glb", size=5, media_type="model/gltf-binary",
                        sha256="c" * 64)
    job = ledger.get(job_id)
    assert job is not None
    assert [(a.name, a.size, a.sha256[0]) for a in job.artifacts] == [
        ("model.step", 12, "b"), ("preview.glb", 5, "c")]


def test_list_filters_and_paginates(ledger: Ledger) -> None:
    ids = [_new(ledger) for _ in range(5)]
    ledger.start_attempt(ids[0])
    ledger.cancel(ids[1])
    page, total = ledger.list(limit=2, offset=0)
    assert total == 5 and len(page) == 2
    assert page[0].id == ids[-1]  # newest first
    rest, _ = ledger.list(limit=10, offset=2)
    assert {j.id for j in page} | {j.id for j in rest} == set(ids)
    running, n_running = ledger.list(status=JobStatus.RUNNING)
    assert n_running == 1 and running[0].id == ids[0]
    assert ledger.list(status=JobStatus.CANCELLED)[1] == 1


def test_delete_removes_job_artifacts_and_events(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    ledger.record_progress(job_id, "ingest", 0.1)
    ledger.put_artifact(job_id, "report.json", size=2, media_type="application/json",
                        sha256="d" * 64)
    assert ledger.delete(job_id) is True
    assert ledger.get(job_id) is None and ledger.delete(job_id) is False
    with ledger.engine.connect() as conn:
        for table in ("artifacts", "stage_events"):
            count = conn.execute(text(f"SELECT count(*) FROM {table} WHERE job_id = :j"),
                                 {"j": job_id}).scalar()
            assert count == 0


def test_transition_table() -> None:
    assert is_legal(JobStatus.QUEUED, JobStatus.RUNNING)
    assert is_legal(JobStatus.RUNNING, JobStatus.RUNNING)
    assert not is_legal(JobStatus.SUCCEEDED, JobStatus.RUNNING)
    assert not is_legal(JobStatus.QUEUED, JobStatus.SUCCEEDED)
    assert not JobStatus.RUNNING.is_terminal and JobStatus.CANCELLED.is_terminal


def test_sub_steps_are_timed_under_their_stage(ledger: Ledger) -> None:
    job_id = _new(ledger)
    ledger.start_attempt(job_id)
    for label in ("ingest", "prepare", "prepare: repair", "prepare: decimate", "export",
                  "export: gmsh", "done"):
        ledger.record_progress(job_id, label, 0.5)
    job = ledger.finish(job_id, JobStatus.SUCCEEDED)
    assert [s.stage for s in job.stages] == ["ingest", "prepare", "export"]
    assert job.stage == "done"


def test_nul_in_a_text_parameter_is_refused_on_both_backends(ledger: Ledger) -> None:
    """Issue 17 F4: the engine refuses client text with NUL before the driver sees it
    (PostgreSQL would raise DataError); texts the service writes keep it visible."""
    from jobs.db import NulInText

    with pytest.raises(NulInText):
        ledger.list(parent_id="ab\0cd")
    with pytest.raises(NulInText):
        ledger.create({}, {}, callback_url="http://example.com/\0")
    assert ledger.list()[1] == 0
    job_id = _new(ledger)
    ledger.start_attempt(job_id, worker="host:1")
    assert ledger.record_progress(job_id, "prepare: a\0b", 0.5) is JobStatus.RUNNING
    job = ledger.finish(job_id, JobStatus.FAILED, error_code="bad", error_message="x\0y")
    assert job.stage == "prepare: a\\0b" and job.error_message == "x\\0y"


def test_the_active_job_limit_is_exact_under_concurrent_creation(ledger: Ledger) -> None:
    """Twelve threads create jobs of one tenant at once against a limit of 4: exactly
    four rows, every other creator refused (a count before the insert let more in)."""
    import threading

    from jobs.ledger import ActiveLimitReached

    barrier = threading.Barrier(12)
    outcomes: list[str] = []

    def create() -> None:
        barrier.wait()
        try:
            ledger.create({}, {}, tenant="acme", active_limit=4)
            outcomes.append("created")
        except ActiveLimitReached:
            outcomes.append("refused")

    threads = [threading.Thread(target=create) for _ in range(12)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert sorted(outcomes) == ["created"] * 4 + ["refused"] * 8
    assert ledger.count_active("acme") == 4
    ledger.create({}, {}, tenant="other", active_limit=4)  # per tenant
    job = ledger.list(tenant="acme")[0][0]
    ledger.finish(job.id, JobStatus.FAILED, error_code="x")  # a finished job frees a place
    ledger.create({}, {}, tenant="acme", active_limit=4)
    assert ledger.count_active("acme") == 4

"""The watchdog's sweep against a real SQLite ledger and the filesystem broker."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

from sqlalchemy import update

from jobs.models import Job, utcnow
from jobs.queue import make_celery, queue_depth
from jobs.runtime import open_runtime
from jobs.settings import Settings
from jobs.states import JobStatus
from jobs.watchdog import sweep


def _setup(tmp_path: Path, **extra: object):  # type: ignore[no-untyped-def]
    settings = Settings(data_dir=tmp_path / "data", heartbeat_timeout_s=30,
                        heartbeat_interval_s=5, **extra)  # type: ignore[arg-type]
    return open_runtime(settings), make_celery(settings)


def _age(rt, job_id: str, seconds: float, **values: object) -> None:  # type: ignore[no-untyped-def]
    old = utcnow() - timedelta(seconds=seconds)
    with rt.ledger.engine.begin() as conn:
        conn.execute(update(Job).where(Job.id == job_id)
                     .values(updated_at=old, heartbeat_at=old, **values))


def test_stale_running_job_is_requeued_whatever_the_queue_holds_then_failed(
        tmp_path: Path) -> None:
    from jobs.queue import enqueue_reconstruct

    rt, celery = _setup(tmp_path, watchdog_max_requeues=1)
    job = rt.ledger.create({}, {})
    rt.ledger.start_attempt(job.id, worker="dead:1")
    enqueue_reconstruct(celery, "f" * 32)  # another job's message waits (steady load)
    assert sweep(rt, celery).requeued == []  # fresh heartbeat: left alone
    _age(rt, job.id, 60)
    assert sweep(rt, celery).requeued == [job.id]
    requeued = rt.ledger.get(job.id)
    assert requeued is not None and requeued.status is JobStatus.QUEUED
    assert requeued.requeues == 1 and requeued.worker is None
    assert queue_depth(celery, rt.settings.queue_name) == 2
    assert sweep(rt, celery).requeued == []  # just re-queued, its message waits
    rt.ledger.start_attempt(job.id, worker="dead:2")  # taken by a worker that died too
    _age(rt, job.id, 60)
    result = sweep(rt, celery)
    assert result.failed == [job.id]
    failed = rt.ledger.get(job.id)
    assert failed is not None and failed.status is JobStatus.FAILED
    assert failed.error_code == "heartbeat_lost" and failed.requeues == 1


def test_queued_job_without_a_message_is_requeued_while_others_wait(tmp_path: Path) -> None:
    from jobs.queue import enqueue_reconstruct, waiting_task_ids

    rt, celery = _setup(tmp_path)
    waiting = rt.ledger.create({}, {})
    lost = rt.ledger.create({}, {})
    enqueue_reconstruct(celery, waiting.id)  # this one still has its message
    enqueue_reconstruct(celery, "f" * 32)  # and another job's message waits
    _age(rt, waiting.id, 60)
    _age(rt, lost.id, 60)
    assert waiting_task_ids(celery, rt.settings.queue_name) == {waiting.id, "f" * 32}
    assert sweep(rt, celery).requeued == [lost.id]
    assert queue_depth(celery, rt.settings.queue_name) == 3
    _age(rt, lost.id, 60)
    assert sweep(rt, celery).requeued == []  # its new message is waiting


def test_a_late_first_attempt_writes_nothing_after_the_job_was_started_again(
        tmp_path: Path) -> None:
    from datetime import timedelta

    import pytest

    from jobs.states import IllegalTransition

    rt, _ = _setup(tmp_path)
    job = rt.ledger.create({}, {})
    stale_before = utcnow() - timedelta(seconds=rt.settings.stale_after_s)
    first = rt.ledger.start_attempt(job.id, worker="a:1", stale_before=stale_before)
    with pytest.raises(IllegalTransition):  # a duplicate delivery while a:1 beats
        rt.ledger.start_attempt(job.id, worker="b:2", stale_before=stale_before)
    _age(rt, job.id, 60)  # a:1 stuck (no heartbeat): another worker takes the job over
    second = rt.ledger.start_attempt(job.id, worker="b:2", stale_before=utcnow() -
                                     timedelta(seconds=rt.settings.stale_after_s))
    assert (first.attempts, second.attempts) == (1, 2)
    assert rt.ledger.record_progress(job.id, "export", 0.9, attempt=1) is None
    assert not rt.ledger.heartbeat(job.id, worker="a:1", attempt=1)
    with pytest.raises(IllegalTransition):
        rt.ledger.finish(job.id, JobStatus.SUCCEEDED, attempt=1)
    assert rt.ledger.record_progress(job.id, "export", 0.9, attempt=2) is JobStatus.RUNNING
    assert not rt.ledger.put_artifact(job.id, "model.step", size=1, media_type="model/step",
                                      sha256="a" * 64, attempt=1)  # the late one lists nothing
    assert rt.ledger.put_artifact(job.id, "model.step", size=2, media_type="model/step",
                                  sha256="b" * 64, attempt=2)
    assert [a.sha256 for a in rt.ledger.get(job.id).artifacts] == ["b" * 64]  # type: ignore[union-attr]
    rt.ledger.finish(job.id, JobStatus.FAILED, error_code="x", error_message="y", attempt=2)
    done = rt.ledger.get(job.id)
    assert done is not None and done.status is JobStatus.FAILED and done.attempts == 2
    assert done.stage == "export" and done.worker == "b:2"

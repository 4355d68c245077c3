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


def test_stale_running_job_is_requeued_once_then_failed(tmp_path: Path) -> None:
    rt, celery = _setup(tmp_path, watchdog_max_requeues=1)
    job = rt.ledger.create({}, {})
    rt.ledger.start_attempt(job.id, worker="dead:1")
    assert sweep(rt, celery).requeued == []  # fresh heartbeat: left alone
    _age(rt, job.id, 60)
    assert sweep(rt, celery).requeued == [job.id]
    assert queue_depth(celery, rt.settings.queue_name) == 1
    assert sweep(rt, celery).requeued == []  # claimed: not re-enqueued twice
    for path in (rt.settings.broker_dir / "queue").iterdir():
        path.unlink()  # taken by a worker that died too
    _age(rt, job.id, 60)
    result = sweep(rt, celery)
    assert result.failed == [job.id]
    failed = rt.ledger.get(job.id)
    assert failed is not None and failed.status is JobStatus.FAILED
    assert failed.error_code == "heartbeat_lost" and failed.requeues == 1


def test_queued_job_is_requeued_only_when_the_queue_is_empty(tmp_path: Path) -> None:
    rt, celery = _setup(tmp_path)
    waiting = rt.ledger.create({}, {})
    _age(rt, waiting.id, 60)
    from jobs.queue import enqueue_reconstruct

    enqueue_reconstruct(celery, "f" * 32)  # another job's message is still waiting
    assert sweep(rt, celery).requeued == []
    for path in (rt.settings.broker_dir / "queue").iterdir():
        path.unlink()  # the broker lost every message
    assert sweep(rt, celery).requeued == [waiting.id]
    assert queue_depth(celery, rt.settings.queue_name) == 1


def test_nothing_is_decided_while_messages_wait(tmp_path: Path) -> None:
    from jobs.queue import enqueue_reconstruct

    rt, celery = _setup(tmp_path, watchdog_max_requeues=0)
    job = rt.ledger.create({}, {})
    rt.ledger.start_attempt(job.id, worker="dead:1")
    _age(rt, job.id, 60)
    enqueue_reconstruct(celery, "e" * 32)  # workers are away: a message waits
    assert sweep(rt, celery).failed == []
    for path in (rt.settings.broker_dir / "queue").iterdir():
        path.unlink()
    assert sweep(rt, celery).failed == [job.id]

"""The pool supervisor's decisions, against a real ledger and real processes.

The "pool processes" here are plain child processes (one ignores SIGTERM, as a
process stuck in a C extension did); the supervisor's clock is stepped by hand so
no test waits out a grace period. The same path inside a live Celery worker is
covered by tests/integration/test_faults.py (stage timeout, cancel, tetrahedron).
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import update

from jobs.models import Job, utcnow
from jobs.runtime import Runtime, open_runtime
from jobs.settings import Settings
from jobs.states import JobStatus
from worker.supervision import COOPERATIVE_STOP_S, PoolSupervisor

HOST = "testhost"
_CHILD = "import signal, sys, time\n" \
         "if sys.argv[1] == 'ignore': signal.signal(signal.SIGTERM, signal.SIG_IGN)\n" \
         "print('ready', flush=True)\n" \
         "time.sleep(120)\n"


@pytest.fixture
def rt(tmp_path: Path) -> Runtime:
    return open_runtime(Settings(data_dir=tmp_path / "data", stage_timeout_s=30,
                                 stage_timeouts_s={"export": 90}, cancel_grace_s=5))


@pytest.fixture
def children() -> Iterator[list[subprocess.Popen[str]]]:
    started: list[subprocess.Popen[str]] = []
    yield started
    for child in started:
        child.kill()
        child.wait(timeout=10)


def _child(children: list[subprocess.Popen[str]], sigterm: str) -> subprocess.Popen[str]:
    child = subprocess.Popen([sys.executable, "-c", _CHILD, sigterm], stdout=subprocess.PIPE,
                             text=True)
    assert child.stdout is not None and child.stdout.readline().strip() == "ready"
    children.append(child)
    return child


def _gone(child: subprocess.Popen[str], timeout_s: float = 10.0) -> bool:
    try:
        child.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return False
    return True


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _running(rt: Runtime, pid: int, *, stage: str = "prepare", silent_s: float = 0.0) -> str:
    job = rt.ledger.create({}, {})
    rt.ledger.start_attempt(job.id, worker=f"{HOST}:{pid}")
    rt.ledger.record_progress(job.id, stage, 0.1)
    if silent_s:
        with rt.ledger.engine.begin() as conn:
            conn.execute(update(Job).where(Job.id == job.id)
                         .values(updated_at=utcnow() - timedelta(seconds=silent_s)))
    return job.id


def _supervisor(rt: Runtime, active: list[tuple[str, int]], clock: Clock) -> PoolSupervisor:
    return PoolSupervisor(rt.ledger, rt.settings, lambda: list(active), hostname=HOST,
                          clock=clock)


def test_cancelled_job_gets_sigterm_then_sigkill_after_the_grace(rt: Runtime, children) -> None:
    child = _child(children, "ignore")
    job_id = _running(rt, child.pid)
    rt.ledger.cancel(job_id)
    clock = Clock()
    supervisor = _supervisor(rt, [(job_id, child.pid)], clock)
    supervisor.tick()  # the task may still stop itself at its next progress report
    clock.now += COOPERATIVE_STOP_S
    supervisor.tick()  # SIGTERM: ignored
    assert not _gone(child, 0.5)
    clock.now += 4.0
    supervisor.tick()
    assert not _gone(child, 0.3)  # still within the grace
    clock.now += 1.5
    supervisor.tick()  # SIGKILL
    assert _gone(child) and child.returncode == -9
    assert rt.ledger.get(job_id).status is JobStatus.CANCELLED  # type: ignore[union-attr]


def test_silent_stage_fails_stage_timeout_and_its_process_is_stopped(rt: Runtime,
                                                                       children) -> None:
    child = _child(children, "default")
    job_id = _running(rt, child.pid, stage="reconstruct: analytical build sheet",
                      silent_s=31)
    _supervisor(rt, [(job_id, child.pid)], Clock()).tick()
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.FAILED
    assert job.error_code == "stage_timeout"
    assert "reconstruct stage" in (job.error_message or "")
    assert "analytical build sheet" in (job.error_message or "")
    assert _gone(child) and child.returncode == -15  # SIGTERM was enough here


def test_live_stage_within_its_budget_is_left_alone(rt: Runtime, children) -> None:
    child = _child(children, "default")
    quick = _running(rt, child.pid, stage="prepare", silent_s=5)
    slow_export = _running(rt, child.pid, stage="export: gmsh 3D", silent_s=60)  # budget 90
    clock = Clock()
    supervisor = _supervisor(rt, [(quick, child.pid), (slow_export, child.pid)], clock)
    for _ in range(3):
        supervisor.tick()
        clock.now += 10.0
    assert not _gone(child, 0.3)
    assert {rt.ledger.status(quick), rt.ledger.status(slow_export)} == {JobStatus.RUNNING}


def test_job_taken_over_by_another_worker_is_stopped_after_the_grace(rt: Runtime,
                                                                      children) -> None:
    child = _child(children, "default")
    job_id = _running(rt, child.pid)
    rt.ledger.start_attempt(job_id, worker="otherhost:99")  # re-queued, started elsewhere
    clock = Clock()
    supervisor = _supervisor(rt, [(job_id, child.pid)], clock)
    supervisor.tick()
    clock.now += 3.0
    supervisor.tick()
    assert not _gone(child, 0.3)  # could be a task just starting: it gets the grace
    clock.now += 2.5
    supervisor.tick()
    assert _gone(child) and child.returncode == -15
    job = rt.ledger.get(job_id)
    assert job is not None and job.status is JobStatus.RUNNING and job.worker == "otherhost:99"


def test_a_process_that_moved_on_is_not_signalled(rt: Runtime, children) -> None:
    child = _child(children, "default")
    old = _running(rt, child.pid)
    rt.ledger.cancel(old)
    active = [(old, child.pid)]
    clock = Clock()
    supervisor = PoolSupervisor(rt.ledger, rt.settings, lambda: list(active), hostname=HOST,
                                clock=clock)
    active.clear()  # the task stopped at its next progress report before the first look
    new = _running(rt, child.pid)
    active.append((new, child.pid))
    for _ in range(3):
        supervisor.tick()
        clock.now += 10.0
    assert not _gone(child, 0.3)
    assert rt.ledger.status(new) is JobStatus.RUNNING

"""Job states and the legal transitions between them."""

from __future__ import annotations

from enum import StrEnum


class JobStatus(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def is_terminal(self) -> bool:
        return self in TERMINAL_STATES


TERMINAL_STATES = frozenset({JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED})

#: new state -> the states it may be entered from. ``running -> running`` is legal:
#: a task re-delivered after its worker died starts the job over; ``running -> queued``
#: is the watchdog re-queuing a job whose worker stopped beating (jobs.watchdog).
ALLOWED_PREDECESSORS: dict[JobStatus, frozenset[JobStatus]] = {
    JobStatus.QUEUED: frozenset({JobStatus.RUNNING}),
    JobStatus.RUNNING: frozenset({JobStatus.QUEUED, JobStatus.RUNNING}),
    JobStatus.SUCCEEDED: frozenset({JobStatus.RUNNING}),
    JobStatus.FAILED: frozenset({JobStatus.QUEUED, JobStatus.RUNNING}),
    JobStatus.CANCELLED: frozenset({JobStatus.QUEUED, JobStatus.RUNNING}),
}


class IllegalTransition(Exception):
    """A state change the lifecycle does not allow (e.g. succeeded -> running)."""

    def __init__(self, job_id: str, current: str | None, new: JobStatus) -> None:
        super().__init__(f"job {job_id}: illegal transition {current} -> {new}")
        self.job_id = job_id
        self.current = current
        self.new = new


def is_legal(current: JobStatus, new: JobStatus) -> bool:
    return current in ALLOWED_PREDECESSORS[new]

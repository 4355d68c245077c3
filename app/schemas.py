"""Response models of API v1 (the job JSON of the contract in docs/architecture.md)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import Request
from pydantic import BaseModel

from jobs.ledger import JobView


class Progress(BaseModel):
    stage: str | None
    step: str | None = None
    fraction: float


class ErrorInfo(BaseModel):
    code: str
    message: str


class ArtifactOut(BaseModel):
    name: str
    size: int
    media_type: str
    sha256: str
    url: str


class StageOut(BaseModel):
    name: str
    started_at: datetime
    finished_at: datetime | None
    seconds: float | None


class JobOut(BaseModel):
    id: str
    status: str
    progress: Progress
    error: ErrorInfo | None
    artifacts: list[ArtifactOut]
    params: dict[str, Any]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    stages: list[StageOut]
    attempts: int
    worker: str | None
    url: str


class JobList(BaseModel):
    items: list[JobOut]
    total: int
    limit: int
    offset: int
    next_offset: int | None


def _progress(job: JobView) -> Progress:
    stage, step = job.stage, None
    if stage is not None and ":" in stage:
        stage, step = (part.strip() for part in stage.split(":", 1))
    return Progress(stage=stage, step=step, fraction=round(job.fraction, 4))


def job_out(request: Request, job: JobView) -> JobOut:
    error = (ErrorInfo(code=job.error_code, message=job.error_message or job.error_code)
             if job.error_code and job.status.value in ("failed", "cancelled") else None)
    return JobOut(
        id=job.id, status=job.status.value,
        progress=_progress(job),
        error=error,
        artifacts=[
            ArtifactOut(name=a.name, size=a.size, media_type=a.media_type, sha256=a.sha256,
                        url=str(request.url_for("get_artifact", job_id=job.id, name=a.name)))
            for a in job.artifacts
        ],
        params=job.params, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at,
        stages=[StageOut(name=s.stage, started_at=s.started_at, finished_at=s.finished_at,
                         seconds=s.seconds) for s in job.stages],
        attempts=job.attempts, worker=job.worker,
        url=str(request.url_for("get_job", job_id=job.id)),
    )

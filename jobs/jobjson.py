"""The job JSON of API v1 (docs/architecture.md), shared by the API and webhook deliveries.

The API renders URLs against the request's base URL; a webhook sent by the
worker renders them against ``TO2CAD_PUBLIC_URL`` (relative paths if unset).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any
from urllib.parse import quote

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


class DeliveryOut(BaseModel):
    attempt: int
    at: datetime
    status_code: int | None
    error: str | None
    seconds: float | None


class WebhookOut(BaseModel):
    """Deliveries of the job's terminal state to its ``callback_url``."""

    url: str
    #: pending (not yet delivered, retries left), delivered, or failed (every attempt failed)
    state: str
    deliveries: list[DeliveryOut]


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
    tenant: str | None = None
    webhook: WebhookOut | None = None
    #: the job a variant was made from (``POST /v1/jobs/{id}/variants``); null otherwise
    parent_id: str | None = None
    #: the uploaded model's file name (sanitised), e.g. ``bracket.stl``
    input_filename: str | None = None


def _progress(job: JobView) -> Progress:
    stage, step = job.stage, None
    if stage is not None and ":" in stage:
        stage, step = (part.strip() for part in stage.split(":", 1))
    return Progress(stage=stage, step=step, fraction=round(job.fraction, 4))


def webhook_state(job: JobView, max_attempts: int) -> str:
    if any(d.ok for d in job.deliveries):
        return "delivered"
    return "failed" if len(job.deliveries) >= max_attempts else "pending"


def job_json(job: JobView, base_url: str, *, webhook_max_attempts: int = 6) -> JobOut:
    """The job JSON; ``base_url`` ends with ``/`` (``""``: URLs are absolute paths)."""
    root = base_url.rstrip("/")
    job_url = f"{root}/v1/jobs/{job.id}"
    error = (ErrorInfo(code=job.error_code, message=job.error_message or job.error_code)
             if job.error_code and job.status.value in ("failed", "cancelled") else None)
    webhook = None
    if job.callback_url:
        webhook = WebhookOut(
            url=job.callback_url, state=webhook_state(job, webhook_max_attempts),
            deliveries=[DeliveryOut(attempt=d.attempt, at=d.at, status_code=d.status_code,
                                    error=d.error, seconds=d.seconds) for d in job.deliveries])
    return JobOut(
        id=job.id, status=job.status.value,
        progress=_progress(job),
        error=error,
        artifacts=[
            ArtifactOut(name=a.name, size=a.size, media_type=a.media_type, sha256=a.sha256,
                        url=f"{job_url}/artifacts/{quote(a.name)}")
            for a in job.artifacts
        ],
        params=job.params, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at,
        stages=[StageOut(name=s.stage, started_at=s.started_at, finished_at=s.finished_at,
                         seconds=s.seconds) for s in job.stages],
        attempts=job.attempts, worker=job.worker, url=job_url, tenant=job.tenant,
        webhook=webhook, parent_id=job.parent_id,
        input_filename=job.inputs.get("model_filename"),
    )

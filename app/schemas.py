"""Response models of API v1 (the job JSON of the contract in docs/architecture.md).

The models live in :mod:`jobs.jobjson` because webhook deliveries (sent by the
worker) carry the same JSON.
"""

from __future__ import annotations

from fastapi import Request
from pydantic import BaseModel

from jobs.jobjson import ArtifactOut, ErrorInfo, JobOut, Progress, StageOut, job_json
from jobs.ledger import JobView

__all__ = ["ArtifactOut", "ErrorInfo", "JobList", "JobOut", "Progress", "StageOut", "job_out"]


class JobList(BaseModel):
    items: list[JobOut]
    total: int
    limit: int
    offset: int
    next_offset: int | None


def job_out(request: Request, job: JobView) -> JobOut:
    settings = request.app.state.runtime.settings
    return job_json(job, str(request.base_url),
                    webhook_max_attempts=settings.webhook_max_attempts)

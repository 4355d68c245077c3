"""The job JSON of API v1 (docs/architecture.md), shared by the API and webhook deliveries.

The API renders URLs against the request's base URL; a webhook sent by the
worker renders them against ``TO2CAD_PUBLIC_URL`` (relative paths if unset).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any
from urllib.parse import quote

from pydantic import BaseModel, Field

from jobs.ledger import JobView


def _d(text: str, default: Any = ...) -> Any:
    """A field with a description (the OpenAPI document shows it)."""
    return Field(default, description=text)


class Progress(BaseModel):
    stage: str | None = _d("current stage (ingest, prepare, medial, decompose, reconstruct, "
                           "export, verify, done); null while queued")
    step: str | None = _d("sub-step of the stage, e.g. 'gmsh 3D'", None)
    fraction: float = _d("0 to 1 over the whole job")


class ErrorInfo(BaseModel):
    code: str = _d("stable code of the failure (docs/architecture.md lists them)")
    message: str = _d("what went wrong, for people")


class ArtifactOut(BaseModel):
    name: str = _d("file name, e.g. model.step, preview.glb, mesh.msh, report.json")
    size: int = _d("bytes")
    media_type: str = _d("e.g. model/step, model/gltf-binary")
    sha256: str = _d("hex SHA-256 of the content (also the X-Content-SHA256 header)")
    url: str = _d("download URL")


class StageOut(BaseModel):
    name: str = _d("pipeline stage")
    started_at: datetime = _d("UTC")
    finished_at: datetime | None = _d("UTC; null while it runs")
    seconds: float | None = _d("wall time of the stage; null while it runs")


class DeliveryOut(BaseModel):
    attempt: int = _d("1 for the first try")
    at: datetime = _d("UTC")
    status_code: int | None = _d("the receiver's HTTP status; null if none came")
    error: str | None = _d("why the attempt failed; null if it succeeded")
    seconds: float | None = _d("duration of the attempt")


class WebhookOut(BaseModel):
    """Deliveries of the job's terminal state to its ``callback_url``."""

    url: str = _d("the callback_url")
    state: str = _d("pending (not yet delivered, retries left), delivered, or failed "
                    "(every attempt failed)")
    deliveries: list[DeliveryOut] = _d("every attempt, oldest first")


class JobOut(BaseModel):
    id: str = _d("32 hex characters")
    status: str = _d("queued, running, succeeded, failed or cancelled")
    progress: Progress = _d("where the job is")
    error: ErrorInfo | None = _d("why it failed or was cancelled; null otherwise")
    artifacts: list[ArtifactOut] = _d("the outputs, all or none (listed once every file "
                                      "is stored)")
    params: dict[str, Any] = _d("the job's JobParams, defaults filled in")
    created_at: datetime = _d("UTC")
    started_at: datetime | None = _d("UTC, when the current attempt started")
    finished_at: datetime | None = _d("UTC, when it became terminal")
    stages: list[StageOut] = _d("stage timings in order")
    attempts: int = _d("attempts so far (more than 1 after a worker was lost or a "
                       "transient error)")
    worker: str | None = _d("host:pid of the worker of the last attempt")
    url: str = _d("this job's URL")
    tenant: str | None = _d("the API key's tenant; null without keys", None)
    webhook: WebhookOut | None = _d("the callback and its deliveries; null without one", None)
    parent_id: str | None = _d("the job a variant was made from (POST "
                               "/v1/jobs/{id}/variants); null otherwise", None)
    input_filename: str | None = _d("the uploaded model's file name (sanitised), e.g. "
                                    "bracket.stl", None)
    input_files: dict[str, str] = _d(
        "every uploaded file by role (model, design_space, non_design, load_case): its "
        "sanitised name; a variant's are its parent's", {})
    warnings: list[str] = _d(
        "what the pipeline warned about so far in this attempt (the same sentences as "
        "report.json's warnings: e.g. a poor FEA mesh, dropped islands); [] when none", [])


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
        input_files=_input_files(job.inputs),
        warnings=list(job.warnings),
    )


def _input_files(inputs: dict[str, Any]) -> dict[str, str]:
    """Role -> uploaded file name (jobs from before names were kept: the stored names)."""
    names = inputs.get("filenames")
    if isinstance(names, dict):
        return {str(k): str(v) for k, v in names.items()}
    return {str(k): str(v) for k, v in inputs.get("files", {}).items()}

"""Turning a validated upload into a queued job, all or nothing.

Order: validate every part (nothing is stored yet) -> move the files into the
job's storage folder -> insert the job row -> enqueue. A failure at any step
undoes the earlier ones, so a refused or failed request leaves no job row and
no files behind.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from celery import Celery

from app.errors import ApiError, from_invalid_input
from app.upload import Part, safe_filename
from jobs.ledger import JobView, new_job_id
from jobs.params import InvalidParams, JobParams, parse_params
from jobs.queue import enqueue_reconstruct
from jobs.runtime import Runtime
from pipeline.errors import InvalidInput
from pipeline.stl import read_stl

log = logging.getLogger(__name__)

MESH_PARTS = ("file", "design_space", "non_design")
TEXT_PARTS = ("params", "load_case")
#: upload part -> role in the job's inputs (and pipeline.run.JobInputs field)
ROLE_OF_PART = {"file": "model", "design_space": "design_space", "non_design": "non_design",
                "load_case": "load_case"}
STORED_NAME = {"model": "model.stl", "design_space": "design_space.stl",
               "non_design": "non_design.stl", "load_case": "load_case.json"}


def validate_parts(parts: dict[str, Part], max_triangles: int) -> JobParams:
    """Check every part; raise ApiError with the contract's status and code."""
    if "file" not in parts:
        raise ApiError(422, "missing_file", "The request has no 'file' part with the STL.")
    try:
        params = parse_params(parts["params"].read_text() if "params" in parts else None)
    except InvalidParams as exc:
        raise ApiError(422, "invalid_params", exc.message, exc.details) from exc
    for name in MESH_PARTS:
        if name in parts:
            check_stl(parts[name].path, max_triangles, part=None if name == "file" else name)
    if "load_case" in parts:
        check_load_case(parts["load_case"])
    return params


def check_stl(path: Path, max_triangles: int, *, part: str | None) -> None:
    """Sniff and parse the STL at ``path`` with the pipeline's numpy-only reader."""
    try:
        read_stl(path.read_bytes(), max_triangles=max_triangles)
    except InvalidInput as exc:
        raise from_invalid_input(exc, part=part) from exc


def check_load_case(part: Part) -> None:
    try:
        data = json.loads(part.read_text())
    except json.JSONDecodeError as exc:
        raise ApiError(422, "invalid_load_case", f"load_case is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ApiError(422, "invalid_load_case", "load_case must be a JSON object.")


def create_job(runtime: Runtime, celery: Celery, parts: dict[str, Part], params: JobParams
               ) -> JobView:
    """Store the parts, insert the job row, enqueue the task (undoing all on failure)."""
    job_id = new_job_id()
    files: dict[str, str] = {}
    inputs: dict[str, Any] = {
        "files": files, "model_filename": safe_filename(parts["file"].filename, "model.stl"),
    }
    created = False
    try:
        for part_name, role in ROLE_OF_PART.items():
            if part_name in parts:
                stored = runtime.storage.put_file(job_id, "inputs", STORED_NAME[role],
                                                  parts[part_name].path, move=True)
                files[role] = stored.name
        job = runtime.ledger.create(params.model_dump(mode="json"), inputs, job_id=job_id)
        created = True
        try:
            enqueue_reconstruct(celery, job_id)
        except Exception as exc:
            log.error("enqueue failed", exc_info=exc, extra={"job_id": job_id})
            raise ApiError(503, "broker_unavailable",
                           "The job queue is unavailable; try again later.") from exc
        runtime.ledger.set_task_id(job_id, job_id)
        return job
    except BaseException:
        if created:
            runtime.ledger.delete(job_id)
        runtime.storage.delete_job(job_id)
        raise

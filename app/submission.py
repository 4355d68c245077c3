"""Turning a validated upload into a queued job, all or nothing.

Order: validate every part (nothing is stored yet) -> move the files into the
job's storage folder -> insert the job row -> enqueue. A failure at any step
undoes the earlier ones, so a refused or failed request leaves no job row and
no files behind.
"""

from __future__ import annotations

import hashlib
import logging
import re
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

from celery import Celery

from app.errors import ApiError, from_invalid_input
from app.upload import Part, safe_filename
from jobs.keys import KeyView
from jobs.ledger import ActiveLimitReached, JobView, new_job_id
from jobs.limits import ANONYMOUS_SCOPE, IdempotencyConflict, IdempotencyStore
from jobs.params import InvalidParams, JobParams, parse_params
from jobs.queue import enqueue_reconstruct
from jobs.runtime import Runtime
from jobs.safejson import UnsafeJson, loads
from jobs.settings import Settings
from jobs.webhooks import InvalidCallback, check_callback_url
from pipeline.errors import InvalidInput
from pipeline.ingest.formats import TRIMESH_FORMATS, extension, read_trimesh_format
from pipeline.ingest.screen import SoupScreen, screen_triangles
from pipeline.ingest.stl_stream import check_stl_stream
from pipeline.params import UNIT_TO_MM, Units

log = logging.getLogger(__name__)

#: bytes of a load case (JSON; its node sets are lists of coordinates or ids)
MAX_LOAD_CASE_BYTES = 16 << 20
#: OBJ/PLY/OFF/3MF models are parsed whole by trimesh at the door (STL streams)
MAX_OTHER_FORMAT_BYTES = 64 << 20
MESH_PARTS = ("file", "design_space", "non_design")
TEXT_PARTS = ("params", "callback_url")
#: what an Idempotency-Key may look like (printable ASCII, no spaces)
_IDEMPOTENCY_KEY = re.compile(r"^[\x21-\x7e]{1,255}$")
#: how long a replay waits for the job a concurrent request with the same key is creating
REPLAY_WAIT_S = 10.0
#: upload part -> role in the job's inputs (and pipeline.run.JobInputs field)
ROLE_OF_PART = {"file": "model", "design_space": "design_space", "non_design": "non_design",
                "load_case": "load_case"}
STORED_NAME = {"model": "model.stl", "design_space": "design_space.stl",
               "non_design": "non_design.stl", "load_case": "load_case.json"}


class ValidationSlots:
    """At most ``slots`` uploads validated at once in this process (0: no cap); a request
    waits up to ``wait_s`` for a slot, then gets 429 ``too_many_validations``."""

    def __init__(self, slots: int, wait_s: float) -> None:
        self.slots, self.wait_s = slots, wait_s
        self.semaphore = threading.BoundedSemaphore(max(slots, 1))

    @contextmanager
    def slot(self) -> Iterator[None]:
        if self.slots == 0:
            yield
            return
        if not self.semaphore.acquire(timeout=self.wait_s):
            raise ApiError(429, "too_many_validations", f"{self.slots} uploads are being "
                           "validated; retry shortly.", headers={"Retry-After": "2"})
        try:
            yield
        finally:
            self.semaphore.release()


def validate_parts(parts: dict[str, Part], max_triangles: int,
                   slots: ValidationSlots | None = None) -> JobParams:
    """Check every part; raise ApiError with the contract's status and code."""
    if "file" not in parts:
        raise ApiError(422, "missing_file", "The request has no 'file' part with the STL.")
    try:
        params = parse_params(parts["params"].read_text() if "params" in parts else None)
    except InvalidParams as exc:
        raise ApiError(422, "invalid_params", exc.message, exc.details) from exc
    scale = UNIT_TO_MM[Units(params.units.value)]
    with slots.slot() if slots is not None else nullcontext():
        for name in MESH_PARTS:
            if name not in parts:
                continue
            if name == "file" and extension(parts[name].filename) in TRIMESH_FORMATS:
                check_other_format(parts[name], max_triangles, scale_to_mm=scale)
            else:
                check_stl(parts[name].path, max_triangles, part=None if name == "file" else name,
                          scale_to_mm=scale)
        if "load_case" in parts:
            check_load_case(parts["load_case"])
    return params


def check_stl(path: Path, max_triangles: int, *, part: str | None,
              scale_to_mm: float = 1.0) -> int:
    """Validate the STL at ``path`` in bounded memory (chunked reads, no copy of the
    file or of its triangles) and refuse what encloses no volume (the CLI's screen,
    streamed); returns its triangle count."""
    screen = SoupScreen(scale_to_mm=scale_to_mm)
    try:
        with open(path, "rb") as handle:
            n = check_stl_stream(handle, max_triangles=max_triangles, on_triangles=screen.add)
        screen.finish()
    except InvalidInput as exc:
        raise from_invalid_input(exc, part=part) from exc
    return n


def check_other_format(part: Part, max_triangles: int, *, scale_to_mm: float = 1.0) -> int:
    """Validate an OBJ/PLY/OFF/3MF model (read whole with trimesh, so at most
    ``MAX_OTHER_FORMAT_BYTES``); returns its triangle count."""
    ext = extension(part.filename)
    size = part.path.stat().st_size
    if size > MAX_OTHER_FORMAT_BYTES:
        raise ApiError(413, "upload_too_large", f"{ext.upper()} models are read whole: at most "
                       f"{MAX_OTHER_FORMAT_BYTES >> 20} MiB (this one has {size >> 20} MiB); "
                       "send binary STL for larger ones.")
    try:
        triangles = read_trimesh_format(part.path.read_bytes(), ext,
                                        max_triangles=max_triangles)
        screen_triangles(triangles, scale_to_mm=scale_to_mm)
    except InvalidInput as exc:
        raise from_invalid_input(exc) from exc
    return len(triangles)


def check_load_case(part: Part) -> None:
    try:
        data = loads(part.path.read_bytes(), max_bytes=MAX_LOAD_CASE_BYTES)
    except UnsafeJson as exc:
        raise ApiError(422, "invalid_load_case", f"load_case is refused: {exc}.") from exc
    if not isinstance(data, dict):
        raise ApiError(422, "invalid_load_case", "load_case must be a JSON object.")


def check_idempotency_key(value: str | None) -> str | None:
    if value is None:
        return None
    if not _IDEMPOTENCY_KEY.fullmatch(value):
        raise ApiError(422, "invalid_request",
                       "Idempotency-Key must be 1 to 255 printable ASCII characters.")
    return value


def callback_for(settings: Settings, parts: dict[str, Part], key: KeyView | None) -> str | None:
    """The job's webhook target: the ``callback_url`` part, else the key's default."""
    url = parts["callback_url"].read_text().strip() if "callback_url" in parts else ""
    return checked_callback(settings, url or (key.callback_url if key is not None else None),
                            key)


def checked_callback(settings: Settings, url: str | None, key: KeyView | None = None
                     ) -> str | None:
    """``url`` (None or empty: no webhook) checked against the service's webhook settings;
    a key with a webhook secret of its own may have webhooks without the service's."""
    if not url:
        return None
    if settings.webhook_secret is None and (key is None or key.webhook_secret is None):
        raise ApiError(422, "webhooks_not_configured", "This service sends no webhooks "
                       "(TO2CAD_WEBHOOK_SECRET is not set, and the API key has no webhook "
                       "secret of its own); omit callback_url.")
    try:
        return check_callback_url(url, allow_private=settings.webhook_allow_private)
    except InvalidCallback as exc:
        raise ApiError(422, "invalid_callback_url", str(exc)) from exc


def fingerprint(parts: dict[str, Part]) -> str:
    """SHA-256 over the parts' names, file names and contents: equal for equal bodies,
    whatever the multipart boundary or part order. The file name counts: the job shows
    it, and a load case with several cases picks its case by the model's file name."""
    digest = hashlib.sha256()
    for name in sorted(parts):
        filename = parts[name].filename
        shown = "-" if filename is None else f"={filename}"  # no file name != an empty one
        digest.update(f"{name}\0{shown}\0{parts[name].size}\0".encode("utf-8", "replace"))
        with open(parts[name].path, "rb") as handle:
            while chunk := handle.read(1 << 20):
                digest.update(chunk)
    return digest.hexdigest()


def submit(runtime: Runtime, celery: Celery, idempotency: IdempotencyStore,
           parts: dict[str, Part], params: JobParams, *, tenant: str | None,
           callback_url: str | None, idempotency_key: str | None,
           key_id: str | None = None) -> tuple[JobView, bool]:
    """Create the job, or find the one this Idempotency-Key made; (job, created)."""
    return create_once(
        runtime, idempotency, tenant, idempotency_key,
        fingerprint(parts) if idempotency_key is not None else "",
        lambda job_id: create_job(runtime, celery, parts, params, tenant=tenant,
                                  callback_url=callback_url, job_id=job_id, key_id=key_id))


def create_once(runtime: Runtime, idempotency: IdempotencyStore, tenant: str | None,
                idempotency_key: str | None, request_fingerprint: str,
                create: Callable[[str | None], JobView]) -> tuple[JobView, bool]:
    """``create(job_id)`` under the tenant's active-job limit, at most once per
    Idempotency-Key (a repeat returns the first job); (job, created)."""
    if idempotency_key is None:
        check_active_limit(runtime, tenant)
        return create(None), True
    scope = tenant or ANONYMOUS_SCOPE
    try:
        job_id, fresh = idempotency.reserve(scope, idempotency_key, request_fingerprint,
                                            new_job_id())
    except IdempotencyConflict as exc:
        raise ApiError(409, "idempotency_key_reused", "This Idempotency-Key was used with a "
                       f"different request (job {exc.job_id}).") from exc
    if not fresh:
        return replayed_job(runtime, job_id), False
    try:
        check_active_limit(runtime, tenant)
        return create(job_id), True
    except BaseException:
        idempotency.release(scope, idempotency_key, job_id)
        raise


def replayed_job(runtime: Runtime, job_id: str) -> JobView:
    """The job a first request with the same Idempotency-Key created (waits for it)."""
    deadline = time.monotonic() + REPLAY_WAIT_S
    while (job := runtime.ledger.get(job_id)) is None:
        if time.monotonic() > deadline:  # the first request failed after reserving the key
            raise ApiError(409, "idempotency_key_in_use", "A request with this "
                           "Idempotency-Key is still being processed; retry.",
                           headers={"Retry-After": "1"})
        time.sleep(0.1)
    return job


def check_active_limit(runtime: Runtime, tenant: str | None) -> None:
    """The early refusal (before any file is stored); the exact one is the insert's
    (:func:`insert_job`)."""
    limit = runtime.settings.max_active_jobs_per_tenant
    if limit and runtime.ledger.count_active(tenant) >= limit:
        raise too_many_active(limit)


def too_many_active(limit: int) -> ApiError:
    return ApiError(429, "too_many_active_jobs", f"At most {limit} queued or running jobs "
                    "per tenant; retry when one has finished.", headers={"Retry-After": "10"})


def insert_job(runtime: Runtime, params: dict[str, Any], inputs: dict[str, Any], *,
               job_id: str, tenant: str | None, callback_url: str | None,
               parent_id: str | None = None, key_id: str | None = None) -> JobView:
    """The ledger row, within the tenant's active-job limit (exact under concurrency)."""
    try:
        return runtime.ledger.create(params, inputs, job_id=job_id, tenant=tenant,
                                     callback_url=callback_url, parent_id=parent_id,
                                     key_id=key_id,
                                     active_limit=runtime.settings.max_active_jobs_per_tenant)
    except ActiveLimitReached as exc:
        raise too_many_active(exc.limit) from exc


def create_job(runtime: Runtime, celery: Celery, parts: dict[str, Part], params: JobParams, *,
               tenant: str | None = None, callback_url: str | None = None,
               job_id: str | None = None, key_id: str | None = None) -> JobView:
    """Store the parts, insert the job row, enqueue the task (undoing all on failure)."""
    job_id = job_id or new_job_id()
    files: dict[str, str] = {}
    inputs: dict[str, Any] = {
        "files": files, "model_filename": safe_filename(parts["file"].filename, "model.stl"),
        # role -> the uploaded file's (sanitised) name, for people (the page's params line)
        "filenames": {role: safe_filename(parts[part].filename, STORED_NAME[role])
                      for part, role in ROLE_OF_PART.items() if part in parts},
    }
    created = False
    try:
        for part_name, role in ROLE_OF_PART.items():
            if part_name in parts:
                stored = runtime.storage.put_file(job_id, "inputs", STORED_NAME[role],
                                                  parts[part_name].path, move=True)
                files[role] = stored.name
        job = insert_job(runtime, params.model_dump(mode="json"), inputs, job_id=job_id,
                         tenant=tenant, callback_url=callback_url, key_id=key_id)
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

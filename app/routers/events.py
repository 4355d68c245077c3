"""``GET /v1/jobs/{id}/events``: Server-Sent Events of a job's progress.

The stream polls the ledger (the only shared state between API and worker
processes) and sends an ``event: progress`` with the job JSON whenever status,
stage or fraction change, a comment line as keep-alive, and a final
``event: end`` once the job is terminal.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from app.auth import PrincipalDep
from app.deps import RuntimeDep, load_job
from app.schemas import job_out
from jobs.runtime import Runtime

router = APIRouter(prefix="/v1/jobs/{job_id}", tags=["events"])
KEEPALIVE_S = 15.0


@router.get("/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
def job_events(job_id: str, request: Request, runtime: RuntimeDep, caller: PrincipalDep
               ) -> StreamingResponse:
    load_job(runtime, job_id, caller.tenant)  # 404 before the stream starts
    return StreamingResponse(
        _stream(request, runtime, job_id), media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _stream(request: Request, runtime: Runtime, job_id: str) -> AsyncIterator[str]:
    last_key: tuple[object, ...] | None = None
    last_sent = time.monotonic()
    poll_s = runtime.settings.sse_poll_interval_s
    yield f"retry: {int(poll_s * 2000)}\n\n"
    while not await request.is_disconnected():
        job = await run_in_threadpool(runtime.ledger.get, job_id)
        if job is None:
            yield _event("end", {"id": job_id, "status": "deleted"})
            return
        key = (job.status, job.stage, round(job.fraction, 3), len(job.artifacts))
        if key != last_key:
            last_key, last_sent = key, time.monotonic()
            yield _event("progress", job_out(request, job).model_dump(mode="json"))
        if job.status.is_terminal:
            yield _event("end", {"id": job_id, "status": job.status.value})
            return
        if time.monotonic() - last_sent > KEEPALIVE_S:
            last_sent = time.monotonic()
            yield ": keep-alive\n\n"
        await asyncio.sleep(poll_s)


def _event(name: str, data: object) -> str:
    return f"event: {name}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"

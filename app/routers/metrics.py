"""``GET /metrics``: Prometheus text format (jobs by state, stage durations, queue, webhooks)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse

from app.deps import CeleryDep, RuntimeDep
from jobs.metrics import render
from jobs.queue import queue_depth

router = APIRouter(tags=["health"])
CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


@router.get("/metrics", response_class=PlainTextResponse)
async def metrics(runtime: RuntimeDep, celery: CeleryDep) -> PlainTextResponse:
    queue = runtime.settings.queue_name
    text = await run_in_threadpool(render, runtime.ledger, queue,
                                   lambda: queue_depth(celery, queue))
    return PlainTextResponse(text, media_type=CONTENT_TYPE)

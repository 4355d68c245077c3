"""Liveness (``/healthz``) and readiness (``/readyz``: database, broker and storage usable)."""

from __future__ import annotations

import logging

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from app.deps import CeleryDep, RuntimeDep
from app.errors import error_response
from jobs.queue import check_broker

log = logging.getLogger(__name__)
router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get("/readyz",
            responses={503: {"description": "database, broker or storage unreachable"}})
async def readyz(runtime: RuntimeDep, celery: CeleryDep) -> JSONResponse:
    checks: dict[str, str] = {}
    probes = (("database", runtime.ledger.ping), ("broker", lambda: check_broker(celery)),
              ("storage", runtime.storage.ping))
    for name, probe in probes:
        try:
            await run_in_threadpool(probe)
            checks[name] = "ok"
        except Exception as exc:
            log.warning("readiness check %s failed: %s", name, exc)
            checks[name] = f"error: {type(exc).__name__}"
    if all(v == "ok" for v in checks.values()):
        return JSONResponse({"status": "ready", **checks})
    details = [{"check": k, "result": v} for k, v in checks.items()]
    return error_response(503, "not_ready", "A dependency is unreachable.", details)

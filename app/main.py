"""The FastAPI application factory: ``uvicorn --factory app.main:create_app``."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.types import Receive, Scope, Send

from app.errors import install_error_handlers
from app.fastpath import answer_status_poll
from app.openapi import install_openapi
from app.routers import artifacts, docs, events, health, jobs, metrics, web
from app.staging import UploadStaging
from app.submission import ValidationSlots
from jobs.keys import KeyStore
from jobs.limits import IdempotencyStore, RateLimiter
from jobs.logs import configure_logging
from jobs.queue import make_celery
from jobs.runtime import open_runtime
from jobs.settings import Settings, get_settings
from jobs.watchdog import Watchdog


class To2cadApi(FastAPI):
    """FastAPI with the status poll answered before the framework's middleware stack
    (:mod:`app.fastpath`: the same answers at a fraction of the CPU)."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if not await answer_status_poll(self, scope, receive, send):
            await super().__call__(scope, receive, send)


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the API; migrations run and connections open at start-up (lifespan)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        configure_logging(settings.log_level)
        app.state.runtime = runtime = open_runtime(settings)
        engine = runtime.ledger.engine
        app.state.keys = KeyStore(engine, cache_s=settings.key_cache_s)
        app.state.limiter = RateLimiter(engine, requests=settings.rate_limit_requests,
                                        window_s=settings.rate_limit_window_s)
        app.state.idempotency = IdempotencyStore(engine, ttl_s=settings.idempotency_ttl_s)
        app.state.validations = ValidationSlots(settings.max_concurrent_validations,
                                                settings.validation_wait_s)
        app.state.staging = staging = UploadStaging(settings.upload_tmp_dir,
                                                    settings.upload_owners_dir).open()
        app.state.celery = make_celery(settings)
        watchdog = Watchdog(runtime, app.state.celery).start()
        yield
        watchdog.stop()
        staging.close()
        app.state.runtime.ledger.engine.dispose()

    app = To2cadApi(title="to2cad", version="0.1.0", lifespan=lifespan,
                  summary="Topology-optimisation STL to STEP, GLB and FEA meshes.",
                  docs_url=None, redoc_url=None)  # app.routers.docs serves both offline
    install_error_handlers(app)
    install_openapi(app)
    for module in (jobs, artifacts, events, health, metrics, web, docs):
        app.include_router(module.router)
    return app

"""API keys at the door: who is calling (their tenant), and whether they may.

``Authorization: Bearer <key>`` or ``X-API-Key: <key>``. Without keys in the
database (and without ``TO2CAD_REQUIRE_AUTH``) the service is open and jobs
belong to no tenant; once a key exists every ``/v1`` route needs one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import Connection

from app.errors import ApiError
from jobs.keys import KeyStore, KeyView
from jobs.limits import RateLimiter
from jobs.settings import Settings

_CHALLENGE = {"WWW-Authenticate": 'Bearer realm="to2cad"'}


@dataclass(frozen=True)
class Principal:
    """The caller: ``key`` is None when the service runs without keys."""

    key: KeyView | None

    @property
    def tenant(self) -> str | None:
        return self.key.tenant if self.key is not None else None


def presented_key(request: Request) -> str | None:
    header = request.headers.get("authorization")
    if header:
        scheme, _, value = header.partition(" ")
        if scheme.lower() != "bearer" or not value.strip():
            raise ApiError(401, "invalid_api_key", "Authorization must be 'Bearer <key>'.",
                           headers=_CHALLENGE)
        return value.strip()
    api_key = request.headers.get("x-api-key")
    return api_key.strip() if api_key and api_key.strip() else None


def identify(settings: Settings, keys: KeyStore, limiter: RateLimiter, key: str | None, *,
             connection: Connection | None = None) -> Principal:
    """The caller of ``key`` (None: no key presented), counted against its rate limit;
    ``connection``: one the request's other reads share."""
    if key is None:
        if settings.require_auth or keys.any_exist(connection=connection):
            raise ApiError(401, "missing_api_key", "An API key is required "
                           "(Authorization: Bearer <key> or X-API-Key).", headers=_CHALLENGE)
        return Principal(None)
    record = keys.lookup(key, connection=connection)
    if record is None:
        raise ApiError(401, "invalid_api_key", "Unknown API key.", headers=_CHALLENGE)
    if record.is_revoked:
        raise ApiError(403, "api_key_revoked", f"API key {record.id} was revoked.")
    retry_after = limiter.hit(record.id, connection=connection)
    if retry_after is not None:
        raise ApiError(429, "rate_limited",
                       f"Rate limit of {limiter.requests} requests per {limiter.window_s} s "
                       f"exceeded for key {record.id}.",
                       headers={"Retry-After": str(int(retry_after))})
    return Principal(record)


async def principal(request: Request) -> Principal:
    state = request.app.state
    return await run_in_threadpool(identify, state.runtime.settings, state.keys, state.limiter,
                                   presented_key(request))


PrincipalDep = Annotated[Principal, Depends(principal)]

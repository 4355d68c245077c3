"""Shared limits: per-key request rate and ``Idempotency-Key`` records, in the ledger database.

Both live in the database every API process already shares, so they hold
across any number of API processes without another service.

Rate limit: a fixed window per key; each request is one atomic
``INSERT ... ON CONFLICT DO UPDATE SET count = count + 1 RETURNING count``.

Idempotency: ``(scope, key)`` is the primary key, so of two concurrent
requests with one key exactly one inserts the record; the other reads it.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Iterable
from datetime import timedelta

from sqlalchemy import Connection, Engine, bindparam, delete, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import sessionmaker

from jobs.db import connected
from jobs.models import IdempotencyKey, RateWindow, utcnow

#: scope of idempotency keys sent without an API key
ANONYMOUS_SCOPE = "-"


class RateLimiter:
    """At most ``requests`` per ``window_s`` seconds per key id."""

    def __init__(self, engine: Engine, *, requests: int, window_s: int) -> None:
        self.engine, self.requests, self.window_s = engine, requests, window_s
        insert = pg_insert if engine.dialect.name == "postgresql" else sqlite_insert
        # built once: constructing the statement per request cost more than running it
        self._count = (insert(RateWindow)
                       .values(key_id=bindparam("key_id"), window_start=bindparam("start"),
                               count=1)
                       .on_conflict_do_update(index_elements=["key_id", "window_start"],
                                              set_={"count": RateWindow.count + 1})
                       .returning(RateWindow.count))
        self._forget = delete(RateWindow).where(RateWindow.key_id == bindparam("key_id"),
                                                RateWindow.window_start < bindparam("start"))

    def hit(self, key_id: str, *, now: float | None = None,
            connection: Connection | None = None) -> float | None:
        """Count one request; None if allowed, else the seconds until the window ends.

        With ``connection`` (not inside a transaction of the caller's; autocommit is
        fine), the count is made and committed on it."""
        if self.requests <= 0:
            return None
        now = time.time() if now is None else now
        start = int(now // self.window_s) * self.window_s
        values = {"key_id": key_id, "start": start}
        with connected(self.engine, connection) as conn:
            try:
                count = int(conn.execute(self._count, values).scalar_one())
                if count == 1:  # first request of a new window: forget the key's older ones
                    conn.execute(self._forget, values)
                conn.commit()
            except BaseException:
                conn.rollback()
                raise
        if count <= self.requests:
            return None
        return max(1.0, math.ceil(start + self.window_s - now))


class IdempotencyConflict(Exception):
    """The key was used with a different request body."""

    def __init__(self, job_id: str) -> None:
        super().__init__(job_id)
        self.job_id = job_id


def request_fingerprint(chunks: Iterable[bytes]) -> str:
    """SHA-256 over length-prefixed chunks (so the split between chunks matters)."""
    digest = hashlib.sha256()
    for chunk in chunks:
        digest.update(len(chunk).to_bytes(8, "big"))
        digest.update(chunk)
    return digest.hexdigest()


class IdempotencyStore:
    """``Idempotency-Key`` -> job id, for ``ttl_s`` seconds."""

    def __init__(self, engine: Engine, *, ttl_s: float) -> None:
        self._sessions = sessionmaker(engine, expire_on_commit=False)
        self.ttl_s = ttl_s

    def reserve(self, scope: str, key: str, request_hash: str, job_id: str) -> tuple[str, bool]:
        """Bind ``key`` to ``job_id``; returns (the bound job id, True if newly bound).

        An unexpired record for a different ``request_hash`` raises
        :class:`IdempotencyConflict`; an expired one is replaced.
        """
        for _ in range(5):
            now = utcnow()
            try:
                with self._sessions() as session, session.begin():
                    row = session.get(IdempotencyKey, (scope, key))
                    if row is not None and row.expires_at <= now:
                        session.delete(row)
                        session.flush()
                        row = None
                    if row is not None:
                        if row.request_hash != request_hash:
                            raise IdempotencyConflict(row.job_id)
                        return row.job_id, False
                    session.add(IdempotencyKey(
                        scope=scope, key=key, request_hash=request_hash, job_id=job_id,
                        created_at=now, expires_at=now + timedelta(seconds=self.ttl_s)))
                return job_id, True
            except IntegrityError:
                continue  # a concurrent request inserted the key first: read it
        raise RuntimeError(f"could not reserve idempotency key {key!r}")

    def release(self, scope: str, key: str, job_id: str) -> None:
        """Forget the binding (the job it named could not be created)."""
        with self._sessions() as session, session.begin():
            session.execute(delete(IdempotencyKey).where(
                IdempotencyKey.scope == scope, IdempotencyKey.key == key,
                IdempotencyKey.job_id == job_id))

    def purge_expired(self) -> int:
        with self._sessions() as session, session.begin():
            result = session.execute(delete(IdempotencyKey)
                                     .where(IdempotencyKey.expires_at <= utcnow()))
            return int(result.rowcount)  # type: ignore[attr-defined]

    def lookup(self, scope: str, key: str) -> str | None:
        with self._sessions() as session:
            return session.scalar(select(IdempotencyKey.job_id).where(
                IdempotencyKey.scope == scope, IdempotencyKey.key == key))

"""Shared limits: per-key request rate and ``Idempotency-Key`` records, in the ledger database.

Both live in the database every API process already shares, so they hold
across any number of API processes without another service.

Rate limit: a fixed window per key, counted in the database by atomic
``INSERT ... ON CONFLICT DO UPDATE SET count = count + n RETURNING count``. An API
process reserves its requests in leases: one at a time while fewer than
``RATE_LEASE_SPREAD`` requests of the window remain, else ``remaining //
RATE_LEASE_SPREAD`` (at most ``RATE_LEASE_MAX``), spent from memory — so a status poll
writes to the database once per lease instead of once per request. Never more than the
limit passes across all processes; a process's unspent lease is counted as spent, so a
key whose requests move between processes may be refused early by at most what the
other processes hold (each at most 1/``RATE_LEASE_SPREAD`` of what remained when it
reserved, and nothing in the last ``RATE_LEASE_SPREAD`` requests).

Idempotency: ``(scope, key)`` is the primary key, so of two concurrent
requests with one key exactly one inserts the record; the other reads it.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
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


#: a lease is the window's remaining count divided by this (1 below it)
RATE_LEASE_SPREAD = 64
#: the largest lease
RATE_LEASE_MAX = 16
#: keys whose leases a process keeps (older windows are dropped beyond it)
RATE_LEASE_KEYS = 4096


@dataclass
class _Lease:
    window_start: int
    left: int  # requests of this process's lease not spent yet
    next_size: int  # the size of its next reservation


class RateLimiter:
    """At most ``requests`` per ``window_s`` seconds per key id, across processes."""

    def __init__(self, engine: Engine, *, requests: int, window_s: int) -> None:
        self.engine, self.requests, self.window_s = engine, requests, window_s
        insert = pg_insert if engine.dialect.name == "postgresql" else sqlite_insert
        # built once: constructing the statement per request cost more than running it
        self._count = (insert(RateWindow)
                       .values(key_id=bindparam("key_id"), window_start=bindparam("start"),
                               count=bindparam("n"))
                       .on_conflict_do_update(index_elements=["key_id", "window_start"],
                                              set_={"count": RateWindow.count + bindparam("n")})
                       .returning(RateWindow.count))
        self._forget = delete(RateWindow).where(RateWindow.key_id == bindparam("key_id"),
                                                RateWindow.window_start < bindparam("start"))
        self._leases: dict[str, _Lease] = {}
        self._lock = threading.Lock()  # hits come from the API's worker threads

    def hit(self, key_id: str, *, now: float | None = None,
            connection: Connection | None = None) -> float | None:
        """Count one request; None if allowed, else the seconds until the window ends.

        With ``connection`` (not inside a transaction of the caller's; autocommit is
        fine), a reservation is made and committed on it."""
        if self.requests <= 0:
            return None
        now = time.time() if now is None else now
        start = int(now // self.window_s) * self.window_s
        with self._lock:
            lease = self._leases.get(key_id)
            if lease is not None and lease.window_start == start and lease.left > 0:
                lease.left -= 1
                return None
            size = lease.next_size if lease is not None and lease.window_start == start else 1
        count = self._reserve(key_id, start, size, connection)
        granted = min(size, self.requests - (count - size))
        remaining = self.requests - count
        with self._lock:
            if len(self._leases) >= RATE_LEASE_KEYS:
                self._leases = {k: v for k, v in self._leases.items() if v.window_start == start}
            self._leases[key_id] = _Lease(start, max(0, granted - 1), max(1, min(
                RATE_LEASE_MAX, remaining // RATE_LEASE_SPREAD)))
        if granted > 0:
            return None
        return max(1.0, math.ceil(start + self.window_s - now))

    def _reserve(self, key_id: str, start: int, size: int,
                 connection: Connection | None) -> int:
        """Add ``size`` to the key's count of the window; the count after it."""
        values = {"key_id": key_id, "start": start, "n": size}
        with connected(self.engine, connection) as conn:
            try:
                count = int(conn.execute(self._count, values).scalar_one())
                if count == size:  # first reservation of a new window: forget older ones
                    conn.execute(self._forget, values)
                conn.commit()
            except BaseException:
                conn.rollback()
                raise
        return count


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

"""The per-key rate limit (jobs/limits.py) on a real SQLite ledger: exact for small
limits, never more than the limit across processes, and one database write per lease
while much of the window remains."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import Engine, event, func, select

from jobs.db import make_engine, migrate
from jobs.limits import RATE_LEASE_MAX, RATE_LEASE_SPREAD, RateLimiter
from jobs.models import RateWindow

NOW = 1_000_000.0


@pytest.fixture
def engine(tmp_path: Path) -> Engine:
    engine = make_engine(f"sqlite:///{tmp_path / 'ledger.db'}")
    migrate(engine, lock_dir=tmp_path)
    return engine


def _writes(engine: Engine) -> list[str]:
    seen: list[str] = []
    event.listen(engine, "before_cursor_execute",
                 lambda _c, _cur, statement, *_: seen.append(statement)
                 if statement.lstrip().upper().startswith("INSERT") else None)
    return seen


def _counted(engine: Engine, key: str) -> int:
    with engine.connect() as conn:
        return int(conn.scalar(select(func.sum(RateWindow.count))
                               .where(RateWindow.key_id == key)) or 0)


def test_a_small_limit_is_exact_with_retry_after(engine: Engine) -> None:
    limiter = RateLimiter(engine, requests=3, window_s=60)
    answers = [limiter.hit("k", now=NOW + i) for i in range(5)]
    assert answers[:3] == [None, None, None]
    assert answers[3] == pytest.approx(60 - (NOW + 3) % 60, abs=1)
    assert limiter.hit("other", now=NOW) is None  # per key
    assert limiter.hit("k", now=NOW + 60) is None  # a new window


def test_two_processes_never_pass_more_than_the_limit(engine: Engine) -> None:
    limit = 500
    one, two = (RateLimiter(engine, requests=limit, window_s=60) for _ in range(2))
    passed = sum(limiter.hit("k", now=NOW) is None
                 for _ in range(400) for limiter in (one, two))
    assert passed <= limit
    # the refusals before the limit: at most what each process held unspent
    assert passed >= limit - 2 * (limit // RATE_LEASE_SPREAD)


def test_alternating_processes_stay_exact_near_the_end(engine: Engine) -> None:
    # the window's last RATE_LEASE_SPREAD requests are reserved one at a time
    one, two = (RateLimiter(engine, requests=14, window_s=300) for _ in range(2))
    statuses = [limiter.hit("k", now=NOW) is None for _ in range(8) for limiter in (two, one)]
    assert statuses == [True] * 14 + [False, False]


def test_a_lease_saves_the_database_writes(engine: Engine) -> None:
    limiter = RateLimiter(engine, requests=1_000_000, window_s=60)
    writes = _writes(engine)
    assert all(limiter.hit("k", now=NOW) is None for _ in range(1000))
    assert len(writes) <= 1000 / RATE_LEASE_MAX + 2
    counted = _counted(engine, "k")
    assert 1000 <= counted < 1000 + RATE_LEASE_MAX

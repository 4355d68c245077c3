"""A pool result-queue lock left held by a killed pool process, released.

billiard's plain pool — the one the filesystem broker (embedded mode) runs — sends every
pool process's messages to the main process through one queue whose writers share a
process-shared lock (a SemLock). A pool process killed while it held that lock leaves
it held for good: the replacement pool process blocks on it in ``SimpleQueue.put``
before it can take a job, and the worker takes no job again (seen in
``test_embedded::test_cancel_in_embedded_mode``: the next job queued for over 120 s;
py-spy showed the new pool process in ``send_payload`` on the lock). A message is
written under the lock in microseconds, so after the supervisor killed a pool process,
a lock found held at every look for ``STALE_LOCK_S`` is taken to be the dead process's
and released.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["STALE_LOCK_S", "STALE_LOCK_WINDOW_S", "StaleLockWatch", "result_queue_lock"]

#: a lock held at every look for this long after a kill is the dead process's (s)
STALE_LOCK_S = 3.0
#: how long after killing a pool process the lock is watched (s)
STALE_LOCK_WINDOW_S = 120.0


def result_queue_lock(pool: Any) -> Any | None:
    """The writers' lock of a Celery prefork pool's result queue (None where the pool
    has none, e.g. the AsynPool's per-process pipes)."""
    billiard_pool = getattr(pool, "_pool", None)
    queue = getattr(billiard_pool, "_outqueue", None)
    return getattr(queue, "_wlock", None)


class StaleLockWatch:
    """Release the result-queue lock when a killed pool process left it held."""

    def __init__(self, lock_of: Callable[[], Any | None]) -> None:
        self._lock_of = lock_of
        self._killed_at: float | None = None
        self._held_since: float | None = None

    def killed(self, now: float) -> None:
        """A pool process was just signalled to death."""
        self._killed_at, self._held_since = now, None

    def check(self, now: float) -> bool:
        """Look at the lock once; True if it was released as stale."""
        if self._killed_at is None or now - self._killed_at > STALE_LOCK_WINDOW_S:
            return False
        lock = self._lock_of()
        if lock is None:
            return False
        if lock.acquire(False):  # free: nothing held it
            lock.release()
            self._held_since = None
            return False
        if self._held_since is None:
            self._held_since = now
            return False
        if now - self._held_since < STALE_LOCK_S:
            return False
        lock.release()
        self._held_since = None
        log.error("the pool's result-queue lock was held for %.1f s after a pool process "
                  "was killed: released (the dead process held it)", STALE_LOCK_S)
        return True

"""A pool result-queue lock left held by a killed pool process is released
(worker/poollock.py), with a real process-shared billiard lock and a real killed child."""

from __future__ import annotations

import os
import signal
import time

import billiard

from worker.poollock import STALE_LOCK_S, StaleLockWatch


def _hold_and_die(lock) -> None:  # type: ignore[no-untyped-def]
    lock.acquire()
    time.sleep(60)


def _held_by_a_killed_process():  # type: ignore[no-untyped-def]
    ctx = billiard.get_context("fork")
    lock = ctx.Lock()
    child = ctx.Process(target=_hold_and_die, args=(lock,))
    child.start()
    deadline = time.monotonic() + 30
    while lock.acquire(False):  # until the child has it
        lock.release()
        assert time.monotonic() < deadline, "the child never took the lock"
        time.sleep(0.01)
    os.kill(child.pid, signal.SIGKILL)
    child.join(30)
    return lock


def test_a_lock_a_killed_process_held_is_released_after_the_stale_time() -> None:
    lock = _held_by_a_killed_process()
    watch = StaleLockWatch(lambda: lock)
    watch.killed(0.0)
    assert watch.check(0.0) is False  # held: the clock starts
    assert watch.check(STALE_LOCK_S / 2) is False
    assert not lock.acquire(False)  # still held: the dead process's
    assert watch.check(STALE_LOCK_S + 0.1) is True
    assert lock.acquire(False)  # free again
    lock.release()


def test_without_a_kill_or_with_a_free_lock_nothing_is_released() -> None:
    lock = _held_by_a_killed_process()
    watch = StaleLockWatch(lambda: lock)
    for now in (0.0, 10.0, 100.0):  # nothing was killed by the supervisor
        assert watch.check(now) is False
    assert not lock.acquire(False)
    free = billiard.get_context("fork").Lock()
    watch = StaleLockWatch(lambda: free)
    watch.killed(0.0)
    for now in (0.0, 5.0, 10.0):
        assert watch.check(now) is False
    assert free.acquire(False)

"""Test-only fault injection, loaded by processes whose PYTHONPATH starts with this folder.

The fault tests (tests/integration/test_faults.py) put this folder first on the
PYTHONPATH of the worker processes they start; nothing in the service imports it.

``FAULT_HANG_AT=<progress label prefix>`` and ``FAULT_HANG_FLAG=<path>``: the first
pipeline run in any of these processes that reports a progress label starting with
the prefix while the flag file exists removes the file and then hangs in that stage
(alive, never reporting progress again, its heartbeat thread still beating).
``FAULT_IGNORE_SIGTERM=1``: the hanging process ignores SIGTERM first, as a process
stuck in a C extension that holds the signal back would.
"""

from __future__ import annotations

import os
import signal
import time

_HANG_AT = os.environ.get("FAULT_HANG_AT")
_FLAG = os.environ.get("FAULT_HANG_FLAG")


def _hang() -> None:
    if os.environ.get("FAULT_IGNORE_SIGTERM") == "1":
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    while True:
        time.sleep(1.0)


def _install() -> None:
    import pipeline.progress as progress

    original = progress.guard

    def guard(callback):  # type: ignore[no-untyped-def]
        inner = original(callback)

        def call(stage: str, fraction: float) -> None:
            inner(stage, fraction)  # reported first: the ledger shows the hanging stage
            if _HANG_AT and _FLAG and stage.startswith(_HANG_AT):
                try:
                    os.unlink(_FLAG)  # one process wins the flag, once
                except FileNotFoundError:
                    return
                _hang()

        return call

    progress.guard = guard


if _HANG_AT and _FLAG:
    _install()

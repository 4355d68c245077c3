"""The embedded worker of ``to2cad serve``: one ``to2cad worker`` subprocess, restarted
if it dies, stopped within :data:`WORKER_STOP_GRACE_S` of serve's stop signal.

Why the stop does not wait for Celery's warm shutdown: on the filesystem broker the
worker runs billiard's blocking pool, whose warm shutdown takes 3-7 s even when idle
(the consumer loop notices the signal only after its 2 s drain, the pool child
sleeps 1 s on its way out), and never ends at all after a signal sent to the whole
process group (Ctrl-C, ``kill -TERM -PGID``): the pool child dies of it, billiard
forks a replacement, and once that one is terminated the main process blocks at
exit in ``Pool._help_stuff_finish`` on the task queue's read lock. So the worker is
asked to stop (SIGTERM, so it takes no new message), given the grace period, then
killed with every process under it. A job it was running stays ``running`` in the
ledger, and serve re-enqueues it when it starts again (``_recover_orphaned_jobs``),
the same recovery as for a worker killed mid-job.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger("to2cad.cli")

#: From serve's stop signal to SIGKILL of a worker that has not exited by itself.
WORKER_STOP_GRACE_S = 1.5
#: How long to wait for a SIGSTOP to take effect before listing a process's children.
_FREEZE_WAIT_S = 0.5
_PROC = Path("/proc")


def terminate_with_parent() -> None:
    """In a child before exec: ask Linux for SIGTERM when the parent dies."""
    try:
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: serve's own shutdown still stops the worker


class WorkerSupervisor:
    """Runs one ``to2cad worker`` subprocess and restarts it if it dies.

    ``on_worker_died`` runs before a restart (serve re-enqueues the orphaned jobs).
    """

    def __init__(self, loglevel: str, on_worker_died: Callable[[], None]) -> None:
        self.loglevel = loglevel
        self.process: subprocess.Popen[bytes] | None = None
        self._on_worker_died = on_worker_died
        self._stopping = threading.Event()
        self._spawning = threading.Lock()
        self._signalled: subprocess.Popen[bytes] | None = None
        self._stop_deadline: float | None = None
        self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)

    def _spawn(self) -> None:
        command = [sys.executable, "-m", "cli.main", "worker", "--concurrency", "1",
                   "--loglevel", self.loglevel, "--hostname", f"embedded-{os.getpid()}@%h"]
        # Same process group as ``serve`` (a signal to the group reaches both), and
        # SIGTERM to the worker if ``serve`` dies without stopping it.
        self.process = subprocess.Popen(command, preexec_fn=terminate_with_parent)
        log.info("started worker pid %s", self.process.pid)

    def start(self) -> None:
        with self._spawning:
            self._spawn()
        self._thread.start()

    def _watch(self) -> None:
        while not self._stopping.wait(1.0):
            process = self.process
            if process is None or process.poll() is None:
                continue
            log.warning("worker exited with %s; restarting", process.returncode)
            self._on_worker_died()
            with self._spawning:
                if not self._stopping.is_set():
                    self._spawn()

    def request_stop(self) -> None:
        """Start the grace period and ask the worker to stop (SIGTERM: Celery's warm
        shutdown). Called from serve's signal handler: it takes no lock and never waits."""
        if self._stop_deadline is None:
            self._stop_deadline = time.monotonic() + WORKER_STOP_GRACE_S
        self._stopping.set()
        self._signal(self.process)

    def _signal(self, process: subprocess.Popen[bytes] | None) -> None:
        if process is not None and process is not self._signalled and process.poll() is None:
            self._signalled = process
            process.send_signal(signal.SIGTERM)

    def stop(self) -> None:
        """Stop the worker: by itself within the grace period, else SIGKILL to its tree."""
        self.request_stop()
        with self._spawning:  # no restart from here on
            process = self.process
        if process is None:
            return
        self._signal(process)  # a worker the watcher restarted after the request
        deadline = self._stop_deadline or time.monotonic()
        while process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if process.poll() is None:
            log.info("worker pid %s still running after %.1f s: killing it and its children",
                     process.pid, WORKER_STOP_GRACE_S)
            kill_tree(process.pid)
        process.wait()


def kill_tree(pid: int) -> None:
    """SIGKILL ``pid`` and every process under it.

    Each generation is frozen with SIGSTOP before its children are listed, so none
    forks a process that would escape (billiard's pool replaces a dead child at once).
    Without ``/proc`` only ``pid`` itself is killed.
    """
    frozen: list[int] = []
    generation = [pid]
    while generation:
        generation = [p for p in generation if _send(p, signal.SIGSTOP)]
        frozen += generation
        _wait_frozen(generation)
        generation = _children_of(set(generation))
    for p in frozen:
        _send(p, signal.SIGKILL)


def _send(pid: int, sig: int) -> bool:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        return False
    return True


def _state(pid: int) -> str:
    """The one-letter state in ``/proc/PID/stat`` ('' for a process that is gone)."""
    try:
        return (_PROC / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def _wait_frozen(pids: list[int]) -> None:
    deadline = time.monotonic() + _FREEZE_WAIT_S
    while time.monotonic() < deadline and any(_state(p) not in ("T", "t", "Z", "X", "")
                                              for p in pids):
        time.sleep(0.005)


def _children_of(parents: set[int]) -> list[int]:
    if not _PROC.is_dir():
        return []
    found = []
    for entry in _PROC.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if ppid in parents:
            found.append(int(entry.name))
    return found

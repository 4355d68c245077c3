"""Who owns an upload's temporary ``.part`` files, so start-up removes a dead process's
parts at once and never a live one's.

Each API process holds an exclusive ``flock`` on a lock file of its own,
``<upload_owners_dir>/<token>.lock``, for its whole life, and names its parts
``.upload-<token>-<part>-<random>.part``. The kernel drops the lock when the
process dies, however it dies (SIGKILL included). At start-up a process tries
every other owner's lock without blocking: a lock it gets belonged to a dead
process, whose parts it removes, with the lock file. A held lock is a live
owner; its parts stay. The token carries the host name and pid (for people
reading the folder) and random digits (so a reused pid never shares a name).

``flock`` is exact between processes of one host (containers sharing the data
volume included); over a network file system it may not be, so parts without
a known owner, or of an owner whose lock cannot be judged, are removed only
after ``STALE_PART_AGE_S``, as before.
"""

from __future__ import annotations

import fcntl
import logging
import os
import re
import secrets
import socket
import time
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)

PART_PREFIX = ".upload-"
PART_SUFFIX = ".part"
#: parts of unknown owners (older names, foreign hosts) are removed after this long
STALE_PART_AGE_S = 3600.0
_TOKEN = re.compile(r"^[A-Za-z0-9.-]{1,80}\.[0-9]+\.[0-9a-f]{12}$")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "-", socket.gethostname())[:48] or "host"


class UploadStaging:
    """This process's claim on the upload folder; ``open()`` at start-up, ``close()`` at exit."""

    def __init__(self, tmp_dir: Path, owners_dir: Path) -> None:
        self.tmp_dir, self.owners_dir = tmp_dir, owners_dir
        self.token = f"{_host()}.{os.getpid()}.{secrets.token_hex(6)}"
        self._lock: IO[bytes] | None = None

    @property
    def part_prefix(self) -> str:
        """The file-name prefix of this process's parts (``mkstemp(prefix=...)``)."""
        return f"{PART_PREFIX}{self.token}-"

    def open(self) -> UploadStaging:
        """Take this process's lock (before any part exists), then sweep the dead's parts."""
        self.tmp_dir.mkdir(parents=True, exist_ok=True)
        self.owners_dir.mkdir(parents=True, exist_ok=True)
        final = self.owners_dir / f"{self.token}.lock"
        pending = self.owners_dir / f".{self.token}.lock.new"
        handle = open(pending, "xb")
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        handle.write(f"{socket.gethostname()} pid {os.getpid()}\n".encode())
        handle.flush()
        os.replace(pending, final)  # visible to sweepers only once locked
        self._lock = handle
        removed = self.sweep()
        if removed:
            log.info("removed %d upload part(s) of dead API processes", removed)
        return self

    def close(self) -> None:
        if self._lock is None:
            return
        (self.owners_dir / f"{self.token}.lock").unlink(missing_ok=True)
        self._lock.close()  # releases the flock
        self._lock = None

    def sweep(self, *, stale_after_s: float = STALE_PART_AGE_S) -> int:
        """Remove the parts of dead owners, and parts of unknown owners older than
        ``stale_after_s``; returns how many parts were removed."""
        removed = 0
        for lock_path in self.owners_dir.glob("*.lock"):
            token = lock_path.name.removesuffix(".lock")
            if token != self.token and _TOKEN.fullmatch(token):
                removed += _reap(self.tmp_dir, lock_path, token)
        for pending in self.owners_dir.glob(".*.lock.new"):  # died before its rename
            if _older_than(pending, 60.0):
                _reap(self.tmp_dir, pending, pending.name[1:].removesuffix(".lock.new"))
        known = {p.name.removesuffix(".lock") for p in self.owners_dir.glob("*.lock")}
        for path in self.tmp_dir.glob(f"{PART_PREFIX}*{PART_SUFFIX}"):
            if any(path.name.startswith(f"{PART_PREFIX}{t}-") for t in known):
                continue
            if _older_than(path, stale_after_s):
                path.unlink(missing_ok=True)
                removed += 1
        return removed


def _older_than(path: Path, seconds: float) -> bool:
    try:
        return path.stat().st_mtime < time.time() - seconds
    except FileNotFoundError:
        return False


def _reap(tmp_dir: Path, lock_path: Path, token: str) -> int:
    """Remove ``token``'s parts and lock file if its owner is gone (its lock is free)."""
    try:
        handle = open(lock_path, "rb")
    except FileNotFoundError:  # another sweeper reaped it first
        return 0
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return 0  # held: a live process
        removed = 0
        for part in tmp_dir.glob(f"{PART_PREFIX}{token}-*{PART_SUFFIX}"):
            part.unlink(missing_ok=True)
            removed += 1
        lock_path.unlink(missing_ok=True)
        return removed

"""app.staging: the upload parts of a dead API process go at the next start-up, at once;
a live process's parts stay, however old (real processes holding real locks)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from app.staging import UploadStaging

_OWNER = """
import sys, tempfile, time
from pathlib import Path
from app.staging import UploadStaging
staging = UploadStaging(Path(sys.argv[1]), Path(sys.argv[2])).open()
tempfile.mkstemp(dir=sys.argv[1], prefix=staging.part_prefix + "file-", suffix=".part")
print(staging.token, flush=True)
time.sleep(600)
"""


def _owner(tmp: Path, owners: Path) -> tuple[subprocess.Popen[str], str]:
    """A process that took its lock, wrote a part, and waits; (process, its token)."""
    proc = subprocess.Popen([sys.executable, "-c", _OWNER, str(tmp), str(owners)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


def _parts(tmp: Path, token: str) -> list[Path]:
    return sorted(tmp.glob(f".upload-{token}-*.part"))


def test_parts_of_a_dead_process_go_at_once_and_a_live_ones_stay(tmp_path: Path) -> None:
    tmp, owners = tmp_path / "tmp", tmp_path / "uploaders"
    live, live_token = _owner(tmp, owners)
    dead, dead_token = _owner(tmp, owners)
    try:
        old = time.time() - 7 * 86400  # age does not matter while the owner lives
        for part in _parts(tmp, live_token):
            os.utime(part, (old, old))
        os.kill(dead.pid, signal.SIGKILL)
        dead.wait(timeout=10)
        assert len(_parts(tmp, dead_token)) == 1  # fresh: the age rule alone would keep it
        staging = UploadStaging(tmp, owners).open()
        try:
            assert _parts(tmp, dead_token) == []
            assert not (owners / f"{dead_token}.lock").exists()
            assert len(_parts(tmp, live_token)) == 1
            assert (owners / f"{live_token}.lock").exists()
            assert staging.part_prefix.startswith(f".upload-{staging.token}-")
        finally:
            staging.close()
        assert not (owners / f"{staging.token}.lock").exists()
    finally:
        live.kill()
        live.wait(timeout=10)
        dead.kill()


def test_parts_without_a_known_owner_go_after_the_age_limit(tmp_path: Path) -> None:
    tmp, owners = tmp_path / "tmp", tmp_path / "uploaders"
    tmp.mkdir()
    stale, fresh = tmp / ".upload-file-old.part", tmp / ".upload-x.1.abcdefabcdef-file-1.part"
    stale.write_bytes(b"x")
    fresh.write_bytes(b"y")
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    staging = UploadStaging(tmp, owners).open()
    staging.close()
    assert not stale.exists() and fresh.exists()

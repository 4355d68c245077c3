"""Upload staging across live API processes sharing one data folder (issue 17, F8):
an API killed mid-upload leaves its ``.part``; the next API to start removes it at
once, while the part of an upload still arriving at a live API survives any start-up."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.integration.conftest import TO2CAD, Stack, service_env
from tests.integration.rawhttp import RawConnection

pytestmark = pytest.mark.integration


def _start_upload(port: int) -> RawConnection:
    """A POST /v1/jobs whose body has begun to arrive (200 kB of 1 MB) and then stalls."""
    conn = RawConnection("127.0.0.1", port)
    head = (b"POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Type: multipart/form-data; boundary=bnd\r\nContent-Length: 1000000\r\n\r\n"
            b'--bnd\r\nContent-Disposition: form-data; name="file"; filename="a.stl"\r\n\r\n')
    conn.send(head + b"\0" * 200_000)
    return conn


def _wait_for_part(folder: Path, timeout_s: float = 30.0) -> Path:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        parts = [p for p in folder.glob(".upload-*.part") if p.stat().st_size > 0]
        if parts:
            return parts[0]
        time.sleep(0.1)
    raise TimeoutError("no upload part appeared")


def test_parts_of_a_killed_api_go_at_the_next_start_and_a_live_ones_stay(
        make_stack, tmp_path: Path) -> None:
    env = service_env(data_dir=str(tmp_path / "data"))
    tmp_dir = tmp_path / "data" / "tmp"
    killed: Stack = make_stack(env, [*TO2CAD, "api"])
    live: Stack = make_stack(env, [*TO2CAD, "api"])
    later: Stack = make_stack(env, [*TO2CAD, "api"])
    killed.start_api()
    stalled = _start_upload(killed.port)
    orphan = _wait_for_part(tmp_dir)
    assert killed.api is not None
    killed.api.kill_group()
    stalled.close()
    assert orphan.exists()  # nobody has cleaned up yet
    live.start_api()  # start-up removes the dead process's part at once
    assert not orphan.exists()
    arriving = _start_upload(live.port)
    try:
        part = _wait_for_part(tmp_dir)
        later.start_api()  # a live process's part survives another process's start-up
        assert part.exists()
        arriving.send(b"\0" * 100_000)  # and the upload goes on
        deadline = time.monotonic() + 30
        while part.stat().st_size < 300_000 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert part.stat().st_size >= 300_000
    finally:
        arriving.close()

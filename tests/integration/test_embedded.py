"""Embedded mode: ``to2cad serve`` with only TO2CAD_DATA_DIR set (SQLite + filesystem broker)."""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import SERVE_STOP_BOUND_S, TIMINGS, TO2CAD, service_env
from tests.integration.flows import end_to_end, pid_alive, poll, submit, wait_stopped
from tests.integration.samples import bad_inputs, box_stl

pytestmark = pytest.mark.integration


def _serve(make_stack, tmp_path: Path, data_dir: Path | None = None,  # type: ignore[no-untyped-def]
           **extra: str):
    data_dir = data_dir or tmp_path / "data"
    stack = make_stack(service_env(data_dir=str(data_dir), **extra), [*TO2CAD, "serve"])
    stack.api_must_exit_within_s = SERVE_STOP_BOUND_S  # else the teardown fails
    stack.start_api()
    return stack, data_dir


def test_end_to_end_on_a_corpus_case(make_stack, tmp_path: Path, knuckle_stl: Path) -> None:
    stack, data_dir = _serve(make_stack, tmp_path)
    result = end_to_end(stack.base_url, knuckle_stl, tmp_path)
    assert (data_dir / "to2cad.sqlite3").is_file()  # SQLite ledger in the data dir
    sizes = ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(result["sizes"].items()))
    report = result["report"]
    TIMINGS.append(
        f"embedded (serve, SQLite + filesystem broker) {knuckle_stl.name}: "
        f"{result['wall_s']:.1f} s wall upload->downloads; STEP faces {report.get('n_faces')}, "
        f"valid_solid {report.get('valid_solid')}; {sizes}")


def test_bad_inputs_are_refused_and_nothing_is_written(make_stack, tmp_path: Path) -> None:
    stack, data_dir = _serve(make_stack, tmp_path, max_upload_mb="1")
    with stack.client() as client:
        for case, (data, status, code) in bad_inputs().items():
            r = client.post("/v1/jobs", files={"file": (f"{case}.stl", data)})
            assert (r.status_code, r.json()["error"]["code"]) == (status, code), (case, r.text)
        r = client.post("/v1/jobs", files={"file": ("box.stl", box_stl())},
                        data={"params": '{"strategy": "best", "target_faces": "many"}'})
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_params"
        assert {d["loc"][0] for d in r.json()["error"]["details"]} == {"strategy",
                                                                       "target_faces"}
        r = client.post("/v1/jobs", files={"file": ("big.stl", b"\0" * (2 * 1024 * 1024))})
        assert r.status_code == 413 and r.json()["error"]["code"] == "upload_too_large"
        assert _early_413(stack.port)
        assert _streamed_413(stack.base_url)
        assert client.get("/v1/jobs").json()["total"] == 0
    leftovers = [p for sub in ("jobs", "tmp", "broker/queue") for p in (data_dir / sub).rglob("*")
                 if p.is_file()]
    assert leftovers == []


def _early_413(port: int) -> bool:
    """A declared Content-Length over the limit is answered before any body byte is sent."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\n"
                     b"Content-Type: multipart/form-data; boundary=b\r\n"
                     b"Content-Length: 524288000\r\n\r\n")
        answer = b""
        while b"upload_too_large" not in answer:
            chunk = sock.recv(65536)
            if not chunk:
                break
            answer += chunk
    text = answer.decode("latin-1")
    assert text.startswith("HTTP/1.1 413") and "upload_too_large" in text, text
    return True


def _streamed_413(base_url: str) -> bool:
    """Without Content-Length the limit is enforced while the chunks arrive."""
    sent = 0

    def body():  # type: ignore[no-untyped-def]
        nonlocal sent
        yield b'--b\r\nContent-Disposition: form-data; name="file"; filename="a.stl"\r\n\r\n'
        for _ in range(64 * 50):  # up to 200 MB
            sent += 65536
            yield b"\0" * 65536

    try:
        r = httpx.post(f"{base_url}/v1/jobs", content=body(), timeout=30,
                       headers={"content-type": "multipart/form-data; boundary=b"})
    except httpx.HTTPError:
        return sent < 50 * 1024 * 1024  # the server hung up long before the end
    return r.status_code == 413 and r.json()["error"]["code"] == "upload_too_large"


def test_cancel_in_embedded_mode(make_stack, tmp_path: Path, knuckle_stl: Path) -> None:
    stack, _ = _serve(make_stack, tmp_path)
    with stack.client() as client:
        job = submit(client, knuckle_stl)
        running = poll(client, job["id"], timeout_s=60,
                       condition=lambda j: j["progress"]["stage"] == "reconstruct")
        child_pid = int(running["worker"].rsplit(":", 1)[1])
        r = client.delete(f"/v1/jobs/{job['id']}")
        t_cancel = time.perf_counter()
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        assert stack.api is not None  # the embedded worker logs into serve's output
        how = wait_stopped(stack.api.log_path, child_pid, job["id"])
        TIMINGS.append(f"cancel of a running job (embedded, filesystem broker fanout): {how} "
                       f"{time.perf_counter() - t_cancel:.1f} s after DELETE")
        # the embedded worker is still serving: the next job runs to the end
        box = submit(client, box_stl())
        assert poll(client, box["id"], timeout_s=120)["status"] == "succeeded"
        assert client.get(f"/v1/jobs/{job['id']}").json()["artifacts"] == []


def test_embedded_worker_killed_mid_job_is_restarted_and_the_job_succeeds(
        make_stack, tmp_path: Path, knuckle_stl: Path) -> None:
    """The filesystem broker cannot re-deliver an unacknowledged message the way
    Redis does; ``serve`` restarts its worker and re-enqueues the orphaned job."""
    stack, _ = _serve(make_stack, tmp_path)
    with stack.client() as client:
        job = submit(client, knuckle_stl)
        running = poll(client, job["id"], timeout_s=60,
                       condition=lambda j: j["progress"]["stage"] == "reconstruct")
        child_pid = int(running["worker"].rsplit(":", 1)[1])
        worker_pid = _parent_pid(child_pid)
        assert stack.api is not None and worker_pid != stack.api.pid
        for pid in (worker_pid, child_pid):
            os.kill(pid, signal.SIGKILL)
        done = poll(client, job["id"], timeout_s=180)
    assert done["status"] == "succeeded" and done["attempts"] == 2, done
    assert len({a["name"] for a in done["artifacts"]}) == len(done["artifacts"])


def _parent_pid(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as handle:
        return int(handle.read().split(")")[-1].split()[1])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_serve_takes_its_worker_down_with_it(make_stack, tmp_path: Path, sig: int) -> None:
    stack, _ = _serve(make_stack, tmp_path)
    assert stack.api is not None
    workers = _children(stack.api.pid)
    assert len(workers) == 1
    os.kill(stack.api.pid, sig)  # the serve process only, not its group
    started = time.monotonic()
    stack.api.process.wait(timeout=30)  # type: ignore[union-attr]
    if sig == signal.SIGTERM:
        assert time.monotonic() - started < SERVE_STOP_BOUND_S
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(pid_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(pid_alive(p) for p in workers)


def test_serve_stopped_mid_job_exits_at_once_and_runs_the_job_when_restarted(
        make_stack, tmp_path: Path) -> None:
    """SIGTERM to serve's group with a job running and its event stream open: serve
    and its worker tree are gone within the bound, and the next serve re-runs the job."""
    stack, data_dir = _serve(make_stack, tmp_path)
    assert stack.api is not None
    with stack.client() as client:
        job = submit(client, box_stl(), params={})  # the defaults: several seconds
        poll(client, job["id"], condition=lambda j: j["status"] == "running")
    with socket.create_connection(("127.0.0.1", stack.port), timeout=10) as stream:
        stream.sendall(f"GET /v1/jobs/{job['id']}/events HTTP/1.1\r\nHost: x\r\n\r\n".encode())
        assert stream.recv(4096).startswith(b"HTTP/1.1 200")
        started = time.perf_counter()
        stack.api.stop(must_exit_within_s=SERVE_STOP_BOUND_S)
        took_s = time.perf_counter() - started
    TIMINGS.append(f"serve stop (SIGTERM to its group) with a job running and its event "
                   f"stream open: {took_s:.1f} s")
    again, _ = _serve(make_stack, tmp_path, data_dir=data_dir)
    with again.client() as client:
        done = poll(client, job["id"], timeout_s=120)
    assert done["status"] == "succeeded" and done["attempts"] == 2, done


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if _parent_pid(int(entry.name)) == pid:
                    found.append(int(entry.name))
            except (FileNotFoundError, ProcessLookupError, ValueError):
                continue
    return found

"""Live processes for the integration tests: ``to2cad api`` / ``serve`` / ``worker``.

Every process runs in its own process group (so a SIGKILL of the group takes
the Celery pool children with it) and is stopped in the fixture teardown, with
SIGKILL as the fallback. Logs go to files in ``tmp_path`` and are printed when
a test fails. Measured wall times are collected and printed in the terminal
summary.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from cli.commands import SERVE_GRACEFUL_SHUTDOWN_S

TIMINGS: list[str] = []
TO2CAD = [sys.executable, "-m", "cli.main"]
#: ``to2cad serve`` must be gone this soon after SIGTERM (the embedded and browser
#: fixtures fail otherwise): uvicorn's graceful shutdown, which the worker's grace
#: period overlaps, plus margin for a loaded machine. It took 7-20 s after a job.
SERVE_STOP_BOUND_S = SERVE_GRACEFUL_SHUTDOWN_S + 3.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def service_env(**to2cad: str) -> dict[str, str]:
    """The current environment without any TO2CAD_* variable, plus ``to2cad`` (upper-cased)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("TO2CAD_")}
    env.update({f"TO2CAD_{k.upper()}": str(v) for k, v in to2cad.items()})
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class Service:
    name: str
    args: list[str]
    env: dict[str, str]
    log_path: Path
    process: subprocess.Popen[bytes] | None = None

    def start(self) -> Service:
        log = open(self.log_path, "ab")
        self.process = subprocess.Popen(self.args, env=self.env, stdout=log, stderr=log,
                                        stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        return self

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def kill_group(self) -> None:
        """SIGKILL the whole process group (the Celery main process and its pool)."""
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        assert self.process is not None
        self.process.wait(timeout=10)

    def stop(self, timeout_s: float = 20.0, *, must_exit_within_s: float | None = None) -> None:
        """SIGTERM the group, SIGKILL whatever is left after ``timeout_s``.

        With ``must_exit_within_s``, raise (after the cleanup) if the process took
        longer than that to exit, or if it left a live process in its group.
        """
        if self.process is None:
            return
        took_s = 0.0
        if self.process.poll() is None:
            started = time.monotonic()
            try:
                os.killpg(self.pid, signal.SIGTERM)
                self.process.wait(timeout=timeout_s)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass
            took_s = time.monotonic() - started
        checked = must_exit_within_s is not None and self.process.poll() is not None
        left = live_group_members(self.pid) if checked else []
        try:  # whatever is left in the group (pool children, the embedded worker)
            os.killpg(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if self.process.poll() is None:
            self.process.wait(timeout=10)
        if must_exit_within_s is not None:
            assert took_s <= must_exit_within_s, (
                f"{self.name} took {took_s:.1f} s to exit after SIGTERM (bound "
                f"{must_exit_within_s} s):\n{self.log_tail()}")
            assert not left, f"{self.name} exited and left {left} running in its group"

    def log_tail(self, n: int = 60) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except FileNotFoundError:
            return ""
        return "\n".join(lines[-n:])


@dataclass
class Stack:
    """An API server plus worker processes sharing one environment."""

    tmp_path: Path
    env: dict[str, str]
    api_args: list[str]
    port: int = field(default_factory=free_port)
    api: Service | None = None
    workers: list[Service] = field(default_factory=list)
    #: the teardown fails if the API process takes longer to exit after SIGTERM
    api_must_exit_within_s: float | None = None

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start_api(self, timeout_s: float = 60.0) -> None:
        args = [*self.api_args, "--host", "127.0.0.1", "--port", str(self.port)]
        self.api = Service("api", args, self.env, self.tmp_path / "api.log").start()
        wait_ready(self.base_url, self.api, timeout_s)

    def start_worker(self, env: dict[str, str] | None = None) -> Service:
        """A worker process (``env``: its own environment instead of the stack's)."""
        n = len(self.workers)
        args = [*TO2CAD, "worker", "--concurrency", "1", "--loglevel", "INFO",
                "--hostname", f"w{n}-{uuid.uuid4().hex[:6]}@%h"]
        worker = Service(f"worker{n}", args, env or self.env,
                         self.tmp_path / f"worker{n}.log").start()
        self.workers.append(worker)
        return worker

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base_url, timeout=60)

    def stop(self) -> None:
        for worker in self.workers:
            worker.stop()
        if self.api is not None:
            self.api.stop(must_exit_within_s=self.api_must_exit_within_s)

    def logs(self) -> str:
        services = [s for s in [self.api, *self.workers] if s is not None]
        return "\n".join(f"----- {s.name} (pid {s.pid}) -----\n{s.log_tail()}" for s in services)


def live_group_members(pgid: int, grace_s: float = 1.0) -> list[int]:
    """Processes of group ``pgid`` still running (zombies aside) after up to ``grace_s``."""
    deadline = time.monotonic() + grace_s
    while True:
        members = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if int(fields[3]) == pgid and fields[0] not in ("Z", "X"):
                members.append(int(entry.name))
        if not members or time.monotonic() > deadline:
            return members
        time.sleep(0.05)


def wait_ready(base_url: str, service: Service, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not service.alive():
            raise RuntimeError(f"{service.name} exited:\n{service.log_tail()}")
        try:
            if httpx.get(f"{base_url}/readyz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    raise TimeoutError(f"{service.name} not ready after {timeout_s} s:\n{service.log_tail()}")


@pytest.fixture
def make_stack(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator:  # type: ignore[type-arg]
    stacks: list[Stack] = []

    def factory(env: dict[str, str], api_args: list[str]) -> Stack:
        stack = Stack(tmp_path / f"stack{len(stacks)}", env, api_args)
        stack.tmp_path.mkdir()
        stacks.append(stack)
        return stack

    yield factory
    failed = getattr(request.node, "rep_call", None)
    errors = []
    for stack in stacks:
        if failed is not None and failed.failed:
            print(stack.logs())
        try:
            stack.stop()
        except AssertionError as exc:  # stop the other stacks before failing
            errors.append(exc)
    if errors:
        raise errors[0]


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # type: ignore[no-untyped-def]
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)


def pytest_terminal_summary(terminalreporter) -> None:  # type: ignore[no-untyped-def]
    if TIMINGS:
        terminalreporter.section("to2cad measured wall times")
        for line in TIMINGS:
            terminalreporter.write_line(line)


@pytest.fixture
def fresh_postgres_url(postgres_admin_url: str) -> Iterator[str]:
    """A PostgreSQL database of this test alone (API keys must not leak into other tests)."""
    import psycopg

    name = f"to2cad_hard_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(postgres_admin_url, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield f"{postgres_admin_url.rsplit('/', 1)[0]}/{name}"
    with psycopg.connect(postgres_admin_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

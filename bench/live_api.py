"""A live ``to2cad api`` process for the service benchmarks (bench_upload, bench_status):
started on a free port with its own data folder, measured through /proc."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class LiveApi:
    """``to2cad api`` with ``TO2CAD_*`` = ``env`` (nothing else of the caller's TO2CAD_*)."""

    def __init__(self, data_dir: Path, *, wrapper: tuple[str, ...] = (),
                 ready_timeout_s: float = 60.0, **env: str) -> None:
        """``wrapper``: a command the API runs under (e.g. valgrind); ``env``: TO2CAD_*."""
        self.wrapper, self.ready_timeout_s = list(wrapper), ready_timeout_s
        self.port = free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("TO2CAD_")}
        self.env.update({f"TO2CAD_{k.upper()}": str(v) for k, v in env.items()})
        self.env.update(TO2CAD_DATA_DIR=str(data_dir), TO2CAD_LOG_LEVEL="WARNING",
                        PYTHONPATH=str(REPO))
        self.log = data_dir.parent / f"api-{self.port}.log"
        self.process: subprocess.Popen[bytes] | None = None

    def command(self, *args: str) -> str:
        """Run ``to2cad <args>`` in the API's environment; its stdout."""
        return subprocess.run([sys.executable, "-m", "cli.main", *args], env=self.env,
                              check=True, capture_output=True, text=True).stdout

    def start(self) -> LiveApi:
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen(
                [*self.wrapper, sys.executable, "-m", "cli.main", "api", "--host", "127.0.0.1",
                 "--port", str(self.port)], env=self.env, stdout=log, stderr=log,
                stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.base_url}/readyz", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.2)
        raise TimeoutError(f"API not ready: {self.log.read_text()[-2000:]}")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def status_kb(self, key: str) -> int:
        """A ``/proc/<pid>/status`` figure in kB (``VmRSS``, ``VmHWM``)."""
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith(f"{key}:"):
                return int(line.split()[1])
        raise KeyError(key)

    def reset_peak(self) -> None:
        """Make ``VmHWM`` start again from the current resident set."""
        Path(f"/proc/{self.pid}/clear_refs").write_text("5")

    def cpu_s(self) -> float:
        """User + system CPU seconds of the API process so far."""
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

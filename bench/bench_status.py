"""The status endpoint under polling (issue 17): API CPU per ``GET /v1/jobs/{id}`` and
the latency 200 pollers at 1 Hz see, against a live ``to2cad api`` in both modes.

Modes: embedded (SQLite ledger, filesystem broker) and distributed (PostgreSQL, a
database of the run alone, and Redis); both with an API key, so every GET checks the
key and counts it against the key's rate limit (set to 10^6 per minute here so that
it counts without refusing). No worker runs: the jobs stay queued.

* CPU per GET: user + system CPU of the API process over ``--gets`` GETs on one
  keep-alive connection (after 200 for warm-up), and the same for ``GET /healthz``
  (the server stack alone) for reference.
* Pollers: ``--pollers`` clients (asyncio streams, a keep-alive connection each, a
  minimal HTTP/1.1 client so that the client's own CPU stays small beside the API's)
  GET one of 20 jobs once a second for ``--seconds``, starting spread over the first
  second; latency of every answer, and every non-200 answer or exception counted as an
  error.

* ``--callgrind``: instead, the API runs under ``valgrind --tool=callgrind
  --instr-atstart=no``; instructions are counted over ``--callgrind-gets`` keep-alive
  GETs (after 50 for warm-up) of ``/healthz`` and of the status, per GET: a figure the
  machine's load does not change (callgrind counts instructions, not seconds).

Usage::

    python bench/bench_status.py [--modes embedded distributed] [--callgrind]
        [--out docs/benchmarks.md]

The tables go between ``<!-- bench:status -->`` and ``<!-- /bench:status -->`` and
between ``<!-- bench:status-instructions -->`` and its end mark.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import os
import platform
import random
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))
from live_api import LiveApi  # noqa: E402
from sections import put_section  # noqa: E402

BEGIN, END = "<!-- bench:status -->", "<!-- /bench:status -->"
IBEGIN, IEND = "<!-- bench:status-instructions -->", "<!-- /bench:status-instructions -->"
PG_ADMIN = os.environ.get("TO2CAD_TEST_PG_ADMIN_URL", "postgresql://postgres@127.0.0.1:5432/test")
REDIS = os.environ.get("TO2CAD_BENCH_REDIS_URL", "redis://127.0.0.1:6379/14")


def _box() -> bytes:
    from tests.integration.samples import box_stl

    return box_stl()


def cpu_per_get(api: LiveApi, path: str, headers: dict[str, str], n: int) -> float:
    with httpx.Client(base_url=api.base_url, headers=headers) as client:
        for _ in range(200):
            client.get(path)
        before = api.cpu_s()
        for _ in range(n):
            if client.get(path).status_code != 200:
                raise RuntimeError(f"GET {path} failed")
        return (api.cpu_s() - before) / n * 1000


class _Connection:
    """One keep-alive HTTP/1.1 connection of a poller: a GET is one write and a read of
    the head and the Content-Length body (httpx's client cost more CPU per request than
    the API's answer, on the same 2 cores)."""

    def __init__(self, host: str, port: int, headers: dict[str, str]) -> None:
        self.host, self.port = host, port
        self.extra = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def get(self, path: str) -> int:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        assert self.reader is not None
        self.writer.write(f"GET {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
                          f"{self.extra}\r\n".encode())
        head = (await self.reader.readuntil(b"\r\n\r\n")).decode("latin-1")
        status = int(head.split(" ", 2)[1])
        length = 0
        for line in head.split("\r\n")[1:]:
            name, _, value = line.partition(":")
            if name.strip().lower() == "content-length":
                length = int(value)
        await self.reader.readexactly(length)
        return status

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def _poller(connection: _Connection, path: str, end: float, latencies: list[float],
                  errors: list[str]) -> None:
    await asyncio.sleep(random.random())
    while time.monotonic() < end:
        started = time.monotonic()
        try:
            status = await asyncio.wait_for(connection.get(path), timeout=30)
            if status != 200:
                errors.append(str(status))
        except (TimeoutError, OSError, asyncio.IncompleteReadError) as exc:
            errors.append(type(exc).__name__)
            connection.close()
            connection.writer = None
        latencies.append(time.monotonic() - started)
        await asyncio.sleep(max(0.0, 1.0 - (time.monotonic() - started)))


async def _poll(base_url: str, headers: dict[str, str], job_ids: list[str], pollers: int,
                seconds: float) -> tuple[list[float], list[str]]:
    latencies: list[float] = []
    errors: list[str] = []
    host, port = base_url.removeprefix("http://").split(":")
    connections = [_Connection(host, int(port), headers) for _ in range(pollers)]
    end = time.monotonic() + seconds
    try:
        await asyncio.gather(*(_poller(c, f"/v1/jobs/{job_ids[i % len(job_ids)]}", end,
                                       latencies, errors) for i, c in enumerate(connections)))
    finally:
        for c in connections:
            c.close()
    return latencies, errors


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def instructions_per_get(api: LiveApi, path: str, headers: dict[str, str], n: int,
                         out_file: Path) -> float:
    """User-space instructions (millions) per keep-alive GET of ``path``, counted by the
    callgrind the API runs under (instrumentation on only around the ``n`` GETs)."""
    pid = str(api.pid)
    with httpx.Client(base_url=api.base_url, headers=headers, timeout=120) as client:
        for _ in range(50):
            client.get(path)
        subprocess.run(["callgrind_control", "-i", "on", pid], check=True, capture_output=True)
        subprocess.run(["callgrind_control", "-z", pid], check=True, capture_output=True)
        for _ in range(n):
            if client.get(path).status_code != 200:
                raise RuntimeError(f"GET {path} failed")
        subprocess.run(["callgrind_control", "-d", pid], check=True, capture_output=True)
        subprocess.run(["callgrind_control", "-i", "off", pid], check=True, capture_output=True)
    dumps = sorted(out_file.parent.glob(out_file.name + ".*"), key=lambda p: p.stat().st_mtime)
    for line in dumps[-1].read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1]) / n / 1e6
    raise RuntimeError(f"no totals in {dumps[-1]}")


def _api(mode: str, folder: Path, **kwargs: object) -> tuple[LiveApi, str | None]:
    env: dict[str, str] = {"rate_limit_requests": "1000000", "max_active_jobs_per_tenant": "0"}
    database = None
    if mode == "distributed":
        import psycopg

        database = f"to2cad_bench_{uuid.uuid4().hex[:10]}"
        with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{database}"')
        env.update(database_url=f"{PG_ADMIN.rsplit('/', 1)[0]}/{database}", broker_url=REDIS,
                   queue_name=f"bench-{database}")
    (folder / mode).mkdir(parents=True)
    return LiveApi(folder / mode / "data", **kwargs, **env), database  # type: ignore[arg-type]


def _drop(database: str | None) -> None:
    if database is not None:
        import psycopg

        with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')


def _jobs(api: LiveApi, n: int) -> tuple[dict[str, str], list[str]]:
    key = api.command("keys", "create", "--tenant", "bench").strip().splitlines()[-1]
    headers = {"X-API-Key": key}
    with httpx.Client(base_url=api.base_url, headers=headers, timeout=120) as client:
        job_ids = [client.post("/v1/jobs", files={"file": ("box.stl", _box())}).json()["id"]
                   for _ in range(n)]
    return headers, job_ids


def run_callgrind(mode: str, folder: Path, gets: int) -> dict:
    out_file = folder / f"callgrind-{mode}.out"
    api, database = _api(mode, folder, ready_timeout_s=900.0, wrapper=(
        "valgrind", "--tool=callgrind", "--instr-atstart=no",
        f"--callgrind-out-file={out_file}"))
    try:
        api.start()
        headers, job_ids = _jobs(api, 1)
        load = os.getloadavg()[0]
        healthz = instructions_per_get(api, "/healthz", headers, gets, out_file)
        status = instructions_per_get(api, f"/v1/jobs/{job_ids[0]}", headers, gets, out_file)
        return {"mode": mode, "load": load, "healthz_m": healthz, "status_m": status}
    finally:
        api.stop()
        _drop(database)


def run_mode(mode: str, folder: Path, gets: int, pollers: int, seconds: float) -> dict:
    api, database = _api(mode, folder)
    try:
        api.start()
        headers, job_ids = _jobs(api, 20)
        load = os.getloadavg()[0]
        healthz = cpu_per_get(api, "/healthz", headers, gets)
        status = cpu_per_get(api, f"/v1/jobs/{job_ids[0]}", headers, gets)
        before = api.cpu_s()
        latencies, errors = asyncio.run(_poll(api.base_url, headers, job_ids, pollers, seconds))
        poll_cpu = (api.cpu_s() - before) / max(len(latencies), 1) * 1000
        return {"mode": mode, "load": load, "healthz_ms": healthz, "status_ms": status,
                "requests": len(latencies), "errors": len(errors),
                "p50_ms": _percentile(latencies, 0.5) * 1000,
                "p99_ms": _percentile(latencies, 0.99) * 1000,
                "max_ms": max(latencies) * 1000, "poll_cpu_ms": poll_cpu,
                "load_after": os.getloadavg()[0]}
    finally:
        api.stop()
        _drop(database)


def table(rows: list[dict], pollers: int, seconds: float) -> str:
    out = [f"| mode | load (start → end) | CPU per GET /healthz ms | CPU per GET /v1/jobs/{{id}} "
           f"ms | {pollers} pollers × {seconds:.0f} s: requests | errors | p50 ms | p99 ms | "
           "max ms | CPU per polled GET ms |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['mode']} | {r['load']:.2f} → {r['load_after']:.2f} | "
                   f"{r['healthz_ms']:.2f} | {r['status_ms']:.2f} | {r['requests']} | "
                   f"{r['errors']} | {r['p50_ms']:.1f} | {r['p99_ms']:.1f} | {r['max_ms']:.1f} | "
                   f"{r['poll_cpu_ms']:.2f} |")
    return "\n".join(out) + "\n"


def write_instructions(out: Path, rows: list[dict], gets: int) -> None:
    lines = ["| mode | load | M instructions per GET /healthz | M instructions per GET "
             "/v1/jobs/{id} |", "|---|---|---|---|"]
    lines += [f"| {r['mode']} | {r['load']:.2f} | {r['healthz_m']:.2f} | {r['status_m']:.2f} |"
              for r in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    when = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    put_section(out, IBEGIN, IEND, (
        f"## Status endpoint by instruction count (bench/bench_status.py --callgrind, {when}, "
        f"{platform.machine()})\n\n"
        "The API under `valgrind --tool=callgrind --instr-atstart=no`, a key, rate-limit "
        f"counting; user-space instructions per keep-alive GET over {gets} GETs after 50 for "
        "warm-up, which the machine's load does not change. /healthz is a sync route (a "
        "thread hop and FastAPI serialising a dict).\n\n" + text))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", nargs="*", default=["embedded", "distributed"],
                    choices=["embedded", "distributed"])
    ap.add_argument("--gets", type=int, default=2000)
    ap.add_argument("--pollers", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--callgrind", action="store_true",
                    help="count instructions per GET under callgrind instead")
    ap.add_argument("--callgrind-gets", type=int, default=100)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "benchmarks.md")
    args = ap.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="bench-status-"))
    if args.callgrind:
        try:
            rows = [run_callgrind(m, folder, args.callgrind_gets) for m in args.modes]
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        write_instructions(args.out, rows, args.callgrind_gets)
        return 0
    try:
        rows = [run_mode(m, folder, args.gets, args.pollers, args.seconds) for m in args.modes]
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    text = table(rows, args.pollers, args.seconds)
    print(text)
    when = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    put_section(args.out, BEGIN, END, (
        f"## Status endpoint (bench/bench_status.py, {when}, {platform.machine()}, "
        f"{os.cpu_count()} cores)\n\n"
        "A live `to2cad api` with an API key (every GET checks the key and counts it "
        "against the key's rate limit), log level WARNING (no access log); "
        "'CPU per GET' = user + system CPU of the API "
        f"process over {args.gets} keep-alive GETs; the pollers each GET one of 20 queued "
        "jobs once a second on their own connection (the client runs on the same 2 cores). "
        "Issue 17 target: ≤ 1.5 ms per GET, p99 ≤ 50 ms with no errors (before: 6-8 ms, "
        "10.7 ms distributed with a key; p99 11-22 s). 'load' = 1-minute load average.\n\n"
        + text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

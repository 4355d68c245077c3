"""Fault injection against live processes (PostgreSQL + Redis): no job is ever lost.

Short limits keep each test in seconds: a box job takes about two seconds, the
heartbeat goes stale after a few, the watchdog sweeps every second.
"""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.integration.conftest import TIMINGS, TO2CAD, Stack, service_env
from tests.integration.flows import TERMINAL, poll, submit
from tests.integration.hardening import PrivateRedis
from tests.integration.samples import box_stl

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FAST = {"task_soft_time_limit_s": "20", "task_hard_time_limit_s": "25",
        "broker_visibility_timeout_s": "30", "heartbeat_interval_s": "0.5",
        "heartbeat_timeout_s": "4", "watchdog_interval_s": "1"}
#: jobs lost and 5xx answers seen by the fault tests of this run (docs/reliability.md)
FIGURES: dict[str, Any] = {}


def _stack(make_stack, tmp_path: Path, database_url: str, broker_url: str,  # type: ignore[no-untyped-def]
           **extra: str) -> Stack:
    env = service_env(data_dir=str(tmp_path / "data"), database_url=database_url,
                      broker_url=broker_url, queue_name=f"to2cad-fault-{uuid.uuid4().hex[:8]}",
                      **{**FAST, **extra})
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    return stack


def _wait_running(client: httpx.Client, job_id: str, timeout_s: float = 60) -> dict[str, Any]:
    """Poll fast until the job is running a pipeline stage."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] == "running" and job["progress"]["stage"] not in (None, "ingest"):
            return job  # type: ignore[no-any-return]
        assert job["status"] in ("queued", "running"), job
        time.sleep(0.05)
    raise TimeoutError(f"job {job_id} did not start")


def test_sigkilled_worker_ten_times_every_job_redelivered_and_succeeds(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url)
    worker = stack.start_worker()
    t0 = time.perf_counter()
    recoveries = []
    with stack.client() as client:
        for _ in range(10):
            job = submit(client, box_stl())
            running = _wait_running(client, job["id"])
            worker.kill_group()  # SIGKILL of the main process and the pool child, mid-job
            t_kill = time.perf_counter()
            worker = stack.start_worker()
            done = poll(client, job["id"], timeout_s=60)
            recoveries.append(time.perf_counter() - t_kill)
            assert done["status"] == "succeeded", done
            assert done["attempts"] >= 2 and done["worker"] != running["worker"]
            names = [a["name"] for a in done["artifacts"]]
            assert len(names) == len(set(names)) and "model.step" in names
    FIGURES["sigkill"] = {"kills": 10, "lost": 0}
    TIMINGS.append(f"SIGKILL x10 mid-job: all 10 succeeded; {time.perf_counter() - t0:.0f} s "
                   f"total, recovery {min(recoveries):.1f}-{max(recoveries):.1f} s per kill")


def test_redis_restarted_during_a_batch_every_job_ends_terminal(
        make_stack, tmp_path: Path, postgres_url: str) -> None:
    redis = PrivateRedis(tmp_path / "redis")
    redis.start()
    try:
        stack = _stack(make_stack, tmp_path, postgres_url, redis.url, watchdog_max_requeues="5")
        stack.start_worker()
        with stack.client() as client:
            ids = [submit(client, box_stl())["id"] for _ in range(6)]
            _wait_running(client, ids[0])
            redis.kill()  # no persistence: every queued message is gone
            time.sleep(2)
            redis.start()
            t_restart = time.perf_counter()
            deadline = time.monotonic() + 120
            jobs: list[dict[str, Any]] = []
            while time.monotonic() < deadline:
                jobs = [client.get(f"/v1/jobs/{i}").json() for i in ids]
                if all(j["status"] in TERMINAL for j in jobs):
                    break
                time.sleep(0.5)
        states = [j["status"] for j in jobs]
        assert all(s in TERMINAL for s in states), states
        assert states == ["succeeded"] * 6, [(j["status"], j["error"]) for j in jobs]
        FIGURES["redis_restart"] = {"jobs": 6, "lost": 0}
        TIMINGS.append(f"Redis SIGKILLed + restarted (no persistence) with 6 jobs in flight: "
                       f"all succeeded {time.perf_counter() - t_restart:.0f} s after the restart "
                       f"({sum(j['attempts'] for j in jobs)} attempts in all)")
    finally:
        redis.kill()


def test_watchdog_fails_a_job_whose_worker_stopped_responding(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url, watchdog_max_requeues="0")
    worker = stack.start_worker()
    with stack.client() as client:
        job = submit(client, box_stl())
        _wait_running(client, job["id"])
        os.killpg(worker.pid, signal.SIGSTOP)  # frozen: no heartbeat, no progress
        t_stop = time.perf_counter()
        try:
            failed = poll(client, job["id"], {"failed"}, timeout_s=30)
        finally:
            os.killpg(worker.pid, signal.SIGCONT)
        assert failed["error"]["code"] == "heartbeat_lost", failed
        waited = time.perf_counter() - t_stop
        time.sleep(3)  # the thawed task sees the job failed and stops
        assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "failed"
        assert worker.alive()
        box = submit(client, box_stl())
        assert poll(client, box["id"], timeout_s=60)["status"] == "succeeded"
    TIMINGS.append(f"watchdog: frozen worker's job failed heartbeat_lost {waited:.1f} s after "
                   f"SIGSTOP (heartbeat timeout {FAST['heartbeat_timeout_s']} s)")


def test_memory_ceiling_fails_the_job_and_the_worker_survives(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    # Below what a pool process already maps: the first allocation of the task fails.
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url, task_memory_limit_mb="256")
    worker = stack.start_worker()
    with stack.client() as client:
        first = poll(client, submit(client, box_stl())["id"], {"failed"}, timeout_s=60)
        assert first["error"]["code"] == "memory_limit_exceeded", first
        second = poll(client, submit(client, box_stl())["id"], {"failed"}, timeout_s=60)
        assert second["error"]["code"] == "memory_limit_exceeded", second
    assert worker.alive()
    assert first["worker"] == second["worker"]  # the same pool process served both
    assert first["attempts"] == second["attempts"] == 1


def test_failed_artifact_write_fails_the_job_and_leaves_no_partial_artifact(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    # No retries: with them the cleaned-up folder lets the next attempt succeed, which
    # is right for a transient fault (disk freed) but not what this test pins.
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url, task_max_retries="0")
    with stack.client() as client:
        job = submit(client, box_stl())
        # A directory where report.json must go: every other artifact is written first,
        # then os.replace onto it fails (EISDIR), as a full or read-only disk would.
        obstacle = tmp_path / "data" / "jobs" / job["id"] / "artifacts" / "report.json"
        obstacle.mkdir(parents=True)
        (obstacle / "keep").write_text("x")
        worker = stack.start_worker()
        failed = poll(client, job["id"], {"failed"}, timeout_s=60)
        assert failed["error"]["code"] == "artifact_write_failed", failed
        assert failed["artifacts"] == []
        r = client.get(f"/v1/jobs/{job['id']}/artifacts/model.step")
        assert r.status_code == 404 and r.json()["error"]["code"] == "artifact_not_found"
        folder = tmp_path / "data" / "jobs" / job["id"] / "artifacts"
        assert not folder.exists() or not any(p.name.endswith(".step")
                                              for p in folder.rglob("*"))
        assert worker.alive()

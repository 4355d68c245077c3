"""Distributed mode: ``to2cad api`` + ``to2cad worker`` processes on PostgreSQL and Redis.

Each test gets a fresh data directory and its own queue name on the session's
Redis database (flushed before and after) and shares the session's fresh
PostgreSQL database.
"""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

import pytest

from tests.integration.conftest import TIMINGS, TO2CAD, Stack, service_env
from tests.integration.flows import end_to_end, poll, submit, wait_stopped
from tests.integration.samples import box_stl

pytestmark = pytest.mark.integration

#: Generous: the knuckle takes ~20 s on an idle machine and 50-100 s on two loaded cores
#: (a 50 s soft limit failed these tests at load 7). Re-delivery after a SIGKILL does not
#: wait for the visibility timeout: the watchdog re-queues a running job whose heartbeat
#: is older than the heartbeat timeout (30 s) whatever the queue holds.
LIMITS = {"task_soft_time_limit_s": "300", "task_hard_time_limit_s": "320",
          "broker_visibility_timeout_s": "400", "heartbeat_timeout_s": "30"}
#: the fault-injection hook of tests/integration/test_faults.py (a test-only sitecustomize)
FAULT_INJECTION = Path(__file__).parent / "faultinject"


def _stack(make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> Stack:  # type: ignore[no-untyped-def]
    env = service_env(data_dir=str(tmp_path / "data"), database_url=postgres_url,
                      broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}",
                      **LIMITS)
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    return stack


def test_end_to_end_on_postgres_and_redis(make_stack, tmp_path: Path, postgres_url: str,
                                          redis_url: str, knuckle_stl: Path) -> None:
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url)
    stack.start_worker()
    result = end_to_end(stack.base_url, knuckle_stl, tmp_path, params={})  # server defaults
    assert not (tmp_path / "data" / "to2cad.sqlite3").exists()  # the ledger is PostgreSQL
    sizes = ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(result["sizes"].items()))
    report = result["report"]
    TIMINGS.append(
        f"distributed (api + worker, PostgreSQL + Redis) {knuckle_stl.name}: "
        f"{result['wall_s']:.1f} s wall upload->downloads; STEP faces {report.get('n_faces')}, "
        f"valid_solid {report.get('valid_solid')}; {sizes}")


def test_sigkilled_worker_job_is_redelivered_and_succeeds(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str, knuckle_stl: Path) -> None:
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url)
    first = stack.start_worker()
    t0 = time.perf_counter()
    with stack.client() as client:
        job = submit(client, knuckle_stl)
        running = poll(client, job["id"], timeout_s=90,
                       condition=lambda j: j["progress"]["stage"] in ("reconstruct", "export"))
        assert running["status"] == "running" and running["attempts"] == 1
        first.kill_group()  # SIGKILL: the main process and the pool child, mid-job
        time.sleep(1)
        assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "running"
        stack.start_worker()
        done = poll(client, job["id"], timeout_s=600)
    assert done["status"] == "succeeded", done
    assert done["attempts"] == 2 and done["worker"] != running["worker"]
    names = [a["name"] for a in done["artifacts"]]
    assert len(names) == len(set(names)) and "model.step" in names
    TIMINGS.append(f"re-delivery after SIGKILL (visibility timeout "
                   f"{LIMITS['broker_visibility_timeout_s']} s): "
                   f"{time.perf_counter() - t0:.1f} s from upload to succeeded")


def test_cancel_really_stops_the_running_task(make_stack, tmp_path: Path, postgres_url: str,
                                              redis_url: str, knuckle_stl: Path) -> None:
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url)
    worker = stack.start_worker()
    with stack.client() as client:
        job = submit(client, knuckle_stl)
        running = poll(client, job["id"], timeout_s=90,
                       condition=lambda j: j["progress"]["stage"] == "reconstruct")
        child_pid = int(running["worker"].rsplit(":", 1)[1])
        r = client.delete(f"/v1/jobs/{job['id']}")
        t_cancel = time.perf_counter()
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        how = wait_stopped(worker.log_path, child_pid, job["id"])
        TIMINGS.append(f"cancel of a running job (distributed, stage reconstruct): {how} "
                       f"{time.perf_counter() - t_cancel:.1f} s after DELETE")
        after = client.get(f"/v1/jobs/{job['id']}").json()
        assert after["status"] == "cancelled" and after["artifacts"] == []
        assert worker.alive()  # the worker survives and takes the next job
        box = submit(client, box_stl())
        assert poll(client, box["id"], timeout_s=120)["status"] == "succeeded"
        time.sleep(1)
        assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "cancelled"
        # a finished job is deleted with its artifacts
        assert client.delete(f"/v1/jobs/{box['id']}").status_code == 204
        assert client.get(f"/v1/jobs/{box['id']}").status_code == 404
    assert not (tmp_path / "data" / "jobs" / box["id"]).exists()



def test_time_limit_fails_the_job_and_the_worker_survives(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    """A job over the soft limit fails time_limit_exceeded and the same worker runs the
    next one. The first job hangs in ingest by the test-only hook (deterministic: a
    corpus job against a tight limit raced the machine's load), the second is a box
    (a few seconds idle, 20-40 s on two loaded cores) well within 60 s."""
    flag = tmp_path / "hang-flag"
    flag.touch()
    env = service_env(data_dir=str(tmp_path / "data"), database_url=postgres_url,
                      broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}",
                      task_soft_time_limit_s="60", task_hard_time_limit_s="65",
                      broker_visibility_timeout_s="120")
    env.update(FAULT_HANG_AT="ingest", FAULT_HANG_FLAG=str(flag), FAULT_IGNORE_SIGTERM="0",
               PYTHONPATH=os.pathsep.join([str(FAULT_INJECTION), env.get("PYTHONPATH", "")]))
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    worker = stack.start_worker()
    with stack.client() as client:
        job = poll(client, submit(client, box_stl())["id"], {"failed"}, timeout_s=240)
        assert job["error"]["code"] == "time_limit_exceeded", job
        assert not flag.exists()  # it was the hook's hang that ran over the limit
        assert worker.alive()
        box = submit(client, box_stl())
        assert poll(client, box["id"], timeout_s=240)["status"] == "succeeded"

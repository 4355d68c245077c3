"""Distributed mode: ``to2cad api`` + ``to2cad worker`` processes on PostgreSQL and Redis.

Each test gets a fresh data directory and its own queue name on the session's
Redis database (flushed before and after) and shares the session's fresh
PostgreSQL database.
"""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import pytest

from tests.integration.conftest import TIMINGS, TO2CAD, Stack, service_env
from tests.integration.flows import end_to_end, poll, submit, wait_stopped
from tests.integration.samples import box_stl

pytestmark = pytest.mark.integration

#: Short enough for the re-delivery test to finish in about two minutes, long
#: enough for the knuckle (~20 s on two busy cores) to finish within the soft limit.
LIMITS = {"task_soft_time_limit_s": "50", "task_hard_time_limit_s": "55",
          "broker_visibility_timeout_s": "60"}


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
        done = poll(client, job["id"], timeout_s=150)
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
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str, knuckle_stl: Path) -> None:
    env = service_env(data_dir=str(tmp_path / "data"), database_url=postgres_url,
                      broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}",
                      task_soft_time_limit_s="12", task_hard_time_limit_s="15",
                      broker_visibility_timeout_s="30")
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    worker = stack.start_worker()
    with stack.client() as client:
        job = poll(client, submit(client, knuckle_stl)["id"], {"failed"}, timeout_s=60)
        assert job["error"]["code"] == "time_limit_exceeded", job
        assert worker.alive()
        box = submit(client, box_stl())  # a few seconds: well within the limit
        assert poll(client, box["id"], timeout_s=60)["status"] == "succeeded"

"""Fault injection against live processes (PostgreSQL + Redis): no job is ever lost,
no worker is held hostage.

Short limits keep each test in seconds: a box job takes about two seconds, the
heartbeat goes stale after a few, the watchdog sweeps every second. A hang inside a
stage is injected through tests/integration/faultinject (a ``sitecustomize`` put
first on the worker's PYTHONPATH: nothing in the service knows of it).
"""

from __future__ import annotations

import os
import signal
import statistics
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.integration.conftest import TIMINGS, TO2CAD, Stack, service_env
from tests.integration.flows import TERMINAL, pid_alive, poll, submit
from tests.integration.hardening import PrivateRedis
from tests.integration.samples import box_stl, tetrahedron_stl

pytestmark = [pytest.mark.integration, pytest.mark.slow]

# The time limits only bound a test that went wrong: a box job takes seconds, but a
# fresh pool process's first one took over 20 s on 2 cores at load 5-6.
FAST = {"task_soft_time_limit_s": "90", "task_hard_time_limit_s": "100",
        "broker_visibility_timeout_s": "120", "heartbeat_interval_s": "0.5",
        "heartbeat_timeout_s": "4", "watchdog_interval_s": "1"}
#: jobs lost and 5xx answers seen by the fault tests of this run (docs/reliability.md)
FIGURES: dict[str, Any] = {}
#: rounds of the SIGKILL test and jobs of the Redis restart test: 5 in the suite (each
#: SIGKILL round starts a worker, ~11 s of CPU); docs/reliability.md's figures are of
#: ``TO2CAD_FAULT_ROUNDS=20 pytest tests/integration/test_faults.py``
ROUNDS = int(os.environ.get("TO2CAD_FAULT_ROUNDS", "5"))


FAULT_INJECTION = Path(__file__).parent / "faultinject"


def _stack(make_stack, tmp_path: Path, database_url: str, broker_url: str,  # type: ignore[no-untyped-def]
           *, hang_at: str | None = None, ignore_sigterm: bool = False, **extra: str) -> Stack:
    """API (+ the workers a test starts) on a queue of its own; with ``hang_at``, the
    first pipeline run reaching a progress label with that prefix hangs there (once:
    the flag file ``tmp_path/hang-flag`` is consumed)."""
    env = service_env(data_dir=str(tmp_path / "data"), database_url=database_url,
                      broker_url=broker_url, queue_name=f"to2cad-fault-{uuid.uuid4().hex[:8]}",
                      **{**FAST, **extra})
    if hang_at is not None:
        flag = tmp_path / "hang-flag"
        flag.touch()
        env.update(FAULT_HANG_AT=hang_at, FAULT_HANG_FLAG=str(flag),
                   FAULT_IGNORE_SIGTERM="1" if ignore_sigterm else "0",
                   PYTHONPATH=os.pathsep.join([str(FAULT_INJECTION),
                                               env.get("PYTHONPATH", "")]))
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    return stack


def _pool_pid(job: dict[str, Any]) -> int:
    """The pool process running ``job`` (its ledger ``worker`` is ``host:pid``)."""
    return int(job["worker"].rsplit(":", 1)[1])


def _wait_gone(pid: int, timeout_s: float) -> float | None:
    """Seconds until ``pid`` is gone, or None after ``timeout_s``."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        if not pid_alive(pid):
            return time.perf_counter() - t0
        time.sleep(0.05)
    return None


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


def test_sigkilled_worker_in_every_round_every_job_recovered_and_succeeds(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    # Two workers: the one running the job is SIGKILLed (main process and pool child),
    # the other takes the job over once the watchdog re-queued it, and a fresh worker
    # replaces the dead one for the next round (so no round waits for a worker start).
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url)
    workers = [stack.start_worker(), stack.start_worker()]
    t0 = time.perf_counter()
    requeued_s, recovered_s = [], []
    with stack.client() as client:
        for _ in range(ROUNDS):
            job = submit(client, box_stl())
            running = _wait_running(client, job["id"], timeout_s=120)
            victim = next(w for w in workers if _pool_pid(running) in _group(w.pid))
            victim.kill_group()  # SIGKILL of the main process and the pool child, mid-job
            t_kill = time.perf_counter()
            workers = [w for w in workers if w is not victim] + [stack.start_worker()]
            poll(client, job["id"], timeout_s=60,
                 condition=lambda j: j["status"] == "queued" or j["attempts"] >= 2)
            requeued_s.append(time.perf_counter() - t_kill)
            done = poll(client, job["id"], timeout_s=120)
            recovered_s.append(time.perf_counter() - t_kill)
            assert done["status"] == "succeeded", done
            assert done["attempts"] == 2 and done["worker"] != running["worker"], done
            names = [a["name"] for a in done["artifacts"]]
            assert len(names) == len(set(names)) and "model.step" in names
    # Re-queued within twice the heartbeat timeout is the watchdog's rule (unit-tested
    # in tests/unit/jobs/test_watchdog.py; the measured figures in docs/reliability.md);
    # here a bound that only a broken watchdog, not a loaded machine, exceeds.
    assert max(requeued_s) <= 6 * float(FAST["heartbeat_timeout_s"]), requeued_s
    FIGURES["sigkill"] = {"kills": ROUNDS, "lost": 0, "requeued_s": requeued_s,
                          "recovered_s": recovered_s}
    TIMINGS.append(
        f"SIGKILL x{ROUNDS} mid-job: all {ROUNDS} succeeded; "
        f"{time.perf_counter() - t0:.0f} s in all; "
        f"kill -> re-queued median {statistics.median(requeued_s):.1f} s, max "
        f"{max(requeued_s):.1f} s; kill -> succeeded median "
        f"{statistics.median(recovered_s):.1f} s, max {max(recovered_s):.1f} s "
        f"(heartbeat timeout {FAST['heartbeat_timeout_s']} s)")


def _group(pgid: int) -> set[int]:
    """Pids of the live processes of process group ``pgid``."""
    from tests.integration.conftest import live_group_members

    return set(live_group_members(pgid, grace_s=0.0))


def test_redis_restarted_with_jobs_queued_every_job_ends_terminal(
        make_stack, tmp_path: Path, postgres_url: str) -> None:
    redis = PrivateRedis(tmp_path / "redis")
    redis.start()
    try:
        stack = _stack(make_stack, tmp_path, postgres_url, redis.url, watchdog_max_requeues="5")
        stack.start_worker()
        stack.start_worker()  # two: 20 jobs take minutes when the cores are shared
        with stack.client() as client:
            ids = [submit(client, box_stl())["id"] for _ in range(ROUNDS)]
            _wait_running(client, ids[0], timeout_s=120)
            redis.kill()  # no persistence: every queued message is gone
            time.sleep(2)
            redis.start()
            t_restart = time.perf_counter()
            deadline = time.monotonic() + 900  # a box job took 20 s at load 7
            jobs: list[dict[str, Any]] = []
            while time.monotonic() < deadline:
                jobs = [client.get(f"/v1/jobs/{i}").json() for i in ids]
                if all(j["status"] in TERMINAL for j in jobs):
                    break
                time.sleep(0.5)
            all_done_s = time.perf_counter() - t_restart
        states = [j["status"] for j in jobs]
        assert all(s in TERMINAL for s in states), states
        assert states == ["succeeded"] * ROUNDS, [(j["status"], j["error"]) for j in jobs]
        FIGURES["redis_restart"] = {"jobs": ROUNDS, "lost": 0, "all_terminal_s": all_done_s}
        TIMINGS.append(f"Redis SIGKILLed + restarted (no persistence) with {ROUNDS} jobs "
                       f"queued: all {ROUNDS} succeeded {all_done_s:.0f} s after the restart "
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


def test_stuck_stage_fails_stage_timeout_a_cancel_kills_it_and_the_worker_survives(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    # Twice the same injected hang at "prepare", SIGTERM ignored (as a process stuck in
    # a C extension may): first it outlives its stage's budget, then it is cancelled.
    # Each time the supervisor's SIGKILL after the grace is what frees the worker.
    grace_s = 2.0
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url, hang_at="prepare",
                   ignore_sigterm=True, stage_timeouts_s='{"prepare": 8}',
                   cancel_grace_s=str(grace_s))
    worker = stack.start_worker()
    with stack.client() as client:
        job = submit(client, box_stl())
        running = poll(client, job["id"], timeout_s=120,
                       condition=lambda j: j["progress"]["stage"] == "prepare")
        t_hang = time.perf_counter()
        failed = poll(client, job["id"], {"failed"}, timeout_s=60)
        failed_after_s = time.perf_counter() - t_hang
        assert failed["error"]["code"] == "stage_timeout", failed
        assert "prepare stage" in failed["error"]["message"]
        timed_out_gone_s = _wait_gone(_pool_pid(running), timeout_s=30)
        assert timed_out_gone_s is not None, "the hung process outlived the SIGKILL"

        (tmp_path / "hang-flag").touch()  # the next run hangs again: cancel it this time
        stuck = submit(client, box_stl())
        hung = poll(client, stuck["id"], timeout_s=120,
                    condition=lambda j: j["progress"]["stage"] == "prepare")
        time.sleep(1.0)  # inside the hang, SIGTERM ignored
        assert not (tmp_path / "hang-flag").exists()
        child = _pool_pid(hung)
        assert child != _pool_pid(running)  # a fresh pool process replaced the killed one
        r = client.delete(f"/v1/jobs/{stuck['id']}")
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        cancelled_gone_s = _wait_gone(child, timeout_s=grace_s + 20.0)
        assert cancelled_gone_s is not None, f"pool process {child} still runs the cancelled job"

        assert worker.alive()
        nxt = poll(client, submit(client, box_stl())["id"], timeout_s=120)
        assert nxt["status"] == "succeeded", nxt
        time.sleep(1)
        assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "failed"
        after = client.get(f"/v1/jobs/{stuck['id']}").json()
        assert after["status"] == "cancelled" and after["artifacts"] == []
    log = worker.log_path.read_text(errors="replace")
    assert f"pool process {child} ignored SIGTERM" in log
    TIMINGS.append(f"stuck stage (SIGTERM ignored): failed stage_timeout {failed_after_s:.1f} s "
                   f"after its last report (budget 8 s), process gone {timed_out_gone_s:.1f} s "
                   f"later; cancelled: process gone {cancelled_gone_s:.1f} s after DELETE "
                   f"(grace {grace_s:g} s); the next job succeeded")


def test_tetrahedron_ends_through_a_worker(make_stack, tmp_path: Path, postgres_url: str,
                                           redis_url: str) -> None:
    # Issue 17 (F5): the 284-byte tetrahedron held a worker for over 13 minutes with the
    # server's default parameters (strategy auto).
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url,
                   task_soft_time_limit_s="300", task_hard_time_limit_s="320",
                   broker_visibility_timeout_s="400")
    worker = stack.start_worker()
    with stack.client() as client:
        t0 = time.perf_counter()  # from the upload: the pool process's first job
        done = poll(client, submit(client, tetrahedron_stl(), params={})["id"], timeout_s=240)
        took_s = time.perf_counter() - t0
    assert done["status"] in ("succeeded", "failed"), done
    if done["status"] == "failed":
        assert done["error"]["code"] and done["error"]["code"] != "internal_error", done
    assert took_s < 150.0, f"the tetrahedron took {took_s:.0f} s"  # it hung before
    assert worker.alive()
    FIGURES["tetrahedron"] = {"status": done["status"], "seconds": took_s}
    TIMINGS.append(f"the 284-byte tetrahedron through a worker (auto): {done['status']} in "
                   f"{took_s:.1f} s")


def test_frozen_attempt_is_requeued_while_others_wait_and_its_late_writes_are_fenced(
        make_stack, tmp_path: Path, postgres_url: str, redis_url: str) -> None:
    # Worker A freezes mid-job (SIGSTOP: no heartbeat, no progress) while other jobs wait
    # in the queue; the watchdog re-queues A's job anyway, worker B runs it again (attempt
    # 2) to the end. Thawed, A's attempt 1 must write nothing over attempt 2's outcome.
    stack = _stack(make_stack, tmp_path, postgres_url, redis_url, heartbeat_timeout_s="6")
    first = stack.start_worker()
    with stack.client() as client:
        job = submit(client, box_stl())
        running = _wait_running(client, job["id"], timeout_s=120)
        others = [submit(client, box_stl())["id"] for _ in range(2)]  # queued behind it
        os.killpg(first.pid, signal.SIGSTOP)
        t_stop = time.perf_counter()
        try:
            second = stack.start_worker()
            poll(client, job["id"], timeout_s=60,
                 condition=lambda j: j["status"] == "queued" or j["attempts"] >= 2)
            requeued_s = time.perf_counter() - t_stop
            done = poll(client, job["id"], timeout_s=180)
        finally:
            os.killpg(first.pid, signal.SIGCONT)
        assert done["status"] == "succeeded" and done["attempts"] == 2, done
        assert done["worker"] != running["worker"]
        time.sleep(6)  # the thawed attempt 1 runs on, sees it lost the job, stops
        after = client.get(f"/v1/jobs/{job['id']}").json()
        assert (after["status"], after["attempts"], after["worker"]) == \
            ("succeeded", 2, done["worker"])
        assert [a["sha256"] for a in after["artifacts"]] == \
            [a["sha256"] for a in done["artifacts"]]
        for other in others:
            assert poll(client, other, timeout_s=180)["status"] == "succeeded"
    assert requeued_s <= 2 * 6.0, f"re-queued {requeued_s:.1f} s after the freeze"
    assert first.alive() and second.alive()
    TIMINGS.append(f"frozen worker, 2 jobs queued behind: re-queued {requeued_s:.1f} s after "
                   f"SIGSTOP (heartbeat timeout 6 s), attempt 2 succeeded, the thawed "
                   f"attempt 1 overwrote nothing")

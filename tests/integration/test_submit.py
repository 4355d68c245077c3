"""``to2cad submit`` against live servers: waits, downloads, and retries safely."""

from __future__ import annotations

import hashlib
import json
import subprocess
import threading
import time
import uuid
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import TO2CAD, Stack, service_env
from tests.integration.hardening import create_key
from tests.integration.samples import bad_inputs, box_stl

pytestmark = pytest.mark.integration
EXPECTED = {"model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.vtu", "report.json"}


def _submit(*args: str, timeout_s: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*TO2CAD, "submit", *args], capture_output=True, text=True,
                          timeout=timeout_s, env=service_env())


def test_submit_waits_and_downloads_every_artifact(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    env = service_env(data_dir=str(tmp_path / "data"), database_url=fresh_postgres_url,
                      broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}")
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    stack.start_worker()
    key = create_key(env, "solver")
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    out = tmp_path / "out"
    proc = _submit(str(model), "--server", stack.base_url, "--key", key, "--params",
                   json.dumps({"target_faces": 500}), "--wait", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    job_id = lines[0]
    job = httpx.get(f"{stack.base_url}/v1/jobs/{job_id}", headers={"X-API-Key": key}).json()
    listed = {a["name"] for a in job["artifacts"]}
    assert {Path(p).name for p in lines[1:]} == listed == {p.name for p in out.iterdir()}
    assert listed >= EXPECTED
    assert job["params"]["target_faces"] == 500 and job["tenant"] == "solver"
    for artifact in job["artifacts"]:
        assert hashlib.sha256((out / artifact["name"]).read_bytes()).hexdigest() == \
            artifact["sha256"]

    bad = tmp_path / "bad.stl"
    bad.write_bytes(bad_inputs()["png"][0])
    proc = _submit(str(bad), "--server", stack.base_url, "--key", key)
    assert proc.returncode == 2 and "unsupported_format" in proc.stderr
    proc = _submit(str(model), "--server", stack.base_url, "--key", "t2c_wrong")
    assert proc.returncode == 2 and "invalid_api_key" in proc.stderr


def test_submit_retries_until_the_server_is_up_and_creates_one_job(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    env = service_env(data_dir=str(tmp_path / "data"), database_url=fresh_postgres_url,
                      broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}")
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_worker()
    model = tmp_path / "box.stl"
    model.write_bytes(box_stl())
    starter = threading.Timer(2.0, stack.start_api)  # the server comes up after the client
    starter.start()
    t0 = time.perf_counter()
    proc = _submit(str(model), "--server", stack.base_url, "--retries", "8", "--backoff", "0.5",
                   "--idempotency-key", "solver-run-1", "--wait")
    starter.join()
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "retrying" in proc.stderr and time.perf_counter() - t0 > 2.0
    job_id = proc.stdout.strip().splitlines()[0]
    again = _submit(str(model), "--server", stack.base_url, "--idempotency-key",
                    "solver-run-1")  # a retry of the whole script: the same job
    assert again.returncode == 0 and again.stdout.strip() == job_id
    assert httpx.get(f"{stack.base_url}/v1/jobs").json()["total"] == 1

"""Keys, tenants, shared rate limits and webhooks across live API and worker processes.

PostgreSQL (a database of each test alone, because keys switch authentication
on for the whole database) and the session's Redis.
"""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path

import httpx
import pytest

from jobs.settings import Settings
from tests.integration.conftest import TO2CAD, Stack, service_env
from tests.integration.flows import poll
from tests.integration.hardening import (
    WEBHOOK_SECRET,
    WebhookReceiver,
    create_key,
    keys_command,
)
from tests.integration.samples import box_stl

pytestmark = pytest.mark.integration


def _env(tmp_path: Path, database_url: str, redis_url: str, **extra: str) -> dict[str, str]:
    return service_env(data_dir=str(tmp_path / "data"), database_url=database_url,
                       broker_url=redis_url, queue_name=f"to2cad-test-{uuid.uuid4().hex[:8]}",
                       **extra)


def _post(base_url: str, key: str | None, **form: str) -> httpx.Response:
    headers = {"Authorization": f"Bearer {key}"} if key else {}
    return httpx.post(f"{base_url}/v1/jobs", files={"file": ("box.stl", box_stl())},
                      data=form or None, headers=headers, timeout=30)


def test_keys_tenants_and_rate_limit_across_two_api_processes(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    env = _env(tmp_path, fresh_postgres_url, redis_url, rate_limit_requests="14",
               rate_limit_window_s="300")
    one: Stack = make_stack(env, [*TO2CAD, "api"])
    two: Stack = make_stack(env, [*TO2CAD, "api"])
    one.start_api()
    two.start_api()
    assert httpx.get(f"{one.base_url}/v1/jobs").status_code == 200  # no key yet: open
    key_a = create_key(env, "acme")
    key_b = create_key(env, "globex")
    listing = keys_command(env, "list").stdout
    assert "acme" in listing and "globex" in listing
    assert key_a not in listing and key_a.split("_", 2)[2] not in listing
    r = httpx.get(f"{two.base_url}/v1/jobs")
    assert r.status_code == 401 and r.json()["error"]["code"] == "missing_api_key"

    job = _post(one.base_url, key_a).json()  # request 1 of key A
    hb = {"X-API-Key": key_b}
    for base in (one.base_url, two.base_url):
        for path in ("", "/artifacts", "/events", "/artifacts/model.step"):
            r = httpx.get(f"{base}/v1/jobs/{job['id']}{path}", headers=hb)
            assert r.status_code == 404 and r.json()["error"]["code"] == "job_not_found"
        assert httpx.delete(f"{base}/v1/jobs/{job['id']}", headers=hb).status_code == 404
        assert httpx.get(f"{base}/v1/jobs", headers=hb).json()["total"] == 0

    ha = {"X-API-Key": key_a}
    statuses = [httpx.get(f"{base}/v1/jobs", headers=ha).status_code
                for base in (two.base_url, one.base_url) * 7]  # requests 2..15 of key A
    assert statuses == [200] * 13 + [429], statuses
    limited = httpx.get(f"{two.base_url}/v1/jobs", headers=ha)
    assert limited.json()["error"]["code"] == "rate_limited"
    assert 1 <= int(limited.headers["retry-after"]) <= 300

    key_id = key_b.split("_")[1]
    keys_command(env, "revoke", key_id)
    # held on every API process once its cached record is older than key_cache_s (a
    # poll meanwhile would count against key B's rate limit: wait instead)
    time.sleep(Settings.model_fields["key_cache_s"].default + 0.5)
    r = httpx.get(f"{one.base_url}/v1/jobs", headers=hb)
    assert r.status_code == 403 and r.json()["error"]["code"] == "api_key_revoked"


def test_idempotency_key_across_two_api_processes(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    env = _env(tmp_path, fresh_postgres_url, redis_url)
    one: Stack = make_stack(env, [*TO2CAD, "api"])
    two: Stack = make_stack(env, [*TO2CAD, "api"])
    one.start_api()
    two.start_api()
    headers = {"Idempotency-Key": "solver-run-7"}
    files = {"file": ("box.stl", box_stl())}
    first = httpx.post(f"{one.base_url}/v1/jobs", files=files, headers=headers)
    again = httpx.post(f"{two.base_url}/v1/jobs", files=files, headers=headers)
    assert first.status_code == again.status_code == 202
    assert again.json()["id"] == first.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    other = httpx.post(f"{two.base_url}/v1/jobs", files=files, headers=headers,
                       data={"params": json.dumps({"target_faces": 100})})
    assert other.status_code == 409
    assert other.json()["error"]["code"] == "idempotency_key_reused"
    renamed = httpx.post(f"{one.base_url}/v1/jobs", files={"file": ("other.stl", box_stl())},
                         headers=headers)  # same bytes, other file name: not a replay (F9)
    assert renamed.status_code == 409
    assert renamed.json()["error"]["code"] == "idempotency_key_reused"
    assert httpx.get(f"{one.base_url}/v1/jobs").json()["total"] == 1


def test_webhooks_signed_retried_with_backoff_and_recorded(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    env = _env(tmp_path, fresh_postgres_url, redis_url, webhook_secret=WEBHOOK_SECRET,
               webhook_allow_private="1", webhook_backoff_s="0.5")
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    with WebhookReceiver([500, 503]) as receiver:
        key = create_key(env, "acme", "--callback-url", receiver.url)
        stack.start_worker()
        job = _post(stack.base_url, key, callback_url=receiver.url).json()
        assert job["webhook"] == {"url": receiver.url, "state": "pending", "deliveries": []}
        receiver.wait_for(3, timeout_s=240)  # a worker's start and a job: 60 s at load 8
        with stack.client() as client:
            client.headers["X-API-Key"] = key
            done = poll(client, job["id"], timeout_s=60,
                        condition=lambda j: j["webhook"]["state"] == "delivered")
            # a job with the key's default callback, cancelled: a webhook too
            other = _post(stack.base_url, key).json()
            assert other["webhook"]["url"] == receiver.url
            client.delete(f"/v1/jobs/{other['id']}")
            receiver.wait_for(4)
        # Imported here: importing `jobs` while collecting tests/integration would shadow
        # the tests/unit/jobs test package (collected later under the name `jobs`).
        from jobs.webhooks import verify

        times = [h["x-to2cad-timestamp"] for h, _, _ in receiver.received]
        for headers, body, _ in receiver.received:
            assert verify(WEBHOOK_SECRET, headers["x-to2cad-timestamp"], body,
                          headers["x-to2cad-signature"])
            assert not verify("wrong-secret-0123456789", headers["x-to2cad-timestamp"], body,
                              headers["x-to2cad-signature"])
        bodies = receiver.bodies()
    assert done["status"] == "succeeded"
    assert [d["status_code"] for d in done["webhook"]["deliveries"]] == [500, 503, 200]
    assert [d["attempt"] for d in done["webhook"]["deliveries"]] == [1, 2, 3]
    assert [b["id"] for b in bodies[:3]] == [job["id"]] * 3
    assert all(b["status"] == "succeeded" and b["artifacts"] for b in bodies[:3])
    assert receiver.received[0][0]["x-to2cad-event"] == "job.succeeded"
    assert bodies[3]["id"] == other["id"] and bodies[3]["status"] == "cancelled"
    assert int(times[2]) - int(times[0]) >= 1  # backoff 0.5 s, then 1 s
    metrics = httpx.get(f"{stack.base_url}/metrics").text
    assert 'to2cad_webhook_attempts_total{result="failed"} 2' in metrics
    assert 'to2cad_jobs{state="succeeded"} 1' in metrics
    assert 'to2cad_stage_duration_seconds_count{stage="reconstruct"} 1' in metrics


def test_private_callback_targets_are_refused(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    env = _env(tmp_path, fresh_postgres_url, redis_url, webhook_secret=WEBHOOK_SECRET)
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    for url in ("http://127.0.0.1:9/hook", "http://10.1.2.3/x", "http://[::1]/x",
                "http://169.254.169.254/latest", "ftp://example.com/x", "http://u:p@example.com/"):
        r = _post(stack.base_url, None, callback_url=url)
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_callback_url", url
    assert httpx.get(f"{stack.base_url}/v1/jobs").json()["total"] == 0
    time.sleep(0)


def test_a_keys_own_webhook_secret_signs_its_jobs_deliveries(
        make_stack, tmp_path: Path, fresh_postgres_url: str, redis_url: str) -> None:
    """Issue 17: a key made with ``--webhook-secret`` has its jobs' webhooks signed with
    that secret; a key without one falls back to TO2CAD_WEBHOOK_SECRET."""
    own_secret = "acme-own-webhook-secret-42"
    env = _env(tmp_path, fresh_postgres_url, redis_url, webhook_secret=WEBHOOK_SECRET,
               webhook_allow_private="1")
    stack: Stack = make_stack(env, [*TO2CAD, "api"])
    stack.start_api()
    with WebhookReceiver() as receiver:
        own = create_key(env, "acme", "--webhook-secret", own_secret)
        shared = create_key(env, "globex")
        assert "own webhook secret" in keys_command(env, "list").stdout
        assert own_secret not in keys_command(env, "list").stdout
        jobs = {}
        for name, key in (("own", own), ("shared", shared)):
            jobs[name] = _post(stack.base_url, key, callback_url=receiver.url).json()["id"]
            r = httpx.delete(f"{stack.base_url}/v1/jobs/{jobs[name]}",
                             headers={"X-API-Key": key})  # cancelled while queued: a webhook
            assert r.status_code == 200 and r.json()["status"] == "cancelled"
        stack.start_worker()
        receiver.wait_for(2, timeout_s=240)
        from jobs.webhooks import verify

        signed = {}
        for headers, body, _ in receiver.received:
            job_id = json.loads(body)["id"]
            ts, signature = headers["x-to2cad-timestamp"], headers["x-to2cad-signature"]
            signed[job_id] = (verify(own_secret, ts, body, signature),
                              verify(WEBHOOK_SECRET, ts, body, signature))
    assert signed[jobs["own"]] == (True, False)
    assert signed[jobs["shared"]] == (False, True)

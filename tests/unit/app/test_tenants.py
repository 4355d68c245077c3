"""API keys, tenant isolation, idempotency and limits, in-process (real SQLite ledger).

The same paths across several live API processes on PostgreSQL are in
tests/integration/test_hardening.py.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import pytest

from app.main import create_app
from jobs.db import make_engine, migrate
from jobs.keys import KeyStore, hash_key
from jobs.settings import Settings
from tests.integration.samples import box_stl

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def _settings(tmp_path: Path, **extra: object) -> Settings:
    return Settings(data_dir=tmp_path / "data", log_level="WARNING", **extra)  # type: ignore[arg-type]


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return _settings(tmp_path)


def _keys(settings: Settings) -> KeyStore:
    return KeyStore(make_engine(settings.effective_database_url))


def _code(response, status: int) -> str:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    return str(response.json()["error"]["code"])


def _post(client: TestClient, headers: dict[str, str] | None = None, data: bytes | None = None,
          **form: str):  # type: ignore[no-untyped-def]
    return client.post("/v1/jobs", files={"file": ("box.stl", data or box_stl())},
                       data=form or None, headers=headers or {})


def test_keys_are_stored_only_as_hashes(client: TestClient, settings: Settings) -> None:
    record, key = _keys(settings).create("acme")
    assert key.startswith(f"t2c_{record.id}_") and len(key) > 40
    raw = (settings.data_dir / "to2cad.sqlite3").read_bytes()
    wal = settings.data_dir / "to2cad.sqlite3-wal"
    raw += wal.read_bytes() if wal.exists() else b""
    assert key.encode() not in raw and key.split("_", 2)[2].encode() not in raw
    assert hash_key(key).encode() in raw


def test_open_until_a_key_exists_then_401_and_403(client: TestClient, settings: Settings
                                                  ) -> None:
    assert client.get("/v1/jobs").status_code == 200  # no keys: open
    store = _keys(settings)
    record, key = store.create("acme")
    assert _code(client.get("/v1/jobs"), 401) == "missing_api_key"
    assert client.get("/v1/jobs").headers["www-authenticate"].startswith("Bearer")
    assert _code(client.get("/v1/jobs", headers={"X-API-Key": "t2c_nope"}), 401) == \
        "invalid_api_key"
    assert _code(client.get("/v1/jobs", headers={"Authorization": "Basic abc"}), 401) == \
        "invalid_api_key"
    assert client.get("/v1/jobs", headers={"Authorization": f"Bearer {key}"}).status_code == 200
    assert client.get("/v1/jobs", headers={"X-API-Key": key}).status_code == 200
    store.revoke(record.id)  # another process's revocation: held once the cache expired
    time.sleep(settings.key_cache_s + 0.5)
    assert _code(client.get("/v1/jobs", headers={"X-API-Key": key}), 403) == "api_key_revoked"
    assert client.get("/healthz").status_code == 200  # health and metrics stay open


def test_the_key_cache_serves_known_keys_until_its_time_is_up(settings: Settings) -> None:
    now = [100.0]
    engine = make_engine(settings.effective_database_url)
    migrate(engine, lock_dir=settings.data_dir)
    writer = KeyStore(engine)
    cached = KeyStore(engine, cache_s=2.0, clock=lambda: now[0])
    record, key = writer.create("acme")
    assert cached.lookup("t2c_unknown") is None  # unknown: asked every time, never kept
    other, other_key = writer.create("globex")
    assert cached.lookup(other_key) == other  # a key made a moment ago works at once
    assert cached.lookup(key) == record
    writer.revoke(record.id)
    now[0] += 1.9
    assert not cached.lookup(key).is_revoked  # type: ignore[union-attr]  # still cached
    now[0] += 0.2
    assert cached.lookup(key).is_revoked  # type: ignore[union-attr]  # re-read after 2 s
    uncached = KeyStore(engine)
    assert uncached.lookup(key).is_revoked  # type: ignore[union-attr]


def test_require_auth_without_any_key(tmp_path: Path) -> None:
    with TestClient(create_app(_settings(tmp_path, require_auth=True))) as c:
        assert _code(c.get("/v1/jobs"), 401) == "missing_api_key"
        assert _code(_post(c), 401) == "missing_api_key"


def test_another_tenants_job_is_404_everywhere(client: TestClient, settings: Settings) -> None:
    store = _keys(settings)
    _, key_a = store.create("acme")
    _, key_b = store.create("globex")
    a, b = {"X-API-Key": key_a}, {"Authorization": f"Bearer {key_b}"}
    job = _post(client, a).json()
    assert job["tenant"] == "acme"
    base = f"/v1/jobs/{job['id']}"
    for path in (base, f"{base}/artifacts", f"{base}/artifacts/model.step", f"{base}/events"):
        assert _code(client.get(path, headers=b), 404) == "job_not_found", path
    assert _code(client.delete(base, headers=b), 404) == "job_not_found"
    assert client.get("/v1/jobs", headers=b).json()["total"] == 0
    assert client.get("/v1/jobs", headers=a).json()["total"] == 1
    assert client.get(base, headers=a).json()["status"] == "queued"  # untouched by b
    assert client.delete(base, headers=a).json()["status"] == "cancelled"


def test_idempotency_key_same_body_same_job_different_body_409(client: TestClient) -> None:
    first = _post(client, {"Idempotency-Key": "run-42"}, params=json.dumps({"target_faces": 500}))
    assert first.status_code == 202 and "idempotent-replayed" not in first.headers
    again = _post(client, {"Idempotency-Key": "run-42"}, params=json.dumps({"target_faces": 500}))
    assert again.status_code == 202 and again.headers["idempotent-replayed"] == "true"
    assert again.json()["id"] == first.json()["id"]
    assert client.get("/v1/jobs").json()["total"] == 1
    other = _post(client, {"Idempotency-Key": "run-42"}, params=json.dumps({"target_faces": 600}))
    assert _code(other, 409) == "idempotency_key_reused"
    assert _post(client, {"Idempotency-Key": "run-43"}).json()["id"] != first.json()["id"]
    assert _code(_post(client, {"Idempotency-Key": "has space"}), 422) == "invalid_request"


def test_idempotency_keys_expire(tmp_path: Path) -> None:
    import time

    with TestClient(create_app(_settings(tmp_path, idempotency_ttl_s=0.5))) as c:
        first = _post(c, {"Idempotency-Key": "k"}).json()["id"]
        time.sleep(0.7)
        second = _post(c, {"Idempotency-Key": "k"}, params="{}")  # a different body is fine now
        assert second.status_code == 202 and second.json()["id"] != first


def test_idempotency_keys_are_per_tenant(client: TestClient, settings: Settings) -> None:
    store = _keys(settings)
    _, key_a = store.create("acme")
    _, key_b = store.create("globex")
    ja = _post(client, {"X-API-Key": key_a, "Idempotency-Key": "same"}).json()
    jb = _post(client, {"X-API-Key": key_b, "Idempotency-Key": "same"}, params="{}").json()
    assert ja["id"] != jb["id"]


def test_rate_limit_per_key_with_retry_after(tmp_path: Path) -> None:
    settings = _settings(tmp_path, rate_limit_requests=3, rate_limit_window_s=60)
    with TestClient(create_app(settings)) as c:
        _, key_a = _keys(settings).create("acme")
        _, key_b = _keys(settings).create("globex")
        for _ in range(3):
            assert c.get("/v1/jobs", headers={"X-API-Key": key_a}).status_code == 200
        limited = c.get("/v1/jobs", headers={"X-API-Key": key_a})
        assert _code(limited, 429) == "rate_limited"
        assert 1 <= int(limited.headers["retry-after"]) <= 60
        assert c.get("/v1/jobs", headers={"X-API-Key": key_b}).status_code == 200  # per key


def test_max_active_jobs_per_tenant(tmp_path: Path) -> None:
    settings = _settings(tmp_path, max_active_jobs_per_tenant=2)
    with TestClient(create_app(settings)) as c:
        _, key_a = _keys(settings).create("acme")
        _, key_b = _keys(settings).create("globex")
        a = {"X-API-Key": key_a}
        ids = [_post(c, a).json()["id"] for _ in range(2)]
        refused = _post(c, a)
        assert _code(refused, 429) == "too_many_active_jobs" and refused.headers["retry-after"]
        assert _post(c, {"X-API-Key": key_b}).status_code == 202  # another tenant is not held up
        c.delete(f"/v1/jobs/{ids[0]}", headers=a)  # cancelled: no longer active
        assert _post(c, a).status_code == 202


def test_limits_have_distinct_codes(tmp_path: Path) -> None:
    from tests.integration.samples import binary_stl, box_triangles

    settings = _settings(tmp_path, max_upload_mb=0.01, max_triangles=10)
    with TestClient(create_app(settings)) as c:
        assert _code(_post(c), 422) == "too_many_triangles"  # 12 > 10
        big = binary_stl(box_triangles(), count=None) * 20
        assert _code(_post(c, data=big), 413) == "upload_too_large"


def test_huge_list_offset_is_a_422_not_a_500(client: TestClient) -> None:
    # found by schemathesis: the offset overflowed SQLite's INTEGER
    assert _code(client.get("/v1/jobs", params={"offset": 2**63}), 422) == "invalid_request"
    assert client.get("/v1/jobs", params={"offset": 2**31 - 1}).json()["items"] == []


def test_a_key_with_its_own_webhook_secret_may_have_webhooks_without_the_services(
        tmp_path: Path) -> None:
    """No TO2CAD_WEBHOOK_SECRET: a callback is refused for a key without a secret of its
    own and accepted (the job remembering its key) for a key with one."""
    from jobs.keys import InvalidWebhookSecret

    settings = Settings(data_dir=tmp_path / "data", log_level="WARNING",
                        webhook_allow_private=True)
    with TestClient(create_app(settings)) as c:
        keys = KeyStore(c.app.state.runtime.ledger.engine)  # type: ignore[attr-defined]
        with pytest.raises(InvalidWebhookSecret):
            keys.create("acme", webhook_secret="short")
        plain_view, plain = keys.create("acme")
        own_view, own = keys.create("acme", webhook_secret="a-secret-of-its-own-0123")
        assert "a-secret-of-its-own" not in repr(own_view)
        assert keys.webhook_secret(own_view.id) == "a-secret-of-its-own-0123"
        assert keys.webhook_secret(plain_view.id) is None
        form = {"callback_url": "http://127.0.0.1:9/hook"}
        files = {"file": ("box.stl", box_stl())}
        r = c.post("/v1/jobs", files=files, data=form, headers={"X-API-Key": plain})
        assert r.status_code == 422 and r.json()["error"]["code"] == "webhooks_not_configured"
        r = c.post("/v1/jobs", files=files, data=form, headers={"X-API-Key": own})
        assert r.status_code == 202, r.text
        job = c.app.state.runtime.ledger.get(r.json()["id"])  # type: ignore[attr-defined]
        assert job.key_id == own_view.id and job.callback_url == form["callback_url"]

"""``POST /v1/jobs/{id}/variants`` at the door (real SQLite ledger and filesystem broker,
no worker): the contract's answers and error codes. A variant that really runs is
tests/integration/test_variants.py."""

from __future__ import annotations

import json
import warnings

import pytest

from jobs.db import make_engine
from jobs.keys import KeyStore
from jobs.settings import Settings
from jobs.states import JobStatus
from tests.integration.samples import box_stl

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def _code(response, status: int) -> str:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and body["error"]["message"]
    return str(body["error"]["code"])


def _job(client: TestClient, headers: dict[str, str] | None = None, *,
         succeeded: bool = True) -> dict:  # type: ignore[type-arg]
    r = client.post("/v1/jobs", files={"file": ("box.stl", box_stl())}, headers=headers or {},
                    data={"params": json.dumps({"strategy": "faceted", "target_faces": 500})})
    assert r.status_code == 202, r.text
    job = r.json()
    if succeeded:  # what a worker would have done
        ledger = client.app.state.runtime.ledger  # type: ignore[attr-defined]
        ledger.start_attempt(job["id"], worker="test:1")
        ledger.finish(job["id"], JobStatus.SUCCEEDED)
    return job  # type: ignore[no-any-return]


def _variant(client: TestClient, job_id: str, body: object = None,
             headers: dict[str, str] | None = None):  # type: ignore[no-untyped-def]
    content = json.dumps({"params": {"thickness_scale": 1.25}} if body is None else body)
    return client.post(f"/v1/jobs/{job_id}/variants", content=content,
                       headers={"Content-Type": "application/json", **(headers or {})})


def test_variant_is_202_with_the_job_json_parent_id_and_inherited_params(
        client: TestClient, settings: Settings) -> None:
    parent = _job(client)
    assert parent["parent_id"] is None
    r = _variant(client, parent["id"], {"params": {"thickness_scale": 1.25, "fea_order": 2}})
    assert r.status_code == 202, r.text
    variant = r.json()
    assert r.headers["location"].endswith(f"/v1/jobs/{variant['id']}")
    assert variant["parent_id"] == parent["id"] and variant["status"] == "queued"
    assert parent["input_filename"] == variant["input_filename"] == "box.stl"
    assert variant["params"] == {**parent["params"], "thickness_scale": 1.25, "fea_order": 2}
    assert set(variant) == set(client.get(f"/v1/jobs/{parent['id']}").json())
    assert client.get(f"/v1/jobs/{variant['id']}").json() == variant
    assert len(list((settings.broker_dir / "queue").iterdir())) == 2  # parent + variant
    listed = client.get("/v1/jobs", params={"parent_id": parent["id"]}).json()
    assert [j["id"] for j in listed["items"]] == [variant["id"]] and listed["total"] == 1
    # a variant of a variant reads the first job's stored inputs and analysis
    runtime = client.app.state.runtime  # type: ignore[attr-defined]
    runtime.ledger.start_attempt(variant["id"])
    runtime.ledger.finish(variant["id"], JobStatus.SUCCEEDED)
    second = _variant(client, variant["id"], {"params": {"strategy": "auto"}}).json()
    assert second["parent_id"] == variant["id"]
    assert runtime.ledger.get(second["id"]).inputs["source_job"] == parent["id"]
    assert second["params"]["thickness_scale"] == 1.25 and second["params"]["strategy"] == "auto"


def test_empty_body_is_a_variant_with_the_parents_params(client: TestClient) -> None:
    parent = _job(client)
    r = client.post(f"/v1/jobs/{parent['id']}/variants")
    assert r.status_code == 202, r.text
    assert r.json()["params"] == parent["params"]


def test_unknown_or_foreign_parent_is_404(client: TestClient, settings: Settings) -> None:
    assert _code(_variant(client, "0" * 32), 404) == "job_not_found"
    assert _code(_variant(client, "not-a-job-id"), 404) == "job_not_found"
    store = KeyStore(make_engine(settings.effective_database_url))
    _, key_a = store.create("acme")
    _, key_b = store.create("globex")
    parent = _job(client, {"X-API-Key": key_a})
    assert _code(_variant(client, parent["id"], headers={"X-API-Key": key_b}), 404) == \
        "job_not_found"
    assert _variant(client, parent["id"], headers={"X-API-Key": key_a}).json()["tenant"] == "acme"


def test_parent_not_succeeded_is_409(client: TestClient) -> None:
    queued = _job(client, succeeded=False)
    assert _code(_variant(client, queued["id"]), 409) == "parent_not_succeeded"
    client.delete(f"/v1/jobs/{queued['id']}")  # cancelled
    assert _code(_variant(client, queued["id"]), 409) == "parent_not_succeeded"


@pytest.mark.parametrize("body", [
    {"params": {"units": "m"}},
    {"params": {"mat_method": "voronoi_poles"}},
    {"params": {"target_faces": 900}},
    {"params": {"thickness_scale": -1}},
    {"params": {"thickness_scale": "big"}},
    {"params": {"no_such_option": 1}},
    {"params": [1, 2]},
    {"thickness_scale": 1.25},
    [1],
])
def test_invalid_params_are_422(client: TestClient, body: object) -> None:
    parent = _job(client)
    r = _variant(client, parent["id"], body)
    assert _code(r, 422) == "invalid_params"
    if body == {"params": {"units": "m"}}:
        assert "units" in r.json()["error"]["message"]
    assert client.get("/v1/jobs", params={"parent_id": parent["id"]}).json()["total"] == 0


def test_analysis_fields_equal_to_the_parents_are_accepted(client: TestClient) -> None:
    parent = _job(client)
    r = _variant(client, parent["id"], {"params": {**parent["params"], "thickness_scale": 0.8}})
    assert r.status_code == 202, r.text


def test_malformed_json_is_422(client: TestClient) -> None:
    parent = _job(client)
    r = client.post(f"/v1/jobs/{parent['id']}/variants", content=b"{not json",
                    headers={"Content-Type": "application/json"})
    assert _code(r, 422) == "invalid_params"


def test_idempotency_key_replays_the_variant(client: TestClient) -> None:
    parent = _job(client)
    key = {"Idempotency-Key": "variant-7"}
    first = _variant(client, parent["id"], headers=key)
    again = _variant(client, parent["id"], headers=key)
    assert first.status_code == again.status_code == 202
    assert again.headers["idempotent-replayed"] == "true"
    assert again.json()["id"] == first.json()["id"]
    other = _variant(client, parent["id"], {"params": {"thickness_scale": 1.5}}, headers=key)
    assert _code(other, 409) == "idempotency_key_reused"
    assert client.get("/v1/jobs", params={"parent_id": parent["id"]}).json()["total"] == 1


def test_deleting_a_variant_leaves_the_parent(client: TestClient) -> None:
    parent = _job(client)
    variant = _variant(client, parent["id"]).json()
    assert client.delete(f"/v1/jobs/{variant['id']}").json()["status"] == "cancelled"
    assert client.delete(f"/v1/jobs/{variant['id']}").status_code == 204
    assert client.get(f"/v1/jobs/{parent['id']}").json()["status"] == "succeeded"


def test_deleting_a_job_deletes_its_stored_analysis(client: TestClient) -> None:
    parent = _job(client)
    storage = client.app.state.runtime.storage  # type: ignore[attr-defined]
    storage.put_bytes(parent["id"], "state", "analysis.npz", b"npz")  # as the worker would
    names = [a["name"] for a in client.get(f"/v1/jobs/{parent['id']}").json()["artifacts"]]
    assert "analysis.npz" not in names  # private, never an artifact
    assert client.delete(f"/v1/jobs/{parent['id']}").status_code == 204
    assert not storage.exists(parent["id"], "state", "analysis.npz")

"""Hostile uploads at the door: path-traversal file names, billion-triangle headers."""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import pytest

from jobs.settings import Settings
from tests.integration.samples import binary_stl, box_stl, box_triangles

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

HOSTILE_NAMES = [
    "../../../../etc/passwd", "..\\..\\windows\\system32\\x.stl", "/etc/shadow",
    "....//....//x.stl", "a/../../b.stl", "%2e%2e%2fx.stl", "model.stl\0.sh", ".hidden.stl",
    "CON", "x" * 5000 + ".stl", "résumé 模型.stl", "\n\r.stl", "",
]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_path_traversal_file_names_are_stored_safely(client: TestClient, settings: Settings,
                                                     tmp_path: Path, name: str) -> None:
    before = {p for p in tmp_path.rglob("*")}
    r = client.post("/v1/jobs", files={"file": (name, box_stl())})
    if r.status_code != 202:  # refused outright (a 5000-byte part header): nothing stored
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request", r.text
        assert client.get("/v1/jobs").json()["total"] == 0
        return
    job_id = r.json()["id"]
    job = client.app.state.runtime.ledger.get(job_id)  # type: ignore[attr-defined]
    shown = job.inputs["model_filename"]
    assert "/" not in shown and "\\" not in shown and ".." not in shown and "\0" not in shown
    assert 0 < len(shown) <= 128 and not shown.startswith(".")
    created = {p for p in tmp_path.rglob("*")} - before
    job_dir = settings.storage_dir / job_id
    for path in created:
        assert path.resolve().is_relative_to(settings.data_dir.resolve()), path
        assert path.is_dir() or path.is_relative_to(job_dir) or \
            path.is_relative_to(settings.broker_dir), path
    assert [p.name for p in (job_dir / "inputs").iterdir()] == ["model.stl"]


@pytest.mark.parametrize("count", [3_000_000_000, 2**32 - 1])
def test_billion_triangle_header_is_refused_at_once(client: TestClient, count: int) -> None:
    data = binary_stl(box_triangles()[:4], count=count)
    r = client.post("/v1/jobs", files={"file": ("huge.stl", data)})
    # refused from the header, before any allocation for the announced count (which
    # would be a MemoryError, a 500)
    assert r.status_code == 422 and r.json()["error"]["code"] == "too_many_triangles", r.text
    assert client.get("/v1/jobs").json()["total"] == 0


def test_count_lying_in_a_header_the_size_matches_is_refused(client: TestClient) -> None:
    # 84 + 50 * n bytes with n over the limit but a tiny real body cannot exist; a count
    # just over the default limit with a short body is refused by size consistency.
    data = b"\0" * 80 + struct.pack("<I", 5_000_001) + box_stl()[84:]
    r = client.post("/v1/jobs", files={"file": ("lie.stl", data)})
    assert r.status_code == 422
    assert r.json()["error"]["code"] in {"too_many_triangles", "triangle_count_mismatch"}


def test_idempotency_fingerprint_includes_the_file_name(client: TestClient) -> None:
    """Issue 17 F9: the same key and bytes under another file name is another request
    (the job shows the name; a multi-case load case picks its case by it)."""
    headers = {"Idempotency-Key": "run-42"}
    first = client.post("/v1/jobs", files={"file": ("left.stl", box_stl())}, headers=headers)
    again = client.post("/v1/jobs", files={"file": ("left.stl", box_stl())}, headers=headers)
    other = client.post("/v1/jobs", files={"file": ("right.stl", box_stl())}, headers=headers)
    assert first.status_code == again.status_code == 202
    assert again.headers["idempotent-replayed"] == "true"
    assert again.json()["id"] == first.json()["id"]
    assert other.status_code == 409, other.text
    assert other.json()["error"]["code"] == "idempotency_key_reused"
    lc = {"load_case": ("cases.json", b'{"cases": []}')}
    renamed = client.post("/v1/jobs", files={"file": ("left.stl", box_stl()), **lc},
                          headers={"Idempotency-Key": "run-43"})
    assert renamed.status_code == 202, renamed.text
    lc_other = {"load_case": ("other.json", b'{"cases": []}')}
    r = client.post("/v1/jobs", files={"file": ("left.stl", box_stl()), **lc_other},
                    headers={"Idempotency-Key": "run-43"})
    assert r.status_code == 409 and r.json()["error"]["code"] == "idempotency_key_reused"
    assert client.get("/v1/jobs").json()["total"] == 2


def test_nul_in_any_text_bound_for_the_ledger_is_a_422(client: TestClient) -> None:
    """Issue 17 F4: the engine refuses NUL in every text parameter (jobs.db), so the
    answer is the same on SQLite as on PostgreSQL, whatever the route."""
    for path in ("/v1/jobs?parent_id=%00", "/v1/jobs?parent_id=ab%00cd"):
        r = client.get(path)
        assert r.status_code == 422 and r.json()["error"]["code"] == "nul_in_text", r.text


def test_concurrent_validations_are_capped_with_a_429(tmp_path: Path) -> None:
    """Issue 17 F7: with one validation slot, taken, the next upload waits
    ``validation_wait_s`` (0 here) and is refused 429 with a code and Retry-After."""
    from app.main import create_app

    s = Settings(data_dir=tmp_path / "data", log_level="WARNING",
                 max_concurrent_validations=1, validation_wait_s=0)
    with TestClient(create_app(s)) as c:
        slots = c.app.state.validations  # type: ignore[attr-defined]
        with slots.slot():  # a validation in progress
            r = c.post("/v1/jobs", files={"file": ("box.stl", box_stl())})
            assert r.status_code == 429, r.text
            assert r.json()["error"]["code"] == "too_many_validations"
            assert int(r.headers["retry-after"]) >= 1
            assert c.get("/v1/jobs").json()["total"] == 0
            assert not list(s.upload_tmp_dir.glob("*.part"))
        r = c.post("/v1/jobs", files={"file": ("box.stl", box_stl())})
        assert r.status_code == 202, r.text

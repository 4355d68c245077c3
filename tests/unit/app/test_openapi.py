"""/openapi.json tells the truth: every error answer has the real body schema and lists
the codes the route can send, every code the app raises is documented with its status,
and the params and job models carry descriptions."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi.testclient import TestClient

from app.errors import INVALID_INPUT_STATUS
from app.openapi import ERROR_CODES, OTHER_ROUTE_ERRORS, ROUTE_ERRORS, codes_of
from tests.integration.samples import box_stl

REPO = Path(__file__).resolve().parents[3]
RAISED = re.compile(r'(?:ApiError|error_response)\(\s*(\d{3}),\s*"([a-z_]+)"')
INPUT_CODE = re.compile(r'code="([a-z_]+)"')


def _raised_in_app() -> dict[str, int]:
    found: dict[str, int] = {}
    for path in (REPO / "app").rglob("*.py"):
        for status, code in RAISED.findall(path.read_text()):
            found[code] = int(status)
    return found


def test_every_code_the_app_raises_is_documented_with_its_status() -> None:
    raised = _raised_in_app()
    assert len(raised) >= 25
    for code, status in raised.items():
        assert code in ERROR_CODES, f"{code} is raised in app/ but not in app.openapi"
        assert ERROR_CODES[code][0] == status, code
    for module in ("stl.py", "stl_stream.py", "formats.py", "screen.py"):
        for code in INPUT_CODE.findall((REPO / "pipeline" / "ingest" / module).read_text()):
            assert ERROR_CODES[code][0] == INVALID_INPUT_STATUS.get(code, 422), code
    routed = {c for codes in [*ROUTE_ERRORS.values(), *OTHER_ROUTE_ERRORS.values()]
              for c in codes} | set(codes_of("get", "/v1/jobs"))
    unused = set(ERROR_CODES) - routed - {"not_found", "method_not_allowed", "malformed_http"}
    assert not unused, f"documented codes no route answers: {unused}"


def test_every_error_answer_has_the_error_body_and_its_codes(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    text = str(spec)
    assert "HTTPValidationError" not in text  # FastAPI's own 422 body, never sent
    error_ref = "#/components/schemas/ErrorOut"
    assert spec["components"]["schemas"]["ErrorOut"]["properties"]["error"]
    for path, item in spec["paths"].items():
        for method, operation in item.items():
            for status, answer in operation["responses"].items():
                if int(status) < 400:
                    continue
                schema = answer["content"]["application/json"]["schema"]
                assert schema == {"$ref": error_ref}, (method, path, status)
                listed = re.findall(r"`([a-z_]+)`", answer["description"])
                assert listed and all(ERROR_CODES[c][0] == int(status) for c in listed)
    upload = spec["paths"]["/v1/jobs"]["post"]
    assert {"400", "409", "413", "415", "422", "429", "503"} <= set(upload["responses"])
    assert "`too_many_triangles`" in upload["responses"]["422"]["description"]
    params = upload["requestBody"]["content"]["multipart/form-data"]["schema"]["properties"]
    assert params["params"]["contentSchema"] == {"$ref": "#/components/schemas/JobParams"}


def test_the_params_and_job_models_are_described(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    job_params = schemas["JobParams"]["properties"]
    assert {"strategy", "thickness_scale", "target_faces", "fea_order"} <= set(job_params)
    for name, prop in job_params.items():
        assert prop.get("description"), name
        assert "default" in prop, name
    assert job_params["thickness_scale"]["minimum"] == 0.1
    assert job_params["target_faces"]["minimum"] == 100  # the CLI's --target-faces range too
    for model in ("JobOut", "ArtifactOut", "Progress", "StageOut"):
        for name, prop in schemas[model]["properties"].items():
            assert prop.get("description"), f"{model}.{name}"


def test_real_answers_carry_documented_codes(client: TestClient) -> None:
    missing = "0123456789abcdef0123456789abcdef"
    probes = [
        ("get", "/v1/jobs/{job_id}", client.get(f"/v1/jobs/{missing}")),
        ("get", "/v1/jobs/{job_id}/artifacts/{name}",
         client.get(f"/v1/jobs/{missing}/artifacts/model.step")),
        ("post", "/v1/jobs", client.post("/v1/jobs", files={"other": ("x", b"1")})),
        ("post", "/v1/jobs", client.post("/v1/jobs", content=b"{}",
                                         headers={"content-type": "application/json"})),
        ("post", "/v1/jobs", client.post("/v1/jobs", files={
            "file": ("part.stl", box_stl()[:-10], "model/stl")})),
        ("post", "/v1/jobs", client.post("/v1/jobs", files={
            "file": ("part.stl", box_stl(), "model/stl")}, data={"params": '{"fea_order": 7}'})),
        ("get", "/v1/jobs", client.get("/v1/jobs", params={"limit": "many"})),
    ]
    for method, path, answer in probes:
        code = answer.json()["error"]["code"]
        assert code in codes_of(method, path), (method, path, answer.status_code, code)
        assert ERROR_CODES[code][0] == answer.status_code, (code, answer.status_code)

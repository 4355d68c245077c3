"""The web page's files in-process (fast, no browser): served with the right types,
every module import resolves to a shipped file (nothing from a CDN), no path escapes.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.main import create_app
from app.routers.web import STATIC_DIR
from jobs.settings import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

IMPORT = re.compile(r"""(?:^|[\s;}])(?:import|export)\b[^'";]*?\bfrom\s*['"]([^'"]+)['"]"""
                    r"""|(?:^|[\s;])import\s*['"]([^'"]+)['"]""", re.MULTILINE)


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", log_level="WARNING"))) as c:
        yield c


def _import_map(html: str) -> dict[str, str]:
    match = re.search(r'<script type="importmap">(.*?)</script>', html, re.S)
    assert match, "index.html has no import map"
    return json.loads(match.group(1))["imports"]  # type: ignore[no-any-return]


def _resolve(spec: str, importer: str, imports: dict[str, str]) -> str:
    """A module specifier as the browser resolves it (import map, then relative URL)."""
    if spec in imports:
        return imports[spec]
    for prefix, target in imports.items():
        if prefix.endswith("/") and spec.startswith(prefix):
            return target + spec[len(prefix):]
    assert spec.startswith(("./", "../", "/")), f"{importer}: bare import {spec!r} not mapped"
    base = importer.rsplit("/", 1)[0]
    parts = (spec if spec.startswith("/") else f"{base}/{spec}").split("/")
    out: list[str] = []
    for part in parts:
        if part == "..":
            out.pop()
        elif part not in (".", ""):
            out.append(part)
    return "/" + "/".join(out)


def test_index_and_every_module_it_imports_are_served(client: TestClient) -> None:
    index = client.get("/")
    assert index.status_code == 200 and index.headers["content-type"].startswith("text/html")
    html = index.text
    assert "http://" not in html and "https://" not in html  # nothing from outside
    imports = _import_map(html)
    todo = [m for m in re.findall(r'<script type="module" src="([^"]+)"', html)]
    todo += re.findall(r'<link rel="(?:stylesheet|icon)" href="([^"]+)"', html)
    seen: set[str] = set()
    while todo:
        url = todo.pop()
        if url in seen:
            continue
        seen.add(url)
        r = client.get(url)
        assert r.status_code == 200, url
        if url.endswith(".js"):
            assert r.headers["content-type"].startswith("text/javascript"), url
            for a, b in IMPORT.findall(r.text):
                todo.append(_resolve(a or b, url, imports))
    assert "/static/vendor/three/three.core.js" in seen  # three.module.js imports it
    assert "/static/vendor/three/addons/loaders/GLTFLoader.js" in seen
    assert len(seen) >= 15


def test_vendored_three_has_its_licence_and_provenance() -> None:
    vendor = STATIC_DIR / "vendor" / "three"
    assert "MIT License" in (vendor / "LICENSE").read_text()
    provenance = (vendor / "PROVENANCE.txt").read_text()
    assert "three@0.187.0" in provenance and "sha512-" in provenance


@pytest.mark.parametrize("path", ["/static/../main.py", "/static/%2e%2e/main.py",
                                  "/static/js/../../routers/web.py", "/static/nope.js",
                                  "/static/vendor/three/", "/static/js"])
def test_no_file_outside_static_or_missing(client: TestClient, path: str) -> None:
    r = client.get(path)
    assert r.status_code == 404
    assert r.json()["error"]["code"] == "not_found"

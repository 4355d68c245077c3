"""/docs (Swagger UI) and /redoc (ReDoc) render every operation in a real Chromium with
every request to anywhere but the server aborted: the API docs work offline."""

from __future__ import annotations

import json
import subprocess

from tests.browser.conftest import CHROMIUM, HERE, NODE_TIMEOUT_S, TIMINGS, WebServer, _node


def test_api_docs_render_offline(web_server: WebServer) -> None:
    done = subprocess.run([_node(), str(HERE / "docs.mjs"), "--base-url", web_server.base_url,
                           "--chromium", str(CHROMIUM)], cwd=HERE, capture_output=True,
                          text=True, timeout=NODE_TIMEOUT_S)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert lines, f"docs.mjs printed no result:\n{done.stderr[-3000:]}"
    result = json.loads(lines[-1])
    assert result["blocked"] == [], result  # nothing fetched from outside the server
    assert result["pageErrors"] == [], result
    assert result["operations"] >= 10
    assert result["swaggerOperations"] == result["operations"], result
    assert result["redocOperations"] == result["operations"], result
    assert result["swaggerTitle"].startswith("to2cad"), result
    assert done.returncode == 0, result
    TIMINGS.append(f"API docs offline: {result['operations']} operations in Swagger UI "
                   "and ReDoc, 0 requests outside the server")

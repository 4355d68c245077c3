"""Browser tests: one ``to2cad serve`` and one corpus job shared by every test here
(package-scoped: stopped after the last browser test, not at the end of the session).

``web.mjs`` (playwright-core driving Debian's Chromium) does the browsing and prints
one JSON line with its checks, timings and screenshot paths; screenshots go to
``tests/browser/artifacts/`` (gitignored). Missing prerequisites fail the tests with
the command that installs them (``.ci/run`` runs it); they are never skipped. The
measured times are printed in the terminal summary.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import corpus_file
from tests.integration.conftest import (
    SERVE_STOP_BOUND_S,
    TO2CAD,
    Service,
    free_port,
    service_env,
    wait_ready,
)

TIMINGS: list[str] = []
HERE = Path(__file__).resolve().parent
ARTIFACTS = HERE / "artifacts"
CHROMIUM = Path("/usr/bin/chromium")
SCRIPT = HERE / "web.mjs"
CASE = "otopo_motor_mount_3boss.stl"  # the small corpus case (tests/data/README.md)
NODE_TIMEOUT_S = 420


@dataclass
class WebServer:
    base_url: str
    service: Service


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed: the browser tests need Node.js >= 20 "
                    "(Debian: apt-get install -y nodejs npm).", pytrace=False)
    return node


def _prerequisites() -> str:
    node = _node()
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's Chromium with "
                    "`DEBIAN_FRONTEND=noninteractive apt-get install -y chromium` "
                    "(.ci/run does this).", pytrace=False)
    if not (HERE / "node_modules" / "playwright-core").is_dir():
        npm = shutil.which("npm")
        if npm is None:
            pytest.fail("npm is not installed: needed once for `npm ci --prefix tests/browser`.",
                        pytrace=False)
        done = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=HERE,
                              capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            pytest.fail(f"`npm ci` in {HERE} failed:\n{done.stdout}\n{done.stderr}", pytrace=False)
    return node


@pytest.fixture(scope="package")
def web_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WebServer]:
    _prerequisites()
    tmp = tmp_path_factory.mktemp("web")
    port = free_port()
    service = Service("serve", [*TO2CAD, "serve", "--host", "127.0.0.1", "--port", str(port)],
                      service_env(data_dir=str(tmp / "data")), tmp / "serve.log").start()
    base_url = f"http://127.0.0.1:{port}"
    try:
        wait_ready(base_url, service, timeout_s=90)
        yield WebServer(base_url, service)
    finally:
        service.stop(timeout_s=20, must_exit_within_s=SERVE_STOP_BOUND_S)


def run_browser(server: WebServer, *args: str) -> dict[str, Any]:
    """Run web.mjs; its JSON result (checks, timings, screenshots) or a failure with logs."""
    ARTIFACTS.mkdir(exist_ok=True)
    command = [_node(), str(SCRIPT), "--base-url", server.base_url, "--out", str(ARTIFACTS),
               "--chromium", str(CHROMIUM), *args]
    started = time.monotonic()
    done = subprocess.run(command, cwd=HERE, capture_output=True, text=True,
                          timeout=NODE_TIMEOUT_S)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    result: dict[str, Any] = json.loads(lines[-1]) if lines else {"ok": False}
    result["pytest_wall_s"] = time.monotonic() - started
    print(f"\nweb.mjs {' '.join(args[:2])}: exit {done.returncode}, "
          f"{result['pytest_wall_s']:.1f} s; screenshots in {ARTIFACTS}")
    for check in result.get("checks", []):
        print(f"  {'ok  ' if check['ok'] else 'FAIL'} {check['name']}"
              + (f" — {check['detail'][:160]}" if not check["ok"] else ""))
    if done.returncode != 0 or not result.get("ok"):
        pytest.fail(f"browser run failed: {result.get('error')}\n"
                    f"console errors: {result.get('consoleErrors')}\n"
                    f"--- web.mjs stderr ---\n{done.stderr[-3000:]}\n"
                    f"--- serve log ---\n{server.service.log_tail(80)}", pytrace=False)
    return result


@pytest.fixture(scope="package")
def main_run(web_server: WebServer, tmp_path_factory: pytest.TempPathFactory
             ) -> dict[str, Any]:
    bad = tmp_path_factory.mktemp("bad") / "notes.stl"
    bad.write_text("These are my notes about the bracket, saved as .stl by mistake.\n")
    stl = corpus_file(CASE)
    result = run_browser(web_server, "--stl", str(stl), "--bad", str(bad))
    first_view = result["timings"]["uploadToFirstViewS"]
    page_share = result["timings"].get("succeededToFirstViewS")
    TIMINGS.append(f"web front end, {CASE}: upload -> first 3D view {first_view:.1f} s "
                   f"(of which job succeeded -> first frame {page_share} s; browser run "
                   f"{result['wallS']:.0f} s, {len(result['checks'])} checks)")
    return result


def checks_of(result: dict[str, Any]) -> dict[str, bool]:
    return {c["name"]: c["ok"] for c in result["checks"]}


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if TIMINGS:
        terminalreporter.section("to2cad web front end: measured times")
        for line in TIMINGS:
            terminalreporter.write_line(line)
        terminalreporter.write_line(f"screenshots: {ARTIFACTS}")

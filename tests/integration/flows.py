"""Client-side flows shared by the integration tests (plain httpx, as a user would)."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from pipeline.run import STAGES

TERMINAL = {"succeeded", "failed", "cancelled"}
DOWNLOADS = {"model.step": "model/step", "preview.glb": "model/gltf-binary",
             "mesh.msh": "text/plain", "report.json": "application/json"}


#: What the service-behaviour tests submit: the faceted strategy is the quickest and
#: does not change as strategies are added to ``auto``. One end-to-end test runs the
#: server's defaults (``params={}``).
SERVICE_TEST_PARAMS: dict[str, Any] = {"strategy": "faceted"}


def submit(client: httpx.Client, stl: Path | bytes, params: dict[str, Any] | None = None
           ) -> dict[str, Any]:
    """POST /v1/jobs; ``params`` None means :data:`SERVICE_TEST_PARAMS`, {} the defaults."""
    data = stl.read_bytes() if isinstance(stl, Path) else stl
    name = stl.name if isinstance(stl, Path) else "part.stl"
    params = SERVICE_TEST_PARAMS if params is None else params
    form = {"params": json.dumps(params)} if params else None
    r = client.post("/v1/jobs", files={"file": (name, data, "model/stl")}, data=form)
    assert r.status_code == 202, r.text
    assert r.headers["location"].endswith(f"/v1/jobs/{r.json()['id']}")
    return r.json()  # type: ignore[no-any-return]


def poll(client: httpx.Client, job_id: str, until: set[str] | None = None, *,
         timeout_s: float = 180, condition: Any = None) -> dict[str, Any]:
    """Poll GET /v1/jobs/{id} until its status is in ``until`` (or ``condition(job)``)."""
    until = until or TERMINAL
    deadline = time.monotonic() + timeout_s
    while True:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in until or (condition is not None and condition(job)):
            return job  # type: ignore[no-any-return]
        if job["status"] in TERMINAL:
            raise AssertionError(f"job ended {job['status']} while waiting: {job}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {job['status']} after {timeout_s} s")
        time.sleep(0.25)


class SseReader(threading.Thread):
    """Reads ``GET /v1/jobs/{id}/events`` to its end in the background."""

    def __init__(self, base_url: str, job_id: str, timeout_s: float = 240) -> None:
        super().__init__(daemon=True)
        self.url = f"{base_url}/v1/jobs/{job_id}/events"
        self.timeout_s = timeout_s
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            with httpx.stream("GET", self.url, timeout=httpx.Timeout(10, read=self.timeout_s)) as r:
                assert r.status_code == 200 and r.headers["content-type"].startswith(
                    "text/event-stream")
                name = None
                for line in r.iter_lines():
                    if line.startswith("event: "):
                        name = line[7:]
                    elif line.startswith("data: ") and name:
                        self.events.append((name, json.loads(line[6:])))
                        if name == "end":
                            return
        except BaseException as exc:  # reported by the test thread
            self.error = exc

    def result(self) -> list[tuple[str, dict[str, Any]]]:
        self.join(self.timeout_s)
        if self.error is not None:
            raise self.error
        assert not self.is_alive(), "SSE stream did not end"
        return self.events


def end_to_end(base_url: str, stl: Path, tmp_path: Path,
               params: dict[str, Any] | None = None) -> dict[str, Any]:
    """Upload, follow by SSE and polling, download; returns the job and measured figures."""
    t0 = time.perf_counter()
    with httpx.Client(base_url=base_url, timeout=60) as client:
        job = submit(client, stl, params)
        sse = SseReader(base_url, job["id"])
        sse.start()
        job = poll(client, job["id"], {"succeeded"}, timeout_s=240)
        events = sse.result()
        sizes: dict[str, int] = {}
        for name, media_type in DOWNLOADS.items():
            r = client.get(f"/v1/jobs/{job['id']}/artifacts/{name}")
            assert r.status_code == 200, r.text
            assert r.headers["content-type"].startswith(media_type), r.headers
            (tmp_path / name).write_bytes(r.content)
            sizes[name] = len(r.content)
        wall_s = time.perf_counter() - t0
    assert (tmp_path / "model.step").read_bytes().startswith(b"ISO-10303-21")
    assert (tmp_path / "preview.glb").read_bytes()[:4] == b"glTF"
    assert b"$MeshFormat" in (tmp_path / "mesh.msh").read_bytes()[:200]
    report = json.loads((tmp_path / "report.json").read_text())
    listed = {a["name"]: a for a in job["artifacts"]}
    assert set(listed) >= {"model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.vtu",
                           "report.json"}
    for name, size in sizes.items():
        assert listed[name]["size"] == size
    stages = [e["progress"]["stage"] for n, e in events if n == "progress"]
    assert events[-1] == ("end", {"id": job["id"], "status": "succeeded"})
    assert "reconstruct" in stages and events[-2][1]["status"] == "succeeded"
    assert [s["name"] for s in job["stages"]] == list(STAGES)
    return {"job": job, "wall_s": wall_s, "sizes": {n: a["size"] for n, a in listed.items()},
            "report": report, "n_events": len(events)}


def pid_alive(pid: int) -> bool:
    """True if ``pid`` runs (a zombie counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def wait_stopped(worker_log: Path, child_pid: int, job_id: str, timeout_s: float = 15) -> str:
    """Wait until the worker stopped working on a cancelled job; say how.

    Either the worker's supervisor stopped the pool process executing the task
    (worker.supervision), or a progress report came first and the task stopped itself.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = worker_log.read_text(errors="replace")
        if not pid_alive(child_pid):
            assert f"pool process {child_pid} still runs a job it no longer holds" in text
            return "the worker's supervisor stopped the pool process"
        if "stopped cooperatively" in text and job_id in text:
            return "stopped cooperatively at the next progress report"
        time.sleep(0.1)
    raise AssertionError(f"the worker kept working on cancelled job {job_id}")

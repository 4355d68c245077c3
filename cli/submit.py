"""``to2cad submit``: the client a TO solver's post-processing script calls.

Uploads the STL with an ``Idempotency-Key`` (a fresh UUID unless given), so
retries after a network error, a 5xx or a 429 can never create a second job;
optionally waits for the job (polling with backoff) and downloads every
artifact, checking its SHA-256. Output: the job id on the first stdout line,
then one line per downloaded file. Exit codes: 0 success, 2 the server refused
the input (4xx), 1 the job failed or the server stayed unreachable.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported where used: every `to2cad` command builds this parser
    import httpx

EXIT_OK, EXIT_FAILURE, EXIT_INVALID_INPUT = 0, 1, 2
TERMINAL = {"succeeded", "failed", "cancelled"}
#: answers worth retrying (the same Idempotency-Key makes a retry safe)
RETRY_STATUSES = {429, 500, 502, 503, 504}


def _say(message: str) -> None:
    print(f"to2cad: {message}", file=sys.stderr)


class Client:
    """Requests with retries and exponential backoff (honouring ``Retry-After``)."""

    def __init__(self, server: str, key: str | None, *, retries: int, backoff_s: float) -> None:
        import httpx

        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self.http = httpx.Client(base_url=server.rstrip("/"), headers=headers,
                                 timeout=httpx.Timeout(60, connect=10))
        self.retries, self.backoff_s = retries, backoff_s

    def request(self, method: str, url: str, **kwargs: Any) -> httpx.Response:
        import httpx

        for attempt in range(self.retries + 1):
            delay = min(self.backoff_s * 2 ** attempt, 30.0)
            try:
                response = self.http.request(method, url, **kwargs)
            except httpx.TransportError as exc:
                if attempt == self.retries:
                    raise
                _say(f"{type(exc).__name__}: {exc}; retrying in {delay:.1f} s")
            else:
                if response.status_code not in RETRY_STATUSES or attempt == self.retries:
                    return response
                after = response.headers.get("retry-after", "")
                delay = float(after) if after.isdigit() else delay
                _say(f"HTTP {response.status_code}; retrying in {delay:.1f} s")
            time.sleep(delay)
        raise AssertionError("unreachable")


def _error_of(response: httpx.Response) -> str:
    try:
        error = response.json()["error"]
        return f"{error['code']}: {error['message']}"
    except (ValueError, KeyError, TypeError):
        return f"HTTP {response.status_code}: {response.text[:200]}"


def run(args: argparse.Namespace) -> int:
    import httpx

    try:
        params = json.loads(args.params) if args.params else None
    except json.JSONDecodeError as exc:
        _say(f"error: --params is not JSON: {exc}")
        return EXIT_INVALID_INPUT
    if params is not None and not isinstance(params, dict):
        _say("error: --params must be a JSON object")
        return EXIT_INVALID_INPUT
    try:
        model = args.file.read_bytes()
    except OSError as exc:
        _say(f"error: cannot read {args.file}: {exc.strerror or exc}")
        return EXIT_INVALID_INPUT
    client = Client(args.server, args.key, retries=args.retries, backoff_s=args.backoff)
    form = {"params": json.dumps(params)} if params is not None else {}
    if args.callback_url:
        form["callback_url"] = args.callback_url
    key = args.idempotency_key or uuid.uuid4().hex
    try:
        response = client.request("POST", "/v1/jobs", headers={"Idempotency-Key": key},
                                  files={"file": (args.file.name, model, "model/stl")},
                                  data=form or None)
        if response.status_code != 202:
            _say(f"error: {_error_of(response)}")
            return EXIT_INVALID_INPUT if 400 <= response.status_code < 500 else EXIT_FAILURE
        job = response.json()
        print(job["id"], flush=True)
        if not (args.wait or args.out):
            return EXIT_OK
        job = _wait(client, job["id"], timeout_s=args.timeout)
    except httpx.TransportError as exc:
        _say(f"error: server unreachable: {exc}")
        return EXIT_FAILURE
    except TimeoutError as exc:
        _say(f"error: {exc}")
        return EXIT_FAILURE
    if job["status"] != "succeeded":
        error = job.get("error") or {}
        _say(f"job {job['status']}: {error.get('code')}: {error.get('message')}")
        return EXIT_FAILURE
    if args.out:
        for path in _download(client, job, args.out):
            print(path)
    return EXIT_OK


def _wait(client: Client, job_id: str, *, timeout_s: float) -> dict[str, Any]:
    """Poll until terminal: every 0.5 s at first, backing off to every 10 s."""
    deadline = time.monotonic() + timeout_s
    delay, last = 0.5, None
    while True:
        response = client.request("GET", f"/v1/jobs/{job_id}")
        response.raise_for_status()
        job: dict[str, Any] = response.json()
        progress = (job["status"], job["progress"]["stage"])
        if progress != last:
            _say(f"{job_id} {job['status']} {job['progress']['stage'] or ''} "
                 f"{100 * job['progress']['fraction']:.0f}%")
            last = progress
        if job["status"] in TERMINAL:
            return job
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {job['status']} after {timeout_s:g} s")
        time.sleep(delay)
        delay = min(delay * 1.5, 10.0)


def _download(client: Client, job: dict[str, Any], out_dir: Path) -> list[Path]:
    """Every artifact into ``out_dir`` (temp file + rename), SHA-256 checked."""
    import httpx

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for artifact in job["artifacts"]:
        name = Path(artifact["name"]).name
        response = client.request("GET", f"/v1/jobs/{job['id']}/artifacts/{name}")
        response.raise_for_status()
        if hashlib.sha256(response.content).hexdigest() != artifact["sha256"]:
            raise httpx.TransportError(f"{name}: SHA-256 mismatch")
        fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".tmp-", suffix=".part")
        with os.fdopen(fd, "wb") as handle:
            handle.write(response.content)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out_dir / name)
        written.append(out_dir / name)
    return written


def add_parser(sub: Any) -> None:
    from cli.options import HelpFormatter

    text = "send an STL to a to2cad server (retries, waits, downloads)"
    cmd = sub.add_parser("submit", help=text, description=text, formatter_class=HelpFormatter)
    cmd.add_argument("file", type=Path, help="the STL")
    cmd.add_argument("--server", required=True, help="e.g. http://to2cad.example:8000")
    cmd.add_argument("--key", default=None,
                     help="API key, sent as Authorization: Bearer (default: none)")
    cmd.add_argument("--params", default=None,
                     help="job parameters as a JSON object, e.g. '{\"units\": \"m\"}' "
                          "(default: the server's defaults)")
    cmd.add_argument("--callback-url", default=None,
                     help="webhook for the finished job (default: the key's, if any)")
    cmd.add_argument("--wait", action="store_true", help="wait until the job has finished")
    cmd.add_argument("--out", type=Path, default=None,
                     help="download artifacts here (implies --wait; default: no download)")
    cmd.add_argument("--idempotency-key", default=None, help="default: a fresh UUID")
    cmd.add_argument("--retries", type=int, default=6,
                     help="retries of a request after a network error, a 5xx or a 429")
    cmd.add_argument("--backoff", type=float, default=1.0, help="first retry delay (s)")
    cmd.add_argument("--timeout", type=float, default=3600.0, help="longest wait (s)")

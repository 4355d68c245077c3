"""Shared fixtures: real PostgreSQL / Redis per test session, corpus files, settings.

PostgreSQL: a fresh database per session (created from the ``test`` database,
dropped afterwards). Redis: a dedicated database number, flushed before and
after. Both skip (with the reason) if the service is not running; ``.ci/run``
starts them.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO / "tests" / "data"
SHARED_CORPUS = Path("/work/shared/corpus")

def pytest_configure(config: pytest.Config) -> None:
    # Importing worker.celery_app reads the settings from the environment; keep every
    # test process (and the subprocesses it starts) out of the working directory.
    os.environ["TO2CAD_DATA_DIR"] = tempfile.mkdtemp(prefix="to2cad-test-data-")


PG_ADMIN_URL = os.environ.get("TO2CAD_TEST_PG_ADMIN_URL", "postgresql://postgres@127.0.0.1:5432/test")
REDIS_TEST_URL = os.environ.get("TO2CAD_TEST_REDIS_URL", "redis://127.0.0.1:6379/13")


def corpus_file(name: str) -> Path:
    """A corpus case from tests/data, falling back to the shared corpus folder."""
    for folder in (DATA_DIR, SHARED_CORPUS):
        if (folder / name).is_file():
            return folder / name
    pytest.skip(f"corpus file {name} not found in {DATA_DIR} or {SHARED_CORPUS}")


@pytest.fixture(scope="session")
def knuckle_stl() -> Path:
    return corpus_file("sktopt_steering_knuckle.stl")


@pytest.fixture(scope="session")
def postgres_admin_url() -> str:
    import psycopg

    try:
        with psycopg.connect(PG_ADMIN_URL, connect_timeout=3):
            pass
    except psycopg.OperationalError as exc:
        pytest.fail(f"PostgreSQL not reachable at {PG_ADMIN_URL} ({exc}); start it: "
                    "pg_ctlcluster --skip-systemctl-redirect $(ls /etc/postgresql) main start")
    return PG_ADMIN_URL


@pytest.fixture(scope="session")
def postgres_url(postgres_admin_url: str) -> Iterator[str]:
    """URL of a fresh, empty PostgreSQL database, dropped after the session."""
    import psycopg

    name = f"to2cad_test_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(postgres_admin_url, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    base = postgres_admin_url.rsplit("/", 1)[0]
    yield f"{base}/{name}"
    with psycopg.connect(postgres_admin_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session")
def redis_url() -> Iterator[str]:
    """A Redis database number of the tests. Nothing is flushed: every test uses queues of
    its own (uuid) names, so test sessions sharing one Redis leave each other's messages
    alone (a flush at a session's start wiped another session's queues)."""
    import redis

    client = redis.Redis.from_url(REDIS_TEST_URL, socket_connect_timeout=3)
    try:
        client.ping()
    except redis.exceptions.ConnectionError as exc:
        pytest.fail(f"Redis not reachable at {REDIS_TEST_URL} ({exc}); start it: redis-server "
                    "--daemonize yes --bind 127.0.0.1 --port 6379 --save '' --appendonly no")
    finally:
        client.close()
    yield REDIS_TEST_URL


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "data"
    folder.mkdir()
    return folder


@pytest.fixture
def sqlite_settings(data_dir: Path):  # type: ignore[no-untyped-def]
    from jobs.settings import Settings

    return Settings(data_dir=data_dir)


def copy_to(tmp_path: Path, source: Path) -> Path:
    target = tmp_path / source.name
    shutil.copyfile(source, target)
    return target


@dataclass(frozen=True)
class S3Server:
    """An S3-protocol server process on loopback (moto's standalone server)."""

    endpoint_url: str
    access_key_id: str = "to2cad-test"
    secret_access_key: str = "to2cad-test-secret"

    def client(self):  # type: ignore[no-untyped-def]
        import boto3

        return boto3.client("s3", endpoint_url=self.endpoint_url, region_name="us-east-1",
                            aws_access_key_id=self.access_key_id,
                            aws_secret_access_key=self.secret_access_key)

    def new_bucket(self) -> str:
        name = f"to2cad-{uuid.uuid4().hex[:12]}"
        self.client().create_bucket(Bucket=name)
        return name

    def settings_env(self, bucket: str, prefix: str = "jobs") -> dict[str, str]:
        """``service_env`` keywords that select this server as the job store."""
        return {"storage_url": f"s3://{bucket}/{prefix}", "s3_endpoint_url": self.endpoint_url,
                "s3_access_key_id": self.access_key_id,
                "s3_secret_access_key": self.secret_access_key}


@pytest.fixture(scope="session")
def s3_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[S3Server]:
    """A real S3-protocol server (``python -m moto.server``) for the session."""
    import socket
    import subprocess
    import sys
    import time

    import httpx
    import moto.server  # noqa: F401  (the dev extras: fail here, not in the child)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = int(sock.getsockname()[1])
    log_path = tmp_path_factory.mktemp("s3") / "moto.log"
    with open(log_path, "wb") as log:
        process = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1",
                                    "-p", str(port)], stdout=log, stderr=log,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
    endpoint = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            httpx.get(endpoint, timeout=2)
            break
        except httpx.HTTPError:
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                raise RuntimeError(
                    f"the S3 server did not start:\n{log_path.read_text()}") from None
            time.sleep(0.2)
    yield S3Server(endpoint)
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()

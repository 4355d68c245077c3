"""docker-compose.yml, read as the deployment would use it (no Docker engine here):
its service environment must build valid settings that select PostgreSQL, Redis and
the S3 store, every service that runs to2cad runs a real CLI command, and no two
to2cad services share a data volume (they share nothing but the store)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from jobs.s3storage import S3Storage
from jobs.settings import Settings
from jobs.storage import open_storage

REPO = Path(__file__).resolve().parents[3]


def _compose() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def test_the_compose_environment_builds_settings_for_s3(tmp_path: Path) -> None:
    compose = _compose()
    env = {k.removeprefix("TO2CAD_").lower(): v for k, v in compose["x-to2cad-env"].items()}
    env["data_dir"] = str(tmp_path)  # /data inside the containers
    settings = Settings(**env)
    assert settings.database_url and settings.database_url.startswith("postgresql")
    assert not settings.is_embedded_broker
    storage = open_storage(settings)
    assert isinstance(storage, S3Storage) and storage.bucket == "to2cad"
    bucket_cmd = " ".join(compose["services"]["minio-bucket"]["command"])
    assert f"store/{storage.bucket}" in bucket_cmd  # the bucket the services use is made
    minio_env = compose["services"]["minio"]["environment"]
    assert minio_env["MINIO_ROOT_USER"] == settings.s3_access_key_id
    assert settings.s3_secret_access_key is not None
    assert minio_env["MINIO_ROOT_PASSWORD"] == settings.s3_secret_access_key.get_secret_value()


def test_the_to2cad_services_run_real_commands_and_share_no_volume() -> None:
    services = _compose()["services"]
    ours = {name: s for name, s in services.items() if s.get("command", [""])[0] == "to2cad"}
    assert set(ours) == {"api", "worker"}
    volumes = [v.split(":")[0] for s in ours.values() for v in s.get("volumes", [])]
    assert len(volumes) == len(set(volumes))
    for service in ours.values():
        args = [a for a in service["command"][1:] if not a.startswith("-")][:1]
        result = subprocess.run([sys.executable, "-m", "cli.main", *args, "--help"],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        for option in (a for a in service["command"] if a.startswith("--")):
            assert option in result.stdout, (option, result.stdout)

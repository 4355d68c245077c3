from pathlib import Path

import pytest
from pydantic import ValidationError

from jobs.settings import Settings


def test_embedded_defaults_live_in_the_data_dir(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path)
    assert s.data_dir == tmp_path.resolve()
    assert s.effective_database_url == f"sqlite:///{tmp_path.resolve() / 'to2cad.sqlite3'}"
    assert s.is_embedded_broker and s.effective_broker_url == "filesystem://"
    options = s.broker_transport_options()
    assert Path(options["data_folder_in"]).is_relative_to(tmp_path.resolve())
    assert options["data_folder_in"] == options["data_folder_out"]
    assert options["visibility_timeout"] > s.task_hard_time_limit_s
    assert s.max_upload_bytes == 200 * 1024 * 1024


def test_environment_prefix(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("TO2CAD_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("TO2CAD_MAX_UPLOAD_MB", "1")
    monkeypatch.setenv("TO2CAD_BROKER_URL", "redis://127.0.0.1:6379/3")
    monkeypatch.setenv("TO2CAD_DATABASE_URL", "")
    s = Settings()
    assert s.max_upload_bytes == 1024 * 1024
    assert not s.is_embedded_broker
    assert "data_folder_in" not in s.broker_transport_options()
    assert s.database_url is None  # blank means unset


def test_relative_data_dir_is_resolved(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("TO2CAD_DATA_DIR", raising=False)
    assert Settings().data_dir == (tmp_path / "data").resolve()


@pytest.mark.parametrize(
    "overrides",
    [
        {"max_upload_mb": 0},
        {"max_upload_mb": -5},
        {"max_triangles": 0},
        {"database_url": "mysql://x/y"},
        {"broker_url": "amqp://guest@localhost//"},
        {"task_soft_time_limit_s": 100, "task_hard_time_limit_s": 90},
        {"task_hard_time_limit_s": 100, "broker_visibility_timeout_s": 100},
        {"task_hard_time_limit_s": 100, "broker_visibility_timeout_s": 50},
        {"data_dir": "/"},
        {"queue_name": "bad queue/name"},
        {"log_level": "LOUD"},
    ],
)
def test_unsafe_values_are_refused(tmp_path: Path, overrides: dict) -> None:
    values = {"data_dir": tmp_path, **overrides}
    with pytest.raises(ValidationError):
        Settings(**values)


def test_short_limits_for_tests_are_allowed(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path, task_soft_time_limit_s=15, task_hard_time_limit_s=20,
                 broker_visibility_timeout_s=25)
    assert s.broker_transport_options()["visibility_timeout"] == 25


def test_ensure_directories_is_idempotent(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path / "nested" / "data")
    s.ensure_directories()
    s.ensure_directories()
    for sub in ("jobs", "tmp", "broker/queue", "broker/control"):
        assert (s.data_dir / sub).is_dir()

from pathlib import Path

import pytest

from jobs.queue import check_broker, make_celery
from jobs.settings import Settings
from jobs.tasks import RECONSTRUCT_TASK


def test_celery_configuration_follows_the_settings(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path, task_soft_time_limit_s=15, task_hard_time_limit_s=20,
                 broker_visibility_timeout_s=25, queue_name="q-test")
    conf = make_celery(s).conf
    assert conf.task_acks_late is True and conf.task_reject_on_worker_lost is True
    assert conf.worker_prefetch_multiplier == 1
    assert conf.task_soft_time_limit == 15 and conf.task_time_limit == 20
    assert conf.broker_transport_options["visibility_timeout"] == 25
    assert conf.task_create_missing_queues is False
    assert [q.name for q in conf.task_queues] == ["q-test"] and conf.task_default_queue == "q-test"
    assert conf.task_routes[RECONSTRUCT_TASK]["queue"] == "q-test"
    assert conf.task_always_eager is False and conf.task_ignore_result is True
    assert conf.broker_url == "filesystem://"


def test_embedded_broker_is_ready_when_its_folder_exists(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data")
    app = make_celery(settings)
    with pytest.raises(OSError):
        check_broker(app)
    settings.ensure_directories()
    check_broker(app)


def test_redis_broker_check(tmp_path: Path, redis_url: str) -> None:
    check_broker(make_celery(Settings(data_dir=tmp_path, broker_url=redis_url)))
    with pytest.raises(Exception):  # noqa: B017 - any connection error will do
        check_broker(make_celery(Settings(data_dir=tmp_path, broker_url="redis://127.0.0.1:1/0")),
                     timeout_s=1)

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


def test_waiting_task_ids_reads_the_redis_queue(tmp_path: Path, redis_url: str) -> None:
    import uuid

    from jobs import queue as q

    settings = Settings(data_dir=tmp_path, broker_url=redis_url,
                        queue_name=f"q-waiting-{uuid.uuid4().hex[:8]}")
    app = make_celery(settings)
    assert q.waiting_task_ids(app, settings.queue_name) == set()
    ids = {uuid.uuid4().hex for _ in range(3)}
    for job_id in ids:
        q.enqueue_reconstruct(app, job_id)
    assert q.waiting_task_ids(app, settings.queue_name) == ids
    assert q.queue_depth(app, settings.queue_name) == 3
    with app.connection_for_write() as connection:
        connection.default_channel.client.delete(settings.queue_name)
    assert q.waiting_task_ids(app, settings.queue_name) == set()


def test_revoke_does_not_terminate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The worker's main process stops a cancelled task (worker.supervision); Celery's
    # terminate would drop the request from the worker's active set before it could.
    from jobs import queue as q

    app = make_celery(Settings(data_dir=tmp_path / "data"))
    sent: list[tuple[str, dict[str, object]]] = []
    monkeypatch.setattr(app.control, "revoke",
                        lambda task_id, **kwargs: sent.append((task_id, kwargs)))
    q.revoke(app, "a" * 32)
    assert sent == [("a" * 32, {})]

import json
import logging

from jobs.logs import JsonFormatter, job_logger


def test_job_logs_are_json_with_job_id_and_stage() -> None:
    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append  # type: ignore[method-assign]
    logger = logging.getLogger("to2cad.test.logs")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        job_logger("to2cad.test.logs", "abc", attempt=2).info("hello %s", "x",
                                                              extra={"stage": "export"})
    finally:
        logger.removeHandler(handler)
    entry = json.loads(JsonFormatter().format(records[0]))
    assert entry["msg"] == "hello x" and entry["job_id"] == "abc"
    assert entry["stage"] == "export" and entry["attempt"] == 2 and entry["level"] == "INFO"

"""schemathesis against the OpenAPI of a live ``to2cad api``: no operation answers 5xx.

The server runs in embedded mode (SQLite, filesystem broker, no worker), with
one API key so that authenticated and anonymous requests are both exercised.
Every answer is counted; the totals go to the measured-figures summary
(docs/reliability.md).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings

from tests.integration.conftest import TIMINGS, TO2CAD, Service, free_port, service_env, wait_ready
from tests.integration.hardening import create_key

pytestmark = pytest.mark.integration

EXAMPLES_PER_OPERATION = 50
STATUSES: Counter[int] = Counter()


@pytest.fixture(scope="module")
def live_api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    folder: Path = tmp_path_factory.mktemp("api-fuzz")
    env = service_env(data_dir=str(folder / "data"), max_upload_mb="1",
                      rate_limit_requests="0")
    key = create_key(env, "fuzz")
    port = free_port()
    service = Service("api", [*TO2CAD, "api", "--host", "127.0.0.1", "--port", str(port)], env,
                      folder / "api.log").start()
    try:
        wait_ready(f"http://127.0.0.1:{port}", service, 60)
        yield f"http://127.0.0.1:{port}", key
    finally:
        service.stop()
        fivexx = sum(n for code, n in STATUSES.items() if code >= 500)
        TIMINGS.append(f"schemathesis: {sum(STATUSES.values())} requests, "
                       f"{fivexx} answered 5xx; statuses {dict(sorted(STATUSES.items()))}")


def test_no_operation_answers_5xx(live_api: tuple[str, str]) -> None:
    """Every operation of /openapi.json, with and without the key (schemathesis's
    pytest plugin does not run under pytest 9, so the strategies are driven directly)."""
    base_url, key = live_api
    schema = schemathesis.openapi.from_url(f"{base_url}/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 8
    failures: list[tuple[str, str, int, str]] = []

    for operation in operations:
        @given(case=operation.as_strategy())
        @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck), phases=[Phase.generate])
        def run(case) -> None:  # type: ignore[no-untyped-def]
            for headers in ({"X-API-Key": key}, {}):
                response = case.call(base_url=base_url, headers=headers, timeout=30)
                STATUSES[response.status_code] += 1
                if response.status_code >= 500:
                    failures.append((case.method, case.formatted_path, response.status_code,
                                     response.text[:300]))

        run()
    assert not failures, failures[:5]

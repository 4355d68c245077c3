"""Design exploration in a real browser: the thickness slider creates a variant job
(``POST /v1/jobs/{id}/variants``) shown next to the original, with compared figures.

Runs on the package fixture's succeeded corpus job (conftest.py).
"""

from __future__ import annotations

from typing import Any

import pytest

from tests.browser.conftest import TIMINGS, WebServer, checks_of, run_browser

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def test_thickness_slider_creates_a_variant_next_to_the_original(
        web_server: WebServer, main_run: dict[str, Any]) -> None:
    result = run_browser(web_server, "--phase", "variants", "--job", main_run["jobId"])
    checks = checks_of(result)
    for name in ("variant created: 202 with parent_id", "variant pane next to the original",
                 "variant job succeeded and is shown", "figures compare original and variant",
                 "no console errors"):
        assert checks.get(name) is True, name
    TIMINGS.append(f"web front end: variant x{result['variant']['thickness_scale']} "
                   f"-> shown next to the original {result['timings']['variantToViewS']:.1f} s")

"""The web front end in a real browser: upload, live progress, the 3D viewer, downloads,
cancel/delete, layouts at 1280x800 and 390x844, the server's error for a bad file.

Fixtures (one embedded ``to2cad serve``, one corpus job) live in conftest.py.
"""

from __future__ import annotations

from typing import Any

import pytest

from tests.browser.conftest import ARTIFACTS, checks_of

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def test_upload_progress_viewer_download_layouts(main_run: dict[str, Any]) -> None:
    checks = checks_of(main_run)
    for name in ("live progress seen and monotonic", "stage names shown",
                 "job row: succeeded at 100 %", "canvas renders non-blank",
                 "skeleton node drawn in thickness colours", "keyboard toggles layers",
                 "STEP download starts with ISO-10303-21", "a download button per artifact",
                 "cancel: job shows cancelled", "delete: job gone from the list and the API",
                 "1280x800 job page: no horizontal overflow",
                 "390x844 job page: no horizontal overflow", "390x844 home: no horizontal overflow",
                 "only same-origin requests (works offline)", "no console errors"):
        assert checks.get(name) is True, name
    assert main_run["canvas"]["fraction"] > 0.03
    assert (ARTIFACTS / "desktop-1280x800-job.png").is_file()
    print(f"upload -> first 3D view: {main_run['timings']['uploadToFirstViewS']:.1f} s")


def test_bad_file_shows_the_servers_error(main_run: dict[str, Any]) -> None:
    assert checks_of(main_run)["bad file: server message shown"] is True
    assert main_run["badFile"]["status"] == 415
    assert main_run["badFile"]["code"] == "unsupported_format"

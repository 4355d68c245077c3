"""The end-of-run summary line carries the stiffness ratio with its uncertainty and
says whether the difference exceeds it (only with a load case)."""

from __future__ import annotations

from pathlib import Path

from cli.summary import run_summary, summary_line

REPORT = {"strategy": "faceted", "n_faces": 10, "valid_solid": True,
          "volume_deviation_pct": 0.1, "distance": {"p95_mm": 0.1, "p95_pct_diag": 0.2}}


def _line(stiffness: dict | None) -> str:
    report = {**REPORT, **({"stiffness": stiffness} if stiffness is not None else {})}
    return summary_line(run_summary(report, command="reconstruct", seconds=1.0, out=Path("o"),
                                    outputs=[]))


def test_the_summary_says_the_ratio_its_error_bar_and_whether_it_is_exceeded() -> None:
    within = _line({"energy_ratio": 0.9995, "energy_ratio_uncertainty": 0.082,
                    "differs": False})
    assert "stiffness 1.000 ± 0.082 (within the FE error)" in within
    beyond = _line({"energy_ratio": 0.79, "energy_ratio_uncertainty": 0.05, "differs": True})
    assert "stiffness 0.790 ± 0.050 (differs beyond the FE error)" in beyond
    assert "no error estimate" in _line({"energy_ratio": 0.9, "differs": None})
    assert "stiffness" not in _line(None)

"""What ``to2cad reconstruct`` / ``variant`` tell at the end of a run, from report.json.

:func:`run_summary` picks the figures a user looks at first (strategy, faces, validity,
volume deviation, p95 distance, islands dropped and their volume, the edit check,
warnings, seconds) into one flat dict:
``--json`` prints it as one JSON object on stdout, and :func:`summary_line` makes the
line every run ends with on stderr.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["run_summary", "summary_line"]


def run_summary(report: Mapping[str, Any], *, command: str, seconds: float, out: Path,
                outputs: Sequence[Path]) -> dict[str, Any]:
    """The summary of a finished run (JSON-ready).

    report : the run's report.json; seconds : wall time of the command; out : the output
    folder; outputs : the files written there (``state/`` not included).
    """
    distance = report.get("distance") or {}
    islands = report.get("islands_dropped") or {}
    edits = report.get("edit_check") or {}
    stiffness = report.get("stiffness") or {}
    warnings = [str(w) for w in report.get("warnings", ())]
    return {
        "ok": True,
        "command": command,
        "strategy": report.get("strategy"),
        "n_faces": report.get("n_faces"),
        "faces_by_type": dict(report.get("faces_by_type") or {}),
        "valid_solid": report.get("valid_solid"),
        "volume_deviation_pct": report.get("volume_deviation_pct"),
        "compared_against": report.get("compared_against"),
        "p95_mm": distance.get("p95_mm"),
        "p95_pct_diag": distance.get("p95_pct_diag"),
        "islands_dropped": islands.get("count", 0),
        "islands_dropped_mm3": islands.get("volume_mm3", 0.0),
        "edit_check": edits.get("passed"),
        "stiffness_ratio": stiffness.get("energy_ratio"),
        "stiffness_uncertainty": stiffness.get("energy_ratio_uncertainty"),
        "stiffness_differs": stiffness.get("differs"),
        "n_warnings": len(warnings),
        "warnings": warnings,
        "seconds": round(seconds, 2),
        "out": str(out),
        "outputs": [str(p) for p in outputs],
    }


def summary_line(summary: Mapping[str, Any]) -> str:
    """One line: ``to2cad: done in 74.2 s: polygonal, 46 faces, valid solid, volume
    deviation +0.12 %, p95 0.20 % of the diagonal (0.31 mm), 0 islands dropped, edit
    check passed, stiffness 0.982 ± 0.021 (within the FE error), 2 warnings`` (dropped
    islands with their volume; stiffness only with a load case)."""
    parts = [f"{summary['strategy']}", f"{summary['n_faces']} faces",
             "valid solid" if summary["valid_solid"] else "NOT a valid solid",
             f"volume deviation {_signed(summary['volume_deviation_pct'])} %",
             f"p95 {_plain(summary['p95_pct_diag'], 2)} % of the diagonal "
             f"({_plain(summary['p95_mm'], 3)} mm)",
             _islands(summary), *_edits(summary),
             *_stiffness(summary),
             f"{summary['n_warnings']} warning{_s(summary['n_warnings'])}"]
    return f"to2cad: done in {summary['seconds']:.1f} s: " + ", ".join(parts)


def _islands(summary: Mapping[str, Any]) -> str:
    """``0 islands dropped`` / ``3 islands dropped (12.5 mm³)``."""
    n = summary["islands_dropped"]
    volume = summary.get("islands_dropped_mm3") or 0.0
    return f"{n} island{_s(n)} dropped" + (f" ({volume:.4g} mm³)" if n else "")


def _edits(summary: Mapping[str, Any]) -> list[str]:
    """``edit check passed`` / ``edit check FAILED``; nothing when the report has none."""
    passed = summary.get("edit_check")
    if passed is None:
        return []
    return ["edit check passed" if passed else "edit check FAILED"]


def _stiffness(summary: Mapping[str, Any]) -> list[str]:
    """``stiffness 0.982 ± 0.021 (within the FE error)``; nothing without a load case."""
    ratio = summary.get("stiffness_ratio")
    if ratio is None:
        return []
    unc = summary.get("stiffness_uncertainty")
    if unc is None:
        return [f"stiffness {ratio:.3f} (no error estimate)"]
    word = "differs beyond" if summary.get("stiffness_differs") else "within"
    return [f"stiffness {ratio:.3f} ± {unc:.3f} ({word} the FE error)"]


def _signed(value: float | None) -> str:
    return "n/a" if value is None else f"{value:+.2f}"


def _plain(value: float | None, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _s(count: int) -> str:
    return "" if count == 1 else "s"

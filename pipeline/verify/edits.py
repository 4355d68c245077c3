"""The verify stage's edit check: do a CAD user's first edits work on the STEP?

report.json ``edit_check``: the split at the centre plane (common and cut with a
half-space: both valid, volumes adding up to the whole within
``EDIT_SPLIT_MAX_SUM_ERROR_PCT``) and a hole drilled through (valid, less volume), from
:func:`pipeline.kernels.edits.first_edits` under ``EDIT_CHECK_TIMEOUT_S``; ``passed``
and, when not, the reasons (a warning of the job, never a failed job).

The child needs only the STEP: :func:`start_edit_check` starts it as soon as the
reconstruction is accepted, so it runs on the other core while export meshes, and
:meth:`PendingEdits.report` collects it in the verify stage (``seconds`` is the child's
time from its start, ``seconds_waited`` what the verify stage waited for it).
"""

from __future__ import annotations

import time
from typing import Any

from pipeline.errors import ExportFailed
from pipeline.kernels.edits import start_first_edits
from pipeline.progress import ProgressFn, guard
from pipeline.tolerances import EDIT_CHECK_TIMEOUT_S, EDIT_SPLIT_MAX_SUM_ERROR_PCT

__all__ = ["PendingEdits", "edit_check", "edit_failures", "edit_warnings", "start_edit_check"]


def edit_check(step: bytes, *, timeout_s: float = EDIT_CHECK_TIMEOUT_S,
               on_step: ProgressFn | None = None) -> dict[str, Any]:
    """report.json's ``edit_check`` of the solid in ``step``: {passed, failures, seconds,
    seconds_waited, split, drill} (see
    :func:`pipeline.kernels.edits.first_edits_in_process`), or {passed: False,
    failures: [why], seconds, seconds_waited} when the edits did not finish."""
    with start_edit_check(step, timeout_s=timeout_s) as pending:
        return pending.report(on_step=on_step)


class PendingEdits:
    """The edit check of one STEP, running in its child process (a context manager:
    leaving the ``with`` block before :meth:`report` kills the child)."""

    def __init__(self, step: bytes, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._t0 = time.perf_counter()
        self._call = start_first_edits(step, timeout_s=timeout_s)

    def report(self, *, on_step: ProgressFn | None = None) -> dict[str, Any]:
        """Wait for the child; the ``edit_check`` report (see :func:`edit_check`)."""
        waited = time.perf_counter()
        progress = guard(on_step)
        try:
            facts = self._call.result(
                on_step=lambda name, f: progress(f"edit check: {name}", f))
        except ExportFailed as exc:
            why = exc.message if "did not finish" not in exc.message else \
                f"the edits did not finish within {self.timeout_s:g} s"
            return {"passed": False, "failures": [why], **self._seconds(waited)}
        failures = edit_failures(facts)
        return {"passed": not failures, "failures": failures, **self._seconds(waited),
                **facts}

    def _seconds(self, waited: float) -> dict[str, float]:
        now = time.perf_counter()
        return {"seconds": now - self._t0, "seconds_waited": now - waited}

    def __enter__(self) -> PendingEdits:
        return self

    def __exit__(self, *exc: object) -> None:
        self._call.close()


def start_edit_check(step: bytes, *, timeout_s: float = EDIT_CHECK_TIMEOUT_S) -> PendingEdits:
    """Start the edit check of ``step`` in its child process and return at once."""
    return PendingEdits(step, timeout_s)


def edit_failures(facts: dict[str, Any]) -> list[str]:
    """Why the edits in ``facts`` do not count as working (empty when they do)."""
    out = []
    split, drill = facts["split"], facts["drill"]
    if "error" in split:
        out.append(f"splitting at the {split['axis']} = {split['at_mm']:.4g} mm plane: "
                   f"{split['error']}")
    else:
        for half in ("common", "cut"):
            if not split[f"{half}_valid"]:
                out.append(f"the {half} with the half-space at {split['axis']} = "
                           f"{split['at_mm']:.4g} mm is not a valid solid")
        error = split["sum_error_pct"]
        if error is None or abs(error) > EDIT_SPLIT_MAX_SUM_ERROR_PCT:
            out.append(f"the two halves' volumes add up to the whole within {error:+.4f} % "
                       f"(limit {EDIT_SPLIT_MAX_SUM_ERROR_PCT} %)" if error is not None
                       else "the solid has no volume to split")
    if "error" in drill:
        out.append(f"drilling along {drill['axis']}: {drill['error']}")
    else:
        if not drill["valid"]:
            out.append("the drilled solid is not valid")
        if not drill["removed_mm3"] > 0.0:
            out.append(f"drilling removed no material ({drill['removed_mm3']:.4g} mm³)")
    return out


def edit_warnings(report: dict[str, Any]) -> list[str]:
    """The job's warning sentences for an ``edit_check`` report (none when it passed)."""
    if report["passed"]:
        return []
    return [f"a CAD user's first edits fail on the STEP: {'; '.join(report['failures'])}"]

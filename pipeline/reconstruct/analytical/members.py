"""The analytical strategy's members, their volume estimate and its CPU budget.

A *member* is what the strategy builds one solid for: a plate-sized medial sheet (a
thickened mid-surface) or a strut (a variable-radius sweep). Before any kernel call,
the members' volume is estimated — per plate the area of its footprint
(:func:`.plates.footprint_loops`) times its median thickness 2r, per strut ∫ π r² along
its curve plus the end caps its sweep adds — and a build that cannot land within the
volume gate is refused with the figure (:func:`refuse_by_volume`). :class:`CpuBudget`
stops the attempt once it has spent its CPU seconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pipeline.decompose.sheets import Strut
from pipeline.reconstruct.contract import StrategyRefused
from pipeline.tolerances import GATE_MAX_VOLUME_DEVIATION_PCT

__all__ = ["Member", "strut_member", "refuse_by_volume", "CpuBudget",
           "ESTIMATE_SLACK_PCT", "CPU_BUDGET_S"]

#: The estimate is refused when it misses the input volume by more than the volume gate
#: plus this (its own error: rasterised footprints, one thickness per sheet).
ESTIMATE_SLACK_PCT = 9.0
#: The attempt's CPU budget (s) on an input of ``CPU_BUDGET_TRIANGLES`` triangles; larger
#: inputs get proportionally more.
CPU_BUDGET_S = 30.0
CPU_BUDGET_TRIANGLES = 200_000


@dataclass(frozen=True)
class Member:
    """One sheet or strut of the decomposition as the strategy sees it.

    id : ``sheet_k`` / ``strut_k`` (k: its index in the decomposition); kind : ``sheet`` or
    ``strut``; n_points : its medial points; size : footprint area (mm², sheet) or curve
    length (mm, strut); thickness_mm : mean 2r; volume_mm3 : the estimate; built : whether
    the strategy builds it; reason : why not (None when built).
    """

    id: str
    kind: str
    n_points: int
    size: float
    thickness_mm: float
    volume_mm3: float
    built: bool = True
    reason: str | None = None

    def skipped(self, reason: str) -> Member:
        return replace(self, built=False, reason=reason)

    def as_dict(self) -> dict[str, Any]:
        size_key = "area_mm2" if self.kind == "sheet" else "length_mm"
        return {"id": self.id, "kind": self.kind, "medial_points": self.n_points,
                size_key: round(self.size, 2), "mean_thickness_mm": round(self.thickness_mm, 3),
                "volume_estimate_mm3": round(self.volume_mm3, 1), "built": self.built,
                "reason": self.reason}


def strut_member(k: int, strut: Strut) -> Member:
    """The member of decomposition strut ``k``: ∫ π r² ds (trapezoids) plus a cylinder of
    one end radius at each end (the sweep's extension, :mod:`.strut`)."""
    seg = np.linalg.norm(np.diff(strut.centers, axis=0), axis=1)
    area = np.pi * strut.radii ** 2
    volume = float(np.sum(0.5 * (area[1:] + area[:-1]) * seg))
    volume += float(np.pi * (strut.radii[0] ** 3 + strut.radii[-1] ** 3))
    return Member(f"strut_{k}", "strut", int(len(strut.points)), float(seg.sum()),
                  2.0 * float(np.mean(strut.radii)), volume)


def refuse_by_volume(members: list[Member], input_volume_mm3: float,
                     details: dict[str, Any]) -> float:
    """The built members' estimated volume deviation from the input (%); raises
    :class:`StrategyRefused` when it lies beyond the volume gate plus
    ``ESTIMATE_SLACK_PCT``."""
    estimate = sum(m.volume_mm3 for m in members if m.built)
    dev = 100.0 * (estimate / input_volume_mm3 - 1.0) if input_volume_mm3 > 0 else -100.0
    limit = GATE_MAX_VOLUME_DEVIATION_PCT + ESTIMATE_SLACK_PCT
    if abs(dev) > limit:
        n_built = sum(m.built for m in members)
        raise StrategyRefused(
            f"volume estimate: the {n_built} members built would hold about {estimate:.0f} "
            f"mm³ of the input's {input_volume_mm3:.0f} mm³ ({dev:+.0f} %; refused beyond "
            f"±{limit:.0f} %)", details)
    return dev


class CpuBudget:
    """The CPU seconds an attempt may spend (``time.process_time``, all threads):
    :meth:`check` raises :class:`StrategyRefused` ("time budget") once they are spent."""

    def __init__(self, n_triangles: int, details: dict[str, Any]) -> None:
        self.limit_s = CPU_BUDGET_S * max(1.0, n_triangles / CPU_BUDGET_TRIANGLES)
        self.details = details
        self._start = time.process_time()

    @property
    def spent_s(self) -> float:
        return time.process_time() - self._start

    def check(self, step: str) -> None:
        spent = self.spent_s
        if spent > self.limit_s:
            raise StrategyRefused(f"time budget: {spent:.1f} s CPU spent by {step} "
                                  f"(budget {self.limit_s:.0f} s)", self.details)

"""Stage 2 — prepare: repair and decimate to a closed, outward-oriented mesh.

Repair and quadric edge-collapse decimation (Garland & Heckbert 1997) are done
with pymeshlab. A mesh larger than ``fit_faces`` is decimated in two steps, first
to ``fit_faces`` — the copy ideal-geometry detection fits on (``fit_surface``),
so that it need not decimate the same mesh again — then on to the target.

The result is checked here rather than trusted: every edge must have exactly two
faces with opposite winding, no face may intersect another, every outer shell
must have positive and every cavity negative volume, and the volume may differ from
the input's by at most ``PREPARE_MAX_VOLUME_CHANGE_PCT`` (the faceted solid is this
mesh: it decimates as far as the volume gate allows, not to a fixed count). A failed
check retries with a gentler decimation (from the repaired mesh when the fit copy gave
none) and finally keeps the repaired mesh undecimated (or, when that is too large, the
closed candidate nearest the input's volume), with a warning. The report gives the
volume change by step (repair, decimate) and in all.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pipeline.core.mesh import Mesh
from pipeline.core.meshops import (
    check_closed_mesh,
    decimate,
    orient_outward,
    repair,
    surface_deviation,
)
from pipeline.core.topology import Body, edge_stats, split_bodies
from pipeline.errors import ReconstructionFailed
from pipeline.tolerances import (
    MAX_FIT_FACES,
    MAX_UNDECIMATED_FACES,
    PREPARE_MAX_VOLUME_CHANGE_PCT,
    PREPARE_VOLUME_WARN_FRACTION,
)

__all__ = ["PrepareResult", "prepare"]

#: Decimation targets tried in turn, as multiples of the requested target (the last ones
#: when a coarser mesh loses too much volume: a perforated plate lost 4.9 % at 3,000).
_TARGET_MULTIPLIERS = (1.0, 1.5, 2.5, 4.0, 6.5, 10.0)


@dataclass(frozen=True)
class PrepareResult:
    """Output of :func:`prepare`.

    mesh : the mesh to reconstruct (closed, outward, decimated), mm.
    bodies : its bodies.
    reference : what the reconstruction is judged against — the input mesh when
        it was closed, else the repaired input (a volume and a two-sided distance
        are not defined for an open surface).
    fit_surface : the repaired input decimated to ``fit_faces`` (the surface
        :func:`pipeline.decompose.ideal.detect_ideal_geometry` fits primitives on), None when
        the input had no more faces than that.
    """

    mesh: Mesh
    bodies: tuple[Body, ...]
    reference: Mesh
    report: dict[str, Any] = field(default_factory=dict)
    fit_surface: Mesh | None = None


def prepare(
    mesh: Mesh,
    target_faces: int,
    *,
    fit_faces: int = MAX_FIT_FACES,
    on_step: Callable[[str, float], None] | None = None,
) -> PrepareResult:
    """Repair ``mesh`` and decimate it to about ``target_faces`` triangles.

    Parameters
    ----------
    mesh : closed (or nearly closed) triangle mesh, mm.
    target_faces : requested triangle count; meshes already at or below it are
        only repaired.
    fit_faces : size of ``fit_surface`` (meshes above it are decimated through it).
    on_step : optional ``(sub_step, fraction_of_stage)`` callback.

    Raises
    ------
    ReconstructionFailed
        If even the repaired, undecimated mesh is not closed and oriented.
    """
    t0 = time.perf_counter()
    warnings: list[str] = []
    _step(on_step, "repair", 0.0)
    repaired = orient_outward(repair(mesh))
    stats = edge_stats(repaired.faces)
    if not stats.is_closed_oriented:
        raise ReconstructionFailed(
            "The mesh could not be repaired into a closed surface "
            f"({stats.n_boundary} open, {stats.n_nonmanifold} non-manifold, "
            f"{stats.n_misoriented} misoriented edges)."
        )
    t_repair = time.perf_counter() - t0
    input_stats = edge_stats(mesh.faces)
    reference = mesh if input_stats.is_closed else repaired
    if not input_stats.is_closed:
        warnings.append(
            f"the input was not closed ({input_stats.n_boundary} open, "
            f"{input_stats.n_nonmanifold} non-manifold edges); repair closed it and the "
            "result is compared against the repaired mesh")
    chosen = repaired
    volume_in = _abs_body_volume(reference)
    attempts: list[dict[str, Any]] = []
    fit_surface = None
    if repaired.n_faces > fit_faces:
        _step(on_step, "decimate", 0.1)
        fit_surface = orient_outward(decimate(repaired, fit_faces))
    if repaired.n_faces > target_faces:
        decimated, nearest = None, None
        if fit_surface is not None and fit_surface.n_faces > target_faces:
            # a quadric collapse to the target from the fit copy costs ~0.6 s where one
            # from a 172k-face input costs 2.7 s (the copy is made anyway)
            decimated, nearest, attempts = _decimate_checked(fit_surface, target_faces,
                                                             volume_in, on_step)
        if decimated is None:
            decimated, closest, more = _decimate_checked(repaired, target_faces, volume_in,
                                                         on_step)
            attempts += more
            nearest = _nearer(closest, nearest, volume_in)
        if decimated is None and repaired.n_faces > MAX_UNDECIMATED_FACES:
            if nearest is None:
                raise ReconstructionFailed(
                    f"Decimating the mesh to about {target_faces} faces did not give a "
                    f"closed, self-intersection-free surface ({attempts[-1]['problem']}), "
                    f"and the undecimated mesh has too many faces ({repaired.n_faces}) for "
                    "a faceted solid.")
            warnings.append(f"no decimation kept the volume within "
                            f"{PREPARE_MAX_VOLUME_CHANGE_PCT} %; kept the closed one nearest "
                            f"it ({nearest.n_faces} faces)")
            decimated = nearest
        if decimated is None:
            warnings.append("decimation did not give a clean closed mesh within the volume "
                            "limit; kept the repaired mesh")
        else:
            chosen = decimated
    volume_repaired = _abs_body_volume(repaired)
    volume_out = _abs_body_volume(chosen)
    change = (volume_out - volume_in) / volume_in if volume_in else 0.0
    if abs(change) > PREPARE_VOLUME_WARN_FRACTION:
        warnings.append(f"repair/decimation changed the volume by {100 * change:+.2f} %")
    _step(on_step, "check", 0.95)
    report = {
        "n_faces_in": mesh.n_faces,
        "n_faces_repaired": repaired.n_faces,
        "n_faces_fit_surface": fit_surface.n_faces if fit_surface is not None else None,
        "n_faces": chosen.n_faces,
        "target_faces": target_faces,
        "decimation_attempts": attempts,
        "volume_change_pct": 100.0 * change,
        "volume_change_pct_by_step": {
            "repair": _pct(volume_repaired, volume_in),
            "decimate": _pct(volume_out, volume_repaired)},
        "input_closed": input_stats.is_closed,
        "surface_deviation_mm": surface_deviation(reference, chosen),
        "repair_seconds": t_repair,
        "warnings": warnings,
    }
    return PrepareResult(mesh=chosen, bodies=tuple(split_bodies(chosen)), reference=reference,
                         report=report, fit_surface=fit_surface)


def _decimate_checked(
    source: Mesh, target_faces: int, volume_mm3: float,
    on_step: Callable[[str, float], None] | None
) -> tuple[Mesh | None, Mesh | None, list[dict[str, Any]]]:
    """Decimate with growing targets until the result passes :func:`check_closed_mesh`
    and keeps the volume within ``PREPARE_MAX_VOLUME_CHANGE_PCT`` of ``volume_mm3``;
    (that mesh or None, the closed candidate nearest the volume or None, the attempts)."""
    attempts: list[dict[str, Any]] = []
    nearest = None
    for k, mult in enumerate(_TARGET_MULTIPLIERS):
        _step(on_step, "decimate", 0.2 + 0.7 * k / len(_TARGET_MULTIPLIERS))
        target = min(int(target_faces * mult), source.n_faces)
        candidate = orient_outward(decimate(source, target))
        problem = check_closed_mesh(candidate)
        change = _pct(_abs_body_volume(candidate), volume_mm3)
        if problem is None:
            nearest = _nearer(candidate, nearest, volume_mm3)
            if abs(change) > PREPARE_MAX_VOLUME_CHANGE_PCT:
                problem = f"the volume changed by {change:+.2f} %"
        attempts.append({"target_faces": target, "n_faces": candidate.n_faces,
                         "volume_change_pct": change, "problem": problem})
        if problem is None:
            return candidate, nearest, attempts
        if target >= source.n_faces:
            break
    return None, nearest, attempts


def _nearer(a: Mesh | None, b: Mesh | None, volume_mm3: float) -> Mesh | None:
    """Of two candidate meshes (either may be None), the one nearer ``volume_mm3``."""
    if a is None or b is None:
        return a if b is None else b
    return min(a, b, key=lambda m: abs(_abs_body_volume(m) - volume_mm3))


def _pct(value: float, reference: float) -> float:
    return 100.0 * (value - reference) / reference if reference else 0.0


def _abs_body_volume(mesh: Mesh) -> float:
    return float(sum(b.volume_mm3 for b in split_bodies(mesh)))


def _step(on_step: Callable[[str, float], None] | None, name: str, fraction: float) -> None:
    if on_step is not None:
        on_step(name, fraction)

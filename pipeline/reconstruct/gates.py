"""The quality gates of DESIGN §4, shared by every reconstruction strategy.

A strategy builds an OCC shape and hands it to a :class:`Judge`. The judge
applies the ideal geometry (exact holes and pads, see :mod:`pipeline.decompose.ideal`),
writes the STEP, re-reads it and evaluates every gate on the *re-read* shape:

- one valid (BRepCheck) closed solid per body, no free edges;
- positive volume, |volume − reference volume| ≤ 3 %;
- p95 two-sided distance ≤ 1 % of the reference's bbox diagonal;
- no two faces cut through each other (BRepCheck does not look; gmsh and a CAD
  system's booleans refuse them): the tessellation's crossing triangles
  (:mod:`pipeline.core.crossings`) name the suspect face pairs, crossings that stay
  within ``FACE_CROSSING_NOISE_FRACTION`` of the deflection of the boundary two faces
  share are tessellation noise, and OCC's checker confirms the others pair by pair,
  deepest first, until one is confirmed (:mod:`pipeline.kernels.facecheck`);
- gmsh can mesh every surface of the STEP (BRepCheck misses overlapping patches).

The distance and gmsh gates are expensive; they are only evaluated once the
solid gates hold (``full=False`` skips them on request).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.core.crossings import crossing_pairs, crossing_reach
from pipeline.core.distance import two_sided_distance
from pipeline.core.mesh import Mesh
from pipeline.core.meshops import merge_vertices
from pipeline.decompose.ideal import IdealGeometry, apply_ideal
from pipeline.kernels.facecheck import confirmed_crossing_pairs, first_crossing_pair
from pipeline.kernels.gmsh import start_surface_mesh_check, surface_mesh_verdict
from pipeline.kernels.occ import ShapeCheck, check_shape, read_step, tessellate_faces, write_step
from pipeline.tolerances import (
    FACE_CROSSING_CHECK_BUDGET_S,
    FACE_CROSSING_MAX_CHECK_COST,
    FACE_CROSSING_NOISE_FRACTION,
    FACE_CROSSING_WELD_FRACTION,
    FEA_ELEMENT_SIZE_FRACTION,
    GATE_MAX_P95_PCT_DIAG,
    GATE_MAX_VOLUME_DEVIATION_PCT,
    TESSELLATION_DEFLECTION_FRACTION,
)

__all__ = ["Gate", "Judge", "Judged", "gate", "solid_ok", "face_crossing_gate",
           "CrossingFaults", "crossing_faults"]

_EXPENSIVE = ("p95_pct_diag", "no_face_crossings", "gmsh_surface_mesh")


@dataclass(frozen=True)
class Gate:
    """One quality gate's verdict: ``value`` measured against ``limit`` (``detail``:
    JSON-ready facts behind it, None for most gates)."""

    name: str
    passed: bool
    value: Any
    limit: Any
    detail: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form in report.json's ``gates`` and ``attempts``."""
        return {"name": self.name, "passed": self.passed, "value": self.value,
                "limit": self.limit, **({} if self.detail is None else {"detail": self.detail})}


@dataclass(frozen=True)
class Judged:
    """One candidate solid after the STEP round trip.

    step : the STEP bytes the gates were evaluated on.
    shape : the re-read shape.
    check : BRepCheck facts about ``shape``.
    surface : its tessellation (mm), None when the solid gates failed.
    distance : two-sided distance statistics, {} when not evaluated.
    gates : the :class:`Gate` verdicts, in a fixed order.
    seconds : time the judging took.
    face_names : faces per ideal-geometry name; warnings : primitives left out.
    crossing_points : (n, 3) mm, where the faces of the suspect pairs of the crossing
        gate cross (empty when it passed or was not evaluated): for an in-place repair.
    """

    step: bytes
    shape: Any
    check: ShapeCheck
    surface: Mesh | None
    distance: dict[str, float]
    gates: tuple[Gate, ...]
    seconds: float
    face_names: dict[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    crossing_points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))

    @property
    def passed(self) -> bool:
        return all(g.passed for g in self.gates)

    @property
    def n_passed(self) -> int:
        return sum(g.passed for g in self.gates)

    @property
    def failed_gates(self) -> list[str]:
        return [g.name for g in self.gates if not g.passed]

    def gates_as_dicts(self) -> list[dict[str, Any]]:
        """``gates`` in their JSON form."""
        return [g.as_dict() for g in self.gates]


class Judge:
    """Evaluates candidate shapes against ``reference`` (closed, mm).

    Parameters
    ----------
    reference : the mesh the result must match (the input, or the thickness-scaled shape).
    n_bodies : the number of solids expected.
    ideal : exact primitives fused/cut into every candidate before writing (may be empty).
    product_name : STEP product name.
    """

    def __init__(self, reference: Mesh, n_bodies: int, *, ideal: IdealGeometry | None = None,
                 product_name: str = "to2cad_part") -> None:
        self.reference = reference
        self.n_bodies = n_bodies
        self.ideal = ideal if ideal is not None else IdealGeometry()
        self.product_name = product_name
        self.diag = reference.bbox_diagonal_mm

    def __call__(self, shape: Any, *, full: bool = True, pcurves: bool | None = None) -> Judged:
        """Judge ``shape``; ``full=False`` stops after the solid gates; ``pcurves``
        overrides whether the STEP carries edge p-curves (curved faces want them)."""
        t0 = time.perf_counter()
        shape, face_names, warnings = apply_ideal(shape, self.ideal)
        options: dict[str, Any] = {} if pcurves is None else {"pcurves": pcurves}
        step = write_step(shape, product_name=self.product_name, face_names=face_names,
                          **options)
        reread = read_step(step)
        check = check_shape(reread)
        reason = "not evaluated (solid gates failed)" if full else "not evaluated"
        gates = (*self._solid_gates(check),
                 gate("p95_pct_diag", False, reason, GATE_MAX_P95_PCT_DIAG),
                 gate("no_face_crossings", False, reason, 0),
                 gate("gmsh_surface_mesh", False, reason, True))
        counts = {name: len(faces) for name, faces in face_names.items()}
        judged = Judged(step, reread, check, None, {}, gates, time.perf_counter() - t0, counts,
                        tuple(f"ideal geometry: {w}" for w in warnings))
        return self.finish(judged) if full else judged

    def finish(self, judged: Judged) -> Judged:
        """Evaluate the distance and gmsh gates of a candidate whose solid gates hold."""
        solid = tuple(g for g in judged.gates if g.name not in _EXPENSIVE)
        if not all(g.passed for g in solid) or judged.surface is not None:
            return judged
        t0 = time.perf_counter()
        # gmsh's surface mesh needs only the STEP: its child runs on the other core while
        # this process tessellates, measures the distance and looks for crossing faces
        with start_surface_mesh_check(judged.step,
                                      FEA_ELEMENT_SIZE_FRACTION * self.diag) as gmsh_check:
            surface, face_of = tessellate_faces(judged.shape,
                                                TESSELLATION_DEFLECTION_FRACTION * self.diag)
            distance = two_sided_distance(self.reference, surface)
            crossings, suspects = _crossing_gate(judged.shape, surface, face_of,
                                                 diag_mm=self.diag)
            gmsh_ok, gmsh_msg = surface_mesh_verdict(gmsh_check)
        gates = (
            *solid,
            gate("p95_pct_diag", distance["p95_pct_diag"] <= GATE_MAX_P95_PCT_DIAG,
                 distance["p95_pct_diag"], GATE_MAX_P95_PCT_DIAG),
            crossings,
            gate("gmsh_surface_mesh", gmsh_ok, gmsh_msg, True),
        )
        warnings = judged.warnings
        detail = crossings.detail or {}
        if crossings.passed and detail["n_unconfirmed"]:
            warnings += (f"{detail['n_unconfirmed']} of {detail['n_suspect_face_pairs']} face "
                         "pairs whose tessellations cross were not checked exactly (over the "
                         "check's time or cost limit): the faces may cut through each other",)
        points = np.empty((0, 3)) if crossings.passed else suspects.points_of(
            tuple(suspects.pairs))
        return replace(judged, surface=surface, distance=distance, gates=gates,
                       crossing_points=points,
                       warnings=warnings, seconds=judged.seconds + time.perf_counter() - t0)

    def _solid_gates(self, check: ShapeCheck) -> tuple[Gate, ...]:
        v_ref = abs(self.reference.volume_mm3)
        dev = 100.0 * (check.volume_mm3 - v_ref) / v_ref
        return (
            gate("valid_solid", check.valid, check.valid, True),
            gate("solids_per_body", check.n_solids == self.n_bodies, check.n_solids,
                 self.n_bodies),
            gate("no_free_edges", check.closed, check.n_free_edges, 0),
            gate("positive_volume", check.volume_mm3 > 0, check.volume_mm3, "> 0"),
            gate("volume_deviation_pct", abs(dev) <= GATE_MAX_VOLUME_DEVIATION_PCT, dev,
                 GATE_MAX_VOLUME_DEVIATION_PCT),
        )


def face_crossing_gate(shape: Any, surface: Mesh, face_of: np.ndarray, *,
                       diag_mm: float) -> Gate:
    """The ``no_face_crossings`` gate of ``shape`` from its tessellation ``surface``
    (:func:`pipeline.kernels.occ.tessellate_faces` at ``TESSELLATION_DEFLECTION_FRACTION``
    of ``diag_mm``; ``face_of``: each triangle's face). Value: the face pairs confirmed
    to cross (the check stops at the first); detail: what was found on the way."""
    return _crossing_gate(shape, surface, face_of, diag_mm=diag_mm)[0]


def _crossing_gate(shape: Any, surface: Mesh, face_of: np.ndarray, *,
                   diag_mm: float) -> tuple[Gate, _Suspects]:
    t0 = time.perf_counter()
    suspects = _suspects(surface, face_of, diag_mm)
    verdict = first_crossing_pair(shape, suspects.pairs, budget_s=FACE_CROSSING_CHECK_BUDGET_S,
                                  max_cost=FACE_CROSSING_MAX_CHECK_COST)
    pair = verdict.crossing
    detail = {"n_crossing_triangle_pairs": suspects.n_triangle_pairs,
              "n_face_pairs_crossing": len(suspects.reach),
              "n_suspect_face_pairs": len(suspects.pairs), "noise_mm": suspects.noise_mm,
              "n_checked": verdict.n_checked,
              "n_unconfirmed": verdict.n_refused + verdict.out_of_time,
              "crossing_faces": None if pair is None else list(pair),
              "crossing_reach_mm": None if pair is None else suspects.reach[pair],
              "n_faults": verdict.n_faults, "seconds": time.perf_counter() - t0}
    return Gate("no_face_crossings", pair is None, 0 if pair is None else 1, 0, detail), suspects


@dataclass(frozen=True)
class CrossingFaults:
    """The face pairs of a shape that BOPAlgo confirms to cut through each other.

    points : (n, 3) mm, the ends of their tessellations' crossing segments (where an
        in-place repair should act); pairs : the confirmed face pairs;
    n_suspects : face pairs whose crossings reach beyond the noise; n_unconfirmed :
        suspects over the check's time or cost limit; seconds : the whole check.
    """

    points: np.ndarray
    pairs: tuple[tuple[int, int], ...]
    n_suspects: int
    n_unconfirmed: int
    seconds: float

    def __bool__(self) -> bool:
        return bool(self.pairs)


def crossing_faults(shape: Any, *, diag_mm: float, confirm: bool = True) -> CrossingFaults:
    """Every confirmed crossing of ``shape``'s faces, with where it is: the gate's test
    (same tessellation, noise and BOPAlgo limits) without stopping at the first, for a
    strategy to repair its candidate before the judge sees it. ``confirm=False`` takes
    every suspect pair as crossing (no BOPAlgo call: the cheap first look)."""
    t0 = time.perf_counter()
    surface, face_of = tessellate_faces(shape, TESSELLATION_DEFLECTION_FRACTION * diag_mm)
    suspects = _suspects(surface, face_of, diag_mm)
    if not confirm:
        pairs = tuple(suspects.pairs)
        return CrossingFaults(suspects.points_of(pairs), pairs, len(pairs), 0,
                              time.perf_counter() - t0)
    verdicts = confirmed_crossing_pairs(shape, suspects.pairs,
                                        budget_s=FACE_CROSSING_CHECK_BUDGET_S,
                                        max_cost=FACE_CROSSING_MAX_CHECK_COST)
    confirmed = tuple(v.crossing for v in verdicts if v.crossing is not None)
    last = verdicts[-1]
    return CrossingFaults(suspects.points_of(confirmed), confirmed, len(suspects.pairs),
                          last.n_refused + last.out_of_time, time.perf_counter() - t0)


@dataclass(frozen=True)
class _Suspects:
    """Face pairs whose tessellations cross beyond ``noise_mm`` of their shared boundary,
    deepest first (``pairs``), every crossing pair's ``reach`` (mm), and the crossing
    segments with the (lower, higher) face pair of each."""

    pairs: list[tuple[int, int]]
    reach: dict[tuple[int, int], float]
    noise_mm: float
    n_triangle_pairs: int
    segments: np.ndarray
    segment_pairs: np.ndarray

    def points_of(self, pairs: tuple[tuple[int, int], ...]) -> np.ndarray:
        """(n, 3) ends of the crossing segments of ``pairs``."""
        if not pairs:
            return np.empty((0, 3))
        want = np.isin(_pair_keys(self.segment_pairs), _pair_keys(np.array(pairs)))
        return self.segments[want].reshape(-1, 3)


def _suspects(surface: Mesh, face_of: np.ndarray, diag_mm: float) -> _Suspects:
    welded, _ = merge_vertices(surface.vertices, surface.faces,
                               tolerance_mm=FACE_CROSSING_WELD_FRACTION * diag_mm)
    crossings = crossing_pairs(welded, face_of)
    reach = crossing_reach(welded, face_of, crossings)
    noise_mm = FACE_CROSSING_NOISE_FRACTION * TESSELLATION_DEFLECTION_FRACTION * diag_mm
    suspects = sorted((p for p, r in reach.items() if r > noise_mm), key=lambda p: -reach[p])
    la, lb = face_of[crossings.tri_a], face_of[crossings.tri_b]
    segment_pairs = np.stack([np.minimum(la, lb), np.maximum(la, lb)], axis=1)
    return _Suspects(suspects, reach, noise_mm, len(crossings), crossings.segments,
                     segment_pairs)


def _pair_keys(pairs: np.ndarray) -> np.ndarray:
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return pairs[:, 0] * (1 << 31) + pairs[:, 1]


def solid_ok(check: ShapeCheck, n_bodies: int) -> bool:
    """One valid closed solid per body."""
    return check.valid and check.closed and check.n_solids == n_bodies


def gate(name: str, passed: bool, value: Any, limit: Any) -> Gate:
    return Gate(name, bool(passed), value, limit)

"""The pipeline's entry points: bytes + params in, artifacts + report out.

- :func:`run_pipeline` — every stage, what the worker task and the CLI call;
- :func:`run_variant` — reconstruct → export → verify from a stored :class:`Analysis`;
- :func:`medial_only` — ingest → prepare → medial (``to2cad medial``);
- :func:`compile_kernels` — compiles every stage's numba kernels once (worker start-up,
  the image build).

They are pure: no files outside private temp dirs, no DB, no network; they never mutate
their inputs.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from pipeline.analysis import Analysis, analysis_to_bytes
from pipeline.core.mesh import Mesh
from pipeline.decompose.ideal import (
    IdealGeometry,
    grown_with_walls,
    hole_cuts,
    on_primitives,
)
from pipeline.decompose.sheets import Decomposition
from pipeline.decompose.stage import run_decompose
from pipeline.errors import ExportFailed, PipelineError, ReconstructionFailed
from pipeline.export.fea.sizing import fea_sizing
from pipeline.export.preview import preview_ghost
from pipeline.export.stage import export
from pipeline.ingest.loadcase import LoadCase, parse_load_case
from pipeline.ingest.stage import ingest
from pipeline.medial.axis import MedialAxis, axis_to_npz, skeleton_ply
from pipeline.medial.stage import MEDIAL_NPZ, SKELETON_PLY, run_medial
from pipeline.params import ReconstructParams, Strategy
from pipeline.prepare import PrepareResult, prepare
from pipeline.progress import ProgressAbort, guard, reraise_if_host
from pipeline.reconstruct.contract import ReconstructInputs
from pipeline.reconstruct.polygonal.quadmesh import QuadLayout
from pipeline.reconstruct.stage import Reconstruction, reconstruct
from pipeline.reconstruct.thicken import scaled_shape
from pipeline.verify.edits import PendingEdits, edit_warnings, start_edit_check
from pipeline.verify.extras import ProposalFE, verify_extras
from pipeline.verify.report import build_report, report_json
from pipeline.verify.report_html import render_report_html

__all__ = ["STAGES", "VARIANT_STAGES", "JobInputs", "PipelineOutput", "MedialOnly",
           "run_pipeline", "run_variant", "medial_only", "compile_kernels", "ARTIFACT_NAMES"]

STAGES = ("ingest", "prepare", "medial", "decompose", "reconstruct", "export", "verify")
#: the stages a variant job re-runs from a stored Analysis
VARIANT_STAGES = ("reconstruct", "export", "verify")
#: the stages ``to2cad medial`` runs (:func:`medial_only`)
MEDIAL_ONLY_STAGES = STAGES[:3]
#: a thickness variant's load-case regions grow by |s − 1| × this percentile of the
#: medial radii (its faces moved by (s − 1) r: the motor mount's 1.25 variant had 3 of
#: its 4 flange loads in no region, its flange face 0.5 mm above the 1 mm thin boxes)
LOAD_REGION_PAD_RADIUS_PERCENTILE = 95
ARTIFACT_NAMES = ("model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.bdf", "mesh.vtu",
                  "report.json", "report.html",
                  SKELETON_PLY, MEDIAL_NPZ)

#: the strategies that read ReconstructInputs.decomposition (auto may try analytical)
_DECOMPOSITION_STRATEGIES = (Strategy.AUTO, Strategy.ANALYTICAL)

# Share of the overall progress each stage covers (sums to 1), measured on corpus cases.
_WEIGHTS = {"ingest": 0.03, "prepare": 0.06, "medial": 0.06, "decompose": 0.02,
            "reconstruct": 0.48, "export": 0.3, "verify": 0.05}


@dataclass(frozen=True)
class JobInputs:
    """One job's input files (bytes)."""

    model: bytes
    model_filename: str = "model.stl"
    design_space: bytes | None = None
    non_design: bytes | None = None
    load_case: bytes | None = None


@dataclass(frozen=True)
class PipelineOutput:
    """Artifacts by file name (see ``ARTIFACT_NAMES``) and the report (= report.json).

    state : the run's :class:`Analysis` as bytes (``pipeline.analysis``), kept by
        the caller so a variant can start from it; not a user artifact (None from
        :func:`run_variant`, whose analysis is its parent's).
    """

    artifacts: Mapping[str, bytes]
    report: Mapping[str, Any]
    state: bytes | None = None


def run_pipeline(
    inputs: JobInputs,
    params: ReconstructParams,
    *,
    on_progress: Callable[[str, float], None] | None = None,
    on_warning: Callable[[str], None] | None = None,
) -> PipelineOutput:
    """Run ingest → prepare → medial → decompose → reconstruct → export → verify.

    ``on_progress(stage, overall_fraction)`` is called at each stage start and
    at sub-steps (``stage`` is then ``"<stage>: <sub-step>"``); ``on_warning(text)``
    once for each sentence of report.json's ``warnings``, at the end of the stage that
    recorded it (the CLI prints them as they come). Whatever either raises propagates
    unchanged and aborts the run.

    Raises
    ------
    InvalidInput
        Bad input or a bad load case (before any work).
    ReconstructionFailed / ExportFailed
        No strategy passed the gates, or writing an output failed.
    """
    load_case = _load_case(inputs)
    tracker = _Tracker(guard(on_progress), on_warning=on_warning)
    try:
        analysis = _analyse(inputs, params, tracker)
        built = _build(analysis, params, load_case, tracker)
    except ProgressAbort as abort:
        raise abort.original from None
    stored = replace(analysis, quad_layout=built.quad_layout, ghost=built.ghost,
                     proposal_fe=built.proposal_fe, fea_sizing=built.input_sizing)
    return replace(built.output, state=analysis_to_bytes(stored))


def run_variant(
    analysis: Analysis,
    inputs: JobInputs,
    params: ReconstructParams,
    on_progress: Callable[[str, float], None] | None = None,
    *,
    on_warning: Callable[[str], None] | None = None,
) -> PipelineOutput:
    """Re-run reconstruct → export → verify from a stored ``analysis`` with new ``params``.

    ``inputs`` are the original job's (for the load case); ``params`` must keep the
    options the analysis was computed with (units, island threshold, target faces, MAT
    method) — the caller checks that. Progress fractions cover the three stages only.
    What the analysis holds from its first job's export and verify is reused: the preview
    ghost, the input's tet sizing (for s = 1), and the proposal's stiffness analysis when
    its key (tet size, order, load case) is this run's (report.json
    ``stiffness.proposal.reused``). The proposal keeps the parent's load regions and the
    input's tet size; a thickness variant's reconstruction is sized by its own walls and
    solved under the widened regions.
    ``on_warning`` as in :func:`run_pipeline` (the analysis's own warnings first).
    Raises as :func:`run_pipeline` does.
    """
    load_case = _load_case(inputs)
    tracker = _Tracker(guard(on_progress), stages=VARIANT_STAGES, on_warning=on_warning)
    try:
        tracker.warn(_analysis_warnings(analysis))
        output = _build(analysis, params, load_case, tracker).output
    except ProgressAbort as abort:
        raise abort.original from None
    report = dict(output.report)
    report["variant_of_analysis"] = {"reused_stages": list(analysis.stages),
                                     "stages": dict(analysis.stages)}
    artifacts = dict(output.artifacts, **{"report.json": report_json(report)})
    return PipelineOutput(artifacts=MappingProxyType(artifacts),
                          report=MappingProxyType(report))


def _load_case(inputs: JobInputs) -> LoadCase | None:
    if inputs.load_case is None:
        return None
    return parse_load_case(inputs.load_case, model_filename=inputs.model_filename)


def _analyse(inputs: JobInputs, params: ReconstructParams, tracker: _Tracker) -> Analysis:
    with tracker.stage("ingest", ReconstructionFailed):
        ingested = ingest(inputs.model, inputs.model_filename, params)
        design_space = _optional_mesh(inputs.design_space, "design_space", params)
        non_design = _optional_mesh(inputs.non_design, "non_design", params)
    tracker.warn(ingested.report.get("warnings", ()))
    with tracker.stage("prepare", ReconstructionFailed):
        prepared = prepare(ingested.mesh, params.target_faces, on_step=tracker.sub("prepare"))
    tracker.warn(prepared.report.get("warnings", ()))
    with tracker.stage("medial", ReconstructionFailed):
        medial = run_medial(prepared.reference, params.mat_method,
                            on_step=tracker.sub("medial"))
    tracker.warn(medial.report.get("warnings", ()))
    with tracker.stage("decompose", ReconstructionFailed):
        parts = run_decompose(prepared.reference, medial.axis, design_space=design_space,
                              non_design=non_design, fit_surface=prepared.fit_surface,
                              on_step=tracker.sub("decompose"))
    return Analysis(ingested, prepared, medial, parts.ideal, parts.decomposition,
                    dict(tracker.stages))


def _analysis_warnings(analysis: Analysis) -> list[str]:
    """The warnings of the stages a stored analysis ran (ingest, prepare, medial)."""
    return [*analysis.ingested.report.get("warnings", ()),
            *analysis.prepared.report.get("warnings", ()),
            *analysis.medial.report.get("warnings", ())]


def _decomposition_report(analysis: Analysis) -> dict[str, Any]:
    dec = analysis.decomposition
    return dict(dec.report) if dec is not None else {}


def _optional_mesh(data: bytes | None, role: str, params: ReconstructParams) -> Mesh | None:
    """The design-space / non-design mesh of a job, in mm (None if not given)."""
    if data is None:
        return None
    return ingest(data, f"{role}.stl", params).mesh


@dataclass(frozen=True)
class _Shape:
    """What the reconstruction covers: the prepared input, or its thickness-scaled version.

    prepared : mesh/bodies to build, reference to judge against (``build_report`` takes
    its volume deviation from ``prepared.reference``); axis / surface : the medial axis
    (radii × s) and the MAT surface it indexes; artifacts : skeleton.ply / medial.npz of
    ``axis``; ideal : the ideal geometry to apply (holes grown with the walls when the
    shape was rebuilt from the balls,
    :func:`pipeline.decompose.ideal.grown_with_walls`); decomposition : sheets and struts of
    ``axis``; report : report.json's
    ``thickness_scale`` section (None when s = 1); quad_layout : the analysis's quad
    layout moved onto this shape (None without one).
    """

    prepared: PrepareResult
    axis: MedialAxis
    surface: Mesh | None
    artifacts: Mapping[str, bytes]
    ideal: IdealGeometry
    decomposition: Decomposition | None = None
    report: dict[str, Any] | None = None
    warnings: tuple[str, ...] = ()
    quad_layout: QuadLayout | None = None


def _shape_to_cover(analysis: Analysis, params: ReconstructParams,
                    on_step: Callable[[str, float], None]) -> _Shape:
    prepared, medial = analysis.prepared, analysis.medial
    scale = params.thickness_scale
    if scale == 1.0:
        return _Shape(prepared, medial.axis, medial.surface, medial.artifacts,
                      analysis.ideal, analysis.decomposition, quad_layout=analysis.quad_layout)
    if medial.surface is None:
        raise ReconstructionFailed("thickness_scale needs the medial stage's surface, "
                                   "which this analysis does not have.")
    # ideal geometry keeps its size: holes their diameter, flanges their plane
    pinned = on_primitives(medial.surface.vertices, analysis.ideal)
    grown = grown_with_walls(analysis.ideal, scale)
    scaled = scaled_shape(medial.surface, medial.axis, scale, params.target_faces,
                          pinned=pinned, holes=hole_cuts(grown), on_step=on_step)
    # Pinned, a hole's wall stays as it was (the walls around it blend to it); rebuilt
    # from the balls, it runs through the whole grown wall. Cutting the grown extent
    # into a pinned hole reached past it and broke the knuckle's solid.
    ideal = grown if scaled.surface is None else analysis.ideal
    input_volume = abs(prepared.reference.volume_mm3)
    scaled_volume = abs(scaled.prepared.reference.volume_mm3)
    report = {**{k: v for k, v in scaled.report.items() if k != "warnings"},
              "input_volume_mm3": input_volume,
              "scaled_reference_volume_mm3": scaled_volume,
              "scaled_reference_volume_change_pct": 100.0 * (scaled_volume / input_volume - 1.0)
              if input_volume else None}
    judged = replace(prepared, mesh=scaled.prepared.mesh, bodies=scaled.prepared.bodies,
                     reference=scaled.prepared.reference)
    artifacts = {SKELETON_PLY: skeleton_ply(scaled.axis), MEDIAL_NPZ: axis_to_npz(scaled.axis)}
    # the members keep their centres and their radii scale (no new decomposition); only
    # the analytical strategy reads them
    decomposition = analysis.decomposition.radii_scaled(scale) \
        if analysis.decomposition is not None and \
        params.strategy in _DECOMPOSITION_STRATEGIES else None
    layout = None
    if analysis.quad_layout is not None and scaled.surface is not None:
        on_step("carry quad layout", 0.1)
        layout = analysis.quad_layout.carried(medial.surface, scaled.surface)
    return _Shape(judged, scaled.axis, scaled.surface, artifacts, ideal, decomposition,
                  report, tuple(scaled.report.get("warnings", ())), layout)


@dataclass(frozen=True)
class _Built:
    """What reconstruct → export → verify made: the output, and for the stored analysis
    the quad layout of a polygonal solid (None for the other strategies), the preview
    ghost, the proposal's FE analysis (None without a load case or when it failed) and
    the input's tet sizing (None when the run covered a thickness-scaled shape)."""

    output: PipelineOutput
    quad_layout: QuadLayout | None
    ghost: Mesh
    proposal_fe: ProposalFE | None
    input_sizing: dict[str, Any] | None


def _build(analysis: Analysis, params: ReconstructParams, load_case: LoadCase | None,
           tracker: _Tracker) -> _Built:
    """reconstruct → export → verify of ``analysis`` with ``params``."""
    with tracker.stage("reconstruct", ReconstructionFailed):
        shape = _shape_to_cover(analysis, params, tracker.sub("reconstruct"))
        prepared = shape.prepared
        recon = reconstruct(ReconstructInputs(
            mesh=prepared.mesh, bodies=prepared.bodies, reference=prepared.reference,
            params=params, medial=shape.axis, mat_surface=shape.surface,
            ideal=shape.ideal, decomposition=shape.decomposition,
            quad_layout=shape.quad_layout),
            on_step=tracker.sub("reconstruct"))
    tracker.warn([*recon.report.get("warnings", ()), *shape.warnings])
    # the edit check needs only the STEP: it runs in its child on the other core while
    # export meshes (the box's 2.3 s check, 1.5 s of it the child's OCP import). (The
    # report's pictures drawn in a thread meanwhile made export 4-8 s slower at load 6:
    # the two threads queue for the GIL.)
    with start_edit_check(recon.step) as edits:
        return _export_and_verify(analysis, params, load_case, tracker, shape, recon, edits)


def _export_and_verify(analysis: Analysis, params: ReconstructParams,
                       load_case: LoadCase | None, tracker: _Tracker, shape: _Shape,
                       recon: Reconstruction, pending_edits: PendingEdits) -> _Built:
    """export → verify of the accepted ``recon`` (its edit check already started)."""
    ingested, medial, prepared = analysis.ingested, analysis.medial, shape.prepared
    # the proposal is the input: its load regions, tet size and FE result stay the parent's
    proposal_case = load_case
    if load_case is not None and shape.report is not None:
        # The variant's faces moved by up to (s − 1) r: its regions follow them.
        pad = abs(params.thickness_scale - 1.0) * float(
            np.percentile(medial.axis.radii, LOAD_REGION_PAD_RADIUS_PERCENTILE))
        load_case = load_case.widened(pad)
        shape.report["load_regions_widened_mm"] = pad
    with tracker.stage("export", ExportFailed):
        input_sizing = None
        if shape.report is None:  # the input itself: the first job's sizing
            sizing = input_sizing = _input_sizing(analysis, params.fea_element_size_mm)
        else:
            sizing = fea_sizing(prepared.mesh, params.fea_element_size_mm,
                                medial_radii=shape.axis.radii)
            if proposal_case is not None:  # like with like: the proposal's tet size
                sizing = _proposal_sized(sizing, _proposal_element_size(
                    analysis, params.fea_element_size_mm, None))
        ghost = analysis.ghost if analysis.ghost is not None else preview_ghost(
            ingested.raw_mesh)
        exported = export(recon.step, recon.surface, ingested.mesh, ghost_mesh=ghost,
                          fea_order=params.fea_order,
                          fea_element_size_mm=sizing["sizing"]["element_size_mm"],
                          skeleton=shape.axis, fallback_surface=prepared.mesh,
                          load_case=load_case, on_step=tracker.sub("export"))
    tracker.warn(exported.report.get("fea", {}).get("warnings", ()))
    with tracker.stage("verify", ExportFailed):
        # The verify stage's own time is measured up to here; report.json carries it.
        tracker.stages["verify"] = {"seconds": 0.0}
        t0 = time.perf_counter()
        extras = verify_extras(
            ingested.mesh, exported, load_case, sizing, proposal_load_case=proposal_case,
            proposal_element_size_mm=None if proposal_case is None
            else _proposal_element_size(analysis, params.fea_element_size_mm, input_sizing),
            stored_proposal=analysis.proposal_fe, on_step=tracker.sub("verify"))
        edits = pending_edits.report(on_step=tracker.sub("verify"))
        extra = {**extras.report, "edit_check": edits, "ideal_geometry": analysis.ideal.report,
                 "decomposition": _decomposition_report(analysis)}
        if shape.report is not None:
            extra["thickness_scale"] = _scale_report(shape.report, recon.check.volume_mm3)
        report = build_report(params, ingested, prepared, recon, exported, tracker.stages,
                              extra=extra,
                              extra_warnings=[*extras.warnings, *shape.warnings,
                                              *edit_warnings(edits)],
                              medial=medial.report,
                              compared_against=None if shape.report is None
                              else "thickness_scaled_input")
        report["stages"]["verify"]["seconds"] = time.perf_counter() - t0
        report["stages"]["verify"]["steps"] = tracker.steps_until_now()
        tracker.warn(report["warnings"])  # the verify stage's, and any a stage above missed
        page = render_report_html(report, input_mesh=ingested.mesh, reconstruction=recon.surface,
                                  energy_skin=extras.energy_skin,
                                  skeleton=(shape.axis.centers, shape.axis.radii))
        artifacts = {"model.step": recon.step, **exported.artifacts, **shape.artifacts,
                     "report.json": report_json(report), "report.html": page}
    tracker.progress("done", 1.0)
    output = PipelineOutput(artifacts=MappingProxyType(artifacts),
                            report=MappingProxyType(report))
    return _Built(output, recon.quad_layout, ghost, extras.proposal_fe, input_sizing)


def _input_sizing(analysis: Analysis, user_size_mm: float | None) -> dict[str, Any]:
    """:func:`fea_sizing` of the prepared input with ``user_size_mm``: the stored one when
    the first job's was made with the same user size (the same call), else computed."""
    stored = analysis.fea_sizing
    if stored is not None:
        basis = stored["sizing"].get("basis")
        stored_user = stored["sizing"]["element_size_mm"] if basis == "user" else None
        if stored_user == user_size_mm:
            return dict(stored)
    return fea_sizing(analysis.prepared.mesh, user_size_mm,
                      medial_radii=analysis.medial.axis.radii)


def _proposal_element_size(analysis: Analysis, user_size_mm: float | None,
                           input_sizing: dict[str, Any] | None) -> float:
    """The tet size (mm) of the proposal's stiffness analysis: the user's, else the one
    the input's own sizing gives. A thickness variant's thicker walls size its
    reconstruction's tets, not the proposal's: the proposal is its parent's."""
    if user_size_mm is not None:
        return float(user_size_mm)
    sizing = input_sizing if input_sizing is not None else _input_sizing(analysis, None)
    return float(sizing["sizing"]["element_size_mm"])


def _proposal_sized(sizing: dict[str, Any], proposal_mm: float) -> dict[str, Any]:
    """A thickness variant's ``fea_sizing`` with the proposal's tet size (the stiffness
    check compares meshes of one size; its own walls' size is kept as ``wall_based_mm``)."""
    own = sizing["sizing"]
    if abs(own["element_size_mm"] - proposal_mm) <= 1e-9 * proposal_mm:
        return sizing
    return {**sizing, "sizing": {**own, "element_size_mm": proposal_mm,
                                 "wall_based_mm": own["element_size_mm"],
                                 "basis": "proposal (stiffness check like with like)"}}


def _scale_report(section: dict[str, Any], volume_mm3: float) -> dict[str, Any]:
    """The ``thickness_scale`` section with the result's volume change vs the input."""
    input_volume = section["input_volume_mm3"]
    change = 100.0 * (volume_mm3 / input_volume - 1.0) if input_volume else None
    return {**section, "volume_mm3": volume_mm3, "volume_change_vs_input_pct": change}


class _Tracker:
    """Stage timing, overall-fraction progress and error conversion."""

    def __init__(self, progress: Callable[[str, float], None], *,
                 stages: tuple[str, ...] = STAGES,
                 on_warning: Callable[[str], None] | None = None) -> None:
        self.progress = progress
        self._on_warning = on_warning
        self._told: Counter[str] = Counter()
        self.stages: dict[str, dict[str, Any]] = {}
        self._steps: list[tuple[str, float]] = []  # (sub-step, start time) of the open stage
        self._start: dict[str, float] = {}
        self._width: dict[str, float] = {}
        total = sum(_WEIGHTS[name] for name in stages)
        acc = 0.0
        for name in stages:
            self._start[name] = acc
            self._width[name] = _WEIGHTS[name] / total
            acc += self._width[name]

    def sub(self, stage: str) -> Callable[[str, float], None]:
        base, width = self._start[stage], self._width[stage]

        def call(step: str, fraction: float) -> None:
            self._steps.append((step, time.perf_counter()))
            self.progress(f"{stage}: {step}", base + width * min(max(fraction, 0.0), 1.0))

        return call

    @contextmanager
    def stage(self, name: str, failure: type[PipelineError]) -> Iterator[None]:
        self.progress(name, self._start[name])
        t0 = time.perf_counter()
        self._steps = []
        try:
            yield
        except PipelineError:
            raise
        except Exception as exc:  # an unexpected OCC/gmsh/numpy failure: one sentence
            reraise_if_host(exc)
            raise failure(f"The {name} stage failed unexpectedly: "
                          f"{type(exc).__name__}: {str(exc)[:300]}") from exc
        if name != "verify":
            t1 = time.perf_counter()
            self.stages[name] = {"seconds": t1 - t0}
            if self._steps:
                self.stages[name]["steps"] = _step_seconds(self._steps, t1)

    def warn(self, warnings: Iterable[str]) -> None:
        """Pass each sentence of ``warnings`` not passed yet to ``on_warning`` (a sentence
        that ``warnings`` holds k times is passed until it has been passed k times)."""
        if self._on_warning is None:
            return
        seen: Counter[str] = Counter()
        for text in warnings:
            seen[text] += 1
            if seen[text] > self._told[text]:
                self._told[text] += 1
                try:
                    self._on_warning(text)
                except BaseException as exc:  # noqa: BLE001 - as guard(): carried unchanged
                    raise ProgressAbort(exc) from None

    def steps_until_now(self) -> dict[str, float]:
        """Seconds per sub-step of the open stage so far (the last one lasts until now)."""
        return _step_seconds(self._steps, time.perf_counter()) if self._steps else {}


def _step_seconds(steps: list[tuple[str, float]], end: float) -> dict[str, float]:
    """Seconds per sub-step, each lasting until the next one starts (repeats are summed)."""
    out: dict[str, float] = {}
    for (name, start), (_, stop) in zip(steps, [*steps[1:], ("", end)], strict=True):
        out[name] = out.get(name, 0.0) + stop - start
    return out


# -- ingest → prepare → medial only, and the kernels' warm-up ------------------------

@dataclass(frozen=True)
class MedialOnly:
    """skeleton_ply : the PLY bytes; summary : medial.json (n_points, seconds_mat,
    per-stage seconds, the medial report)."""

    skeleton_ply: bytes
    summary: dict[str, Any]


def medial_only(data: bytes, filename: str, params_kwargs: dict[str, Any], *,
                on_warning: Callable[[str], None] | None = None) -> MedialOnly:
    """Run the first stages and the MAT on STL ``data``; pipeline errors propagate.
    ``on_warning(text)`` gets each stage's warnings when the stage ends."""
    params = ReconstructParams(**params_kwargs)
    tracker = _Tracker(guard(None), stages=MEDIAL_ONLY_STAGES, on_warning=on_warning)
    try:
        with tracker.stage("ingest", ReconstructionFailed):
            ingested = ingest(data, filename, params)
        tracker.warn(ingested.report.get("warnings", ()))
        with tracker.stage("prepare", ReconstructionFailed):
            prepared = prepare(ingested.mesh, params.target_faces)
        tracker.warn(prepared.report.get("warnings", ()))
        with tracker.stage("medial", ReconstructionFailed):
            stage = run_medial(prepared.reference, params.mat_method)
        tracker.warn(stage.report.get("warnings", ()))
    except ProgressAbort as abort:
        raise abort.original from None
    report = stage.report
    summary = {
        "input": filename,
        "mat_method": params.mat_method.value,
        "n_points": report["n_points"],
        "seconds_mat": report["seconds_mat"],
        "stages": dict(tracker.stages),
        "medial": {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in report.items()},
    }
    return MedialOnly(skeleton_ply=stage.artifacts[SKELETON_PLY], summary=summary)


#: The first call of a ``cache=True`` numba function in a fresh checkout compiles for
#: 20-30 s. ``to2cad worker`` runs :func:`compile_kernels` in a short-lived child process
#: before it takes jobs, so that time is never charged to a job's time limit (never in
#: the Celery parent: GNU OpenMP does not survive a fork).
def compile_kernels() -> float:
    """Run the shrinking-ball MAT, the ideal-geometry region growing, the union-of-balls
    splat, the voxel rebuild of a tessellation, the point–triangle distance, the
    compiled mesh core (weld, clean-up, bodies, edges, unique rows, volumes), the
    face-crossing test, the MAT
    remesh's edge collapse once on a small sphere and the stiffness check's element
    kernels on one tet; returns the seconds it took."""
    import trimesh

    started = time.perf_counter()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    vertices = np.asarray(sphere.vertices, dtype=np.float64)
    mesh = Mesh(vertices=vertices, faces=np.asarray(sphere.faces, dtype=np.int64))
    normals = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    from pipeline.decompose.ideal.fit import SurfaceData
    from pipeline.medial.compute import medial_axis

    medial_axis(mesh, normals)
    from pipeline.medial.importance import unimportant_balls

    # the importance test's geodesic search: a sphere's balls all have far contacts, so
    # medial_axis above never reaches it (the first box job compiled it for ~20 s); a
    # small ball just inside one sample has no contact but that sample
    unimportant_balls(vertices, mesh.faces, np.array([0]), vertices[:1] * 0.95,
                      np.array([0.5]), min_ratio=2.0, cap_mm=5.0, contact_mm=0.1)

    SurfaceData(mesh).region(np.ones(mesh.n_faces, dtype=bool), 0)
    from pipeline.core.voxel import HoleCut, ball_union_surface

    ball_union_surface(np.zeros((1, 3)), np.array([10.0]),
                       holes=(HoleCut(np.zeros(3), np.array([0.0, 0.0, 1.0]), 3.0, (-5.0, 5.0)),))
    from pipeline.export.fea.resurface import resurfaced

    resurfaced(mesh, edge_mm=4.0)
    from pipeline.core.distance import nearest_on_mesh

    nearest_on_mesh(vertices[:8] * 1.1, mesh)
    from pipeline.core.mesh import signed_volume
    from pipeline.core.meshops import merge_vertices, weld
    from pipeline.core.topology import edge_stats, point_in_closed_mesh, split_bodies
    from pipeline.core.unique import unique_int_rows, unique_ints
    from pipeline.ingest.stage import drop_bad_faces

    # the compiled mesh core (core/meshkernels.py): a sphere with a cavity, a repeated
    # and a collapsed face through ingest's steps, then the other callers' entries
    tris = mesh.triangles
    soup = np.concatenate([tris, tris[:, ::-1] * 0.5, tris[:1, ::-1], tris[:1, [0, 0, 1]]])
    cleaned, _, _ = drop_bad_faces(weld(soup))
    split_bodies(cleaned)
    edge_stats(cleaned.faces)
    signed_volume(tris)
    point_in_closed_mesh(np.zeros(3), tris)
    merge_vertices(vertices, mesh.faces, tolerance_mm=0.0, drop_collapsed=True)
    unique_ints(mesh.faces[:, 0])
    unique_int_rows(mesh.faces)
    unique_int_rows(np.array([[np.iinfo(np.int64).min, 0], [np.iinfo(np.int64).max, 1]]))
    from pipeline.core.crossings import crossing_pairs

    # the face-crossing gate's BVH: the sphere against a shifted copy of itself
    crossing_pairs(Mesh(np.concatenate([vertices, vertices + 5.0]),
                        np.concatenate([mesh.faces, mesh.faces + len(vertices)])))
    from pipeline.medial.collapse import collapse_short_edges

    # the MAT remesh's sliver collapse: an edge of the sphere's is shorter than this
    collapse_short_edges(mesh, 0.5 * float(mesh.edge_lengths.max()), sharp_deg=60.0,
                         max_turn_deg=30.0)
    from pipeline.verify.elasticity import element_energies, stiffness_matrix, tet_space
    from pipeline.verify.solver import SymmetricBlocks

    # the stiffness check's element kernels (P1 and P2) on one tet, its P2 product
    for order in (1, 2):
        space = tet_space(np.eye(4, 3)[[3, 0, 1, 2]], np.array([[0, 1, 2, 3]]), order)
        stiffness_matrix(space, 1.0, 0.3)
        element_energies(space, 1.0, 0.3, np.zeros((space.n_nodes, 3)))
    _ = SymmetricBlocks(stiffness_matrix(space, 1.0, 0.3, upper=True)) @ np.zeros(30)
    return time.perf_counter() - started

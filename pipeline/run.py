"""The pipeline entry point: bytes + params in, artifacts + report out.

``run_pipeline`` is what the worker task and the CLI call. It is pure: no files
outside private temp dirs, no DB, no network; it never mutates its inputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from .errors import ExportFailed, NotYetSupported, PipelineError, ReconstructionFailed
from .export import export
from .fea_check import fea_sizing, verify_extras
from .glb_check import preview_ghost
from .ingest import ingest
from .loadcase import LoadCase, parse_load_case
from .medial.stage import MEDIAL_NPZ, SKELETON_PLY, run_medial
from .params import ReconstructParams
from .prepare import prepare
from .progress import ProgressAbort, guard, reraise_if_host
from .reconstruct import check_supported, reconstruct
from .report_html import render_report_html
from .verify import build_report, report_json

__all__ = ["STAGES", "JobInputs", "PipelineOutput", "run_pipeline", "ARTIFACT_NAMES"]

STAGES = ("ingest", "prepare", "medial", "reconstruct", "export", "verify")
ARTIFACT_NAMES = ("model.step", "preview.glb", "mesh.msh", "mesh.inp", "mesh.bdf", "mesh.vtu",
                  "report.json", "report.html",
                  SKELETON_PLY, MEDIAL_NPZ)

# Share of the overall progress each stage covers (sums to 1), measured on corpus cases.
_WEIGHTS = {"ingest": 0.03, "prepare": 0.06, "medial": 0.06, "reconstruct": 0.5, "export": 0.3,
            "verify": 0.05}


@dataclass(frozen=True)
class JobInputs:
    """One job's input files (bytes); the optional ones are for later releases."""

    model: bytes
    model_filename: str = "model.stl"
    design_space: bytes | None = None
    non_design: bytes | None = None
    load_case: bytes | None = None


@dataclass(frozen=True)
class PipelineOutput:
    """Artifacts by file name (see ``ARTIFACT_NAMES``) and the report (= report.json)."""

    artifacts: Mapping[str, bytes]
    report: Mapping[str, Any]


def run_pipeline(
    inputs: JobInputs,
    params: ReconstructParams,
    *,
    on_progress: Callable[[str, float], None] | None = None,
) -> PipelineOutput:
    """Run ingest → prepare → medial → reconstruct → export → verify.

    ``on_progress(stage, overall_fraction)`` is called at each stage start and
    at sub-steps (``stage`` is then ``"<stage>: <sub-step>"``); whatever it
    raises propagates unchanged and aborts the run.

    Raises
    ------
    InvalidInput / NotYetSupported
        Bad input or an option of a later release (before any work).
    ReconstructionFailed / ExportFailed
        No strategy passed the gates, or writing an output failed.
    """
    _refuse_later_options(inputs, params)
    load_case = None if inputs.load_case is None else parse_load_case(
        inputs.load_case, model_filename=inputs.model_filename)
    tracker = _Tracker(guard(on_progress))
    try:
        return _run(inputs, params, load_case, tracker)
    except ProgressAbort as abort:
        raise abort.original from None


def _run(inputs: JobInputs, params: ReconstructParams, load_case: LoadCase | None,
         tracker: _Tracker) -> PipelineOutput:
    with tracker.stage("ingest", ReconstructionFailed):
        ingested = ingest(inputs.model, inputs.model_filename, params)
    with tracker.stage("prepare", ReconstructionFailed):
        prepared = prepare(ingested.mesh, params.target_faces, on_step=tracker.sub("prepare"))
    with tracker.stage("medial", ReconstructionFailed):
        medial = run_medial(prepared.reference, params.mat_method,
                            on_step=tracker.sub("medial"))
    with tracker.stage("reconstruct", ReconstructionFailed):
        recon = reconstruct(prepared.mesh, prepared.bodies, prepared.reference, params,
                            on_step=tracker.sub("reconstruct"))
    with tracker.stage("export", ExportFailed):
        sizing = fea_sizing(prepared.mesh, params.fea_element_size_mm,
                            medial_radii=medial.axis.radii)
        exported = export(recon.step, recon.surface, ingested.mesh,
                          ghost_mesh=preview_ghost(ingested.raw_mesh),
                          fea_order=params.fea_order,
                          fea_element_size_mm=sizing["sizing"]["element_size_mm"],
                          skeleton=medial.axis, on_step=tracker.sub("export"))
    with tracker.stage("verify", ExportFailed):
        # The verify stage's own time is measured up to here; report.json carries it.
        tracker.stages["verify"] = {"seconds": 0.0}
        t0 = time.perf_counter()
        extras = verify_extras(ingested.mesh, exported.fea, exported.artifacts["preview.glb"],
                               load_case, sizing, on_step=tracker.sub("verify"))
        report = build_report(params, ingested, prepared, recon, exported, tracker.stages,
                              extra=extras.report, extra_warnings=extras.warnings,
                              medial=medial.report)
        report["stages"]["verify"]["seconds"] = time.perf_counter() - t0
        page = render_report_html(report, input_mesh=ingested.mesh, reconstruction=recon.surface,
                                  energy_skin=extras.energy_skin,
                                  skeleton=(medial.axis.centers, medial.axis.radii))
        artifacts = {"model.step": recon.step, **exported.artifacts, **medial.artifacts,
                     **extras.artifacts,
                     "report.json": report_json(report), "report.html": page}
    tracker.progress("done", 1.0)
    return PipelineOutput(artifacts=MappingProxyType(artifacts), report=MappingProxyType(report))


def _refuse_later_options(inputs: JobInputs, params: ReconstructParams) -> None:
    check_supported(params)
    for name in ("design_space", "non_design"):
        if getattr(inputs, name) is not None:
            raise NotYetSupported(f"The '{name}' input is not yet supported.",
                                  code="not_yet_supported")


class _Tracker:
    """Stage timing, overall-fraction progress and error conversion."""

    def __init__(self, progress: Callable[[str, float], None]) -> None:
        self.progress = progress
        self.stages: dict[str, dict[str, Any]] = {}
        self._steps: list[tuple[str, float]] = []  # (sub-step, start time) of the open stage
        self._start: dict[str, float] = {}
        acc = 0.0
        for name in STAGES:
            self._start[name] = acc
            acc += _WEIGHTS[name]

    def sub(self, stage: str) -> Callable[[str, float], None]:
        base, width = self._start[stage], _WEIGHTS[stage]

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


def _step_seconds(steps: list[tuple[str, float]], end: float) -> dict[str, float]:
    """Seconds per sub-step, each lasting until the next one starts (repeats are summed)."""
    out: dict[str, float] = {}
    for (name, start), (_, stop) in zip(steps, [*steps[1:], ("", end)], strict=True):
        out[name] = out.get(name, 0.0) + stop - start
    return out

"""``to2cad reconstruct``, ``variant`` and ``medial``: the pipeline in this process.

Each command reads and checks its input before it imports a pipeline stage (the
stages cost seconds of numba, OCC and SciPy imports): a path that does not exist,
a file that is not a mesh, one over the triangle limit (``TO2CAD_MAX_TRIANGLES``,
the API's limit too), or a flat or all-degenerate mesh is refused with one line on
stderr and exit 2 before any of them is loaded. During a run, every warning the
pipeline records is printed on stderr when its stage ends; the run ends with a
summary line (and with ``--json``, the summary as one JSON object on stdout instead
of the list of files written).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

EXIT_OK, EXIT_FAILURE, EXIT_INVALID_INPUT = 0, 1, 2
#: what the CLI's ``--design-space`` / ``--non-design`` files are called in errors
_ROLE_FLAGS = {"design_space": "--design-space", "non_design": "--non-design"}


class _Exit(Exception):
    """Ends a command with an exit code after its one error line went to stderr."""

    def __init__(self, exit_code: int, code: str, message: str) -> None:
        super().__init__(exit_code)
        self.exit_code, self.code, self.message = exit_code, code, message


def _fail(code: str, message: str, exit_code: int = EXIT_INVALID_INPUT) -> NoReturn:
    print(f"to2cad: error: {code}: {message}", file=sys.stderr, flush=True)
    raise _Exit(exit_code, code, message)


def _exits(command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """The command's exit code; with ``--json`` a failure prints its error as JSON too."""
    @functools.wraps(command)
    def run(args: argparse.Namespace) -> int:
        try:
            return command(args)
        except _Exit as exc:
            if getattr(args, "json", False):
                print(json.dumps({"ok": False, "exit_code": exc.exit_code,
                                  "error": {"code": exc.code, "message": exc.message}}))
            return exc.exit_code
    return run


def _warn(text: str) -> None:
    """A pipeline warning, printed above the progress bar (which tqdm redraws)."""
    from tqdm import tqdm

    tqdm.write(f"to2cad: warning: {text}", file=sys.stderr)


# -- the checks before the heavy imports ----------------------------------------------


@dataclass(frozen=True)
class _Files:
    """The bytes of a run's input files (None: not given) and the model's name."""

    model: bytes
    model_filename: str
    design_space: bytes | None = None
    non_design: bytes | None = None
    load_case: bytes | None = None

    def job_inputs(self) -> Any:
        from pipeline.run import JobInputs

        return JobInputs(model=self.model, model_filename=self.model_filename,
                         design_space=self.design_space, non_design=self.non_design,
                         load_case=self.load_case)


def _read(path: Path, flag: str = "input") -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        _fail("input_not_found", f"{flag} {path} does not exist")
    except OSError as exc:
        _fail("cannot_read_input", f"{flag} {path}: {exc.strerror or exc}")


def _read_files(args: argparse.Namespace) -> _Files:
    def optional(path: Path | None, flag: str) -> bytes | None:
        return _read(path, flag) if path is not None else None

    return _Files(model=_read(args.input), model_filename=args.input.name,
                  design_space=optional(args.design_space, "--design-space"),
                  non_design=optional(args.non_design, "--non-design"),
                  load_case=optional(args.load_case, "--load-case"))


def _max_triangles() -> int:
    """The triangle limit of the service's settings (``TO2CAD_MAX_TRIANGLES``)."""
    from pydantic import ValidationError

    from jobs.settings import get_settings

    try:
        return get_settings().max_triangles
    except ValidationError as exc:
        _fail("invalid_settings", str(exc).replace("\n", "; "), EXIT_FAILURE)


def _check_mesh(data: bytes, filename: str, units: str, *, flag: str | None = None) -> None:
    """Parse the mesh under the triangle limit and refuse a flat or degenerate one (numpy
    only for STL; OBJ/PLY/OFF/3MF with trimesh, as the API's door reads them)."""
    from pipeline.errors import InvalidInput
    from pipeline.ingest.formats import TRIMESH_FORMATS, extension, read_trimesh_format
    from pipeline.ingest.screen import screen_triangles
    from pipeline.params import UNIT_TO_MM, Units

    limit = _max_triangles()
    try:
        if (ext := extension(filename)) in TRIMESH_FORMATS:
            triangles = read_trimesh_format(data, ext, max_triangles=limit)
        else:
            from pipeline.ingest.stl import read_stl

            triangles = read_stl(data, max_triangles=limit)
        screen_triangles(triangles, scale_to_mm=UNIT_TO_MM[Units(units)])
    except InvalidInput as exc:
        hint = " (TO2CAD_MAX_TRIANGLES sets it)" if exc.code == "too_many_triangles" else ""
        _fail(exc.code, f"{flag + ' ' + filename + ': ' if flag else ''}{exc.message}{hint}")


def _check_files(files: _Files, args: argparse.Namespace) -> None:
    _check_mesh(files.model, files.model_filename, args.units)
    for role, flag in _ROLE_FLAGS.items():
        data = getattr(files, role)
        if data is not None:
            _check_mesh(data, getattr(args, role).name, args.units, flag=flag)


def _validated(params: dict[str, Any]) -> Any:
    from jobs.params import InvalidParams, validate_params

    try:
        return validate_params(params)
    except InvalidParams as exc:
        _fail("invalid_params",
              f"{exc.message} {exc.details[0]['msg'] if exc.details else ''}".strip())


# -- running ------------------------------------------------------------------------


def _running(run: Callable[[], Any]) -> Any:
    """Call the pipeline; invalid input exits 2, any other pipeline failure 1."""
    from pipeline.errors import InvalidInput, PipelineError

    try:
        return run()
    except InvalidInput as exc:
        _fail(exc.code, exc.message)
    except PipelineError as exc:
        _fail(exc.code, exc.message, EXIT_FAILURE)
    except KeyboardInterrupt:
        _fail("interrupted", "interrupted", EXIT_FAILURE)


def _compile_kernels_once() -> None:
    """The first run after an install compiles the numba kernels: say so before it does."""
    from cli.warmup import ensure_kernels

    ensure_kernels(lambda text: print(f"to2cad: {text}", file=sys.stderr, flush=True))


def _run_with_progress(inputs: Any, params_kwargs: dict[str, Any], *, quiet: bool,
                       analysis: Any = None) -> Any:
    """run_pipeline (or run_variant from ``analysis``) behind a progress bar; the
    pipeline's warnings printed as they come."""
    from tqdm import tqdm

    from pipeline.params import ReconstructParams
    from pipeline.run import run_pipeline, run_variant

    params = ReconstructParams(**params_kwargs)
    _compile_kernels_once()
    budget = _StageBudget()
    with tqdm(total=100, unit="%", disable=quiet, file=sys.stderr,
              bar_format="{desc:<12} {percentage:3.0f}%|{bar}| {elapsed}") as bar, budget:

        def on_progress(stage: str, fraction: float) -> None:
            budget.arm(stage)
            bar.set_description_str(stage)
            bar.update(max(0.0, 100.0 * fraction - bar.n))

        if analysis is not None:
            output = run_variant(analysis, inputs, params, on_progress, on_warning=_warn)
        else:
            output = run_pipeline(inputs, params, on_progress=on_progress, on_warning=_warn)
        bar.set_description_str("done")
        bar.update(100.0 - bar.n)
    return output


class _StageBudget:
    """The worker's stage budget in this process: a stage that reports no progress for
    ``Settings.stage_budget_s`` (``TO2CAD_STAGE_TIMEOUT_S``, ``TO2CAD_STAGE_TIMEOUTS_S``)
    ends the run, exit 1, with every thread's stack on stderr after faulthandler's
    "Timeout" line.

    faulthandler's timer is a C thread that needs no GIL: it fires while a stage is
    stuck in C code (an OpenCASCADE call), where neither a Python thread nor Ctrl-C
    gets to run.
    """

    def __init__(self) -> None:
        from jobs.settings import get_settings

        self.settings = get_settings()

    def arm(self, label: str) -> None:
        """(Re)start the timer with the budget of ``label``'s stage."""
        import faulthandler

        stage = label.split(":", 1)[0].strip()
        for stream in (sys.stderr, sys.__stderr__):  # a captured stderr has no descriptor
            if stream is None:
                continue
            try:
                faulthandler.dump_traceback_later(self.settings.stage_budget_s(stage),
                                                  exit=True, file=stream)
                return
            except (AttributeError, ValueError, OSError):
                continue

    def __enter__(self) -> _StageBudget:
        return self

    def __exit__(self, *_: object) -> None:
        import faulthandler

        faulthandler.cancel_dump_traceback_later()


def _write_outputs(out_dir: Path, artifacts: dict[str, bytes]) -> list[Path]:
    """Write each artifact atomically (temp file + rename) into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in artifacts.items():
        target = out_dir / Path(name).name
        fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".tmp-", suffix=".part")
        try:
            os.fchmod(fd, 0o644)
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        written.append(target)
    return written


def _write(out: Path, artifacts: dict[str, bytes],
           state: dict[str, bytes] | None = None) -> list[Path]:
    """Write the artifacts and the ``state/`` files a variant reuses; the artifacts' paths."""
    from cli.variant import STATE_DIR

    try:
        written = _write_outputs(out, artifacts)
        if state:
            _write_outputs(out / STATE_DIR, state)
    except OSError as exc:
        _fail("cannot_write_outputs", f"cannot write outputs to {out}: {exc}", EXIT_FAILURE)
    return written


def _finish(command: str, args: argparse.Namespace, output: Any, state: dict[str, bytes],
            started: float) -> int:
    """Write the outputs, then list them (or print the JSON summary) on stdout and the
    summary line on stderr."""
    from cli.summary import run_summary, summary_line

    written = _write(args.out, dict(output.artifacts), state)
    summary = run_summary(output.report, command=command, out=args.out, outputs=written,
                          seconds=time.perf_counter() - started)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        for path in written:
            print(path)
    print(summary_line(summary), file=sys.stderr, flush=True)
    return EXIT_OK


# -- the commands ---------------------------------------------------------------------


@_exits
def reconstruct(args: argparse.Namespace) -> int:
    """``to2cad reconstruct``: the whole pipeline (OUT/state/ keeps its analysis), or with
    ``--reuse DIR`` a variant of the analysis stored in DIR."""
    started = time.perf_counter()
    requested = {
        "strategy": args.strategy, "units": args.units,
        "thickness_scale": args.thickness_scale, "target_faces": args.target_faces,
        "fea_order": args.fea_order, "fea_element_size_mm": args.fea_element_size_mm,
        "mat_method": args.mat_method,
    }
    if args.reuse is not None:
        return _variant(args, args.reuse, requested, started, model=_read(args.input))
    job_params = _validated(requested)
    files = _read_files(args)
    _check_files(files, args)
    inputs = _running(files.job_inputs)
    output = _running(lambda: _run_with_progress(inputs, job_params.pipeline_kwargs(),
                                                 quiet=args.quiet))
    from cli.variant import state_files

    state = state_files(inputs, job_params.model_dump(mode="json"), output.state)
    return _finish("reconstruct", args, output, state, started)


@_exits
def variant(args: argparse.Namespace) -> int:
    """``to2cad variant DIR``: reconstruct → export → verify from DIR's stored analysis."""
    started = time.perf_counter()
    changes = {name: getattr(args, name) for name in
               ("strategy", "thickness_scale", "fea_order", "fea_element_size_mm")
               if getattr(args, name) is not None}
    return _variant(args, args.source, changes, started)


def _variant(args: argparse.Namespace, source: Path, changes: dict[str, Any], started: float,
             *, model: bytes | None = None) -> int:
    from cli.variant import NoChange, StateError, StoredRun

    try:
        stored = StoredRun(source)
        if model is not None:
            stored.check_model(model)
        merged = stored.variant_params(changes)
    except NoChange as exc:
        _fail("no_change", str(exc))
    except StateError as exc:
        _fail("invalid_state", str(exc))
    except OSError as exc:
        _fail("cannot_read_input", f"{source}: {exc.strerror or exc}")
    job_params = _validated(merged)

    def run() -> Any:
        from pipeline.analysis import analysis_from_bytes

        analysis = analysis_from_bytes(stored.analysis_bytes)
        return _run_with_progress(stored.job_inputs(), job_params.pipeline_kwargs(),
                                  quiet=args.quiet, analysis=analysis)

    output = _running(run)
    return _finish("variant", args, output, stored.state_files(job_params.model_dump(mode="json")),
                   started)


@_exits
def medial(args: argparse.Namespace) -> int:
    """``to2cad medial``: writes OUT/skeleton.ply and OUT/medial.json."""
    started = time.perf_counter()
    job_params = _validated({"units": args.units, "mat_method": args.mat_method})
    data = _read(args.input)
    _check_mesh(data, args.input.name, args.units)
    warned: list[str] = []

    def warn(text: str) -> None:
        warned.append(text)
        _warn(text)

    def run() -> Any:
        from pipeline.run import medial_only

        _compile_kernels_once()
        return medial_only(data, args.input.name, job_params.pipeline_kwargs(),
                           on_warning=warn)

    result = _running(run)
    summary = json.dumps(result.summary, indent=2, allow_nan=False).encode() + b"\n"
    for path in _write(args.out, {"skeleton.ply": result.skeleton_ply,
                                  "medial.json": summary}):
        print(path)
    n_warnings = len(warned)
    print(f"to2cad: done in {time.perf_counter() - started:.1f} s: "
          f"{result.summary['n_points']} medial points, "
          f"{n_warnings} warning{'' if n_warnings == 1 else 's'}", file=sys.stderr, flush=True)
    return EXIT_OK

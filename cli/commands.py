"""Implementations of the ``to2cad`` sub-commands (heavy imports stay inside them)."""

from __future__ import annotations

import argparse
import functools
import logging
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger("to2cad.cli")

EXIT_OK, EXIT_FAILURE, EXIT_INVALID_INPUT = 0, 1, 2
#: uvicorn's wait for open responses after a stop signal: ``api``, and ``serve`` (which
#: should stop within a few seconds; an event stream of a running job never ends by itself)
API_GRACEFUL_SHUTDOWN_S = 5
SERVE_GRACEFUL_SHUTDOWN_S = 2


def _error(message: str) -> None:
    print(f"to2cad: error: {message}", file=sys.stderr)


# -- reconstruct -------------------------------------------------------------


class _Exit(Exception):
    """Ends a command with an exit code; its one-line message is already on stderr."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def _exits(command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    @functools.wraps(command)
    def run(args: argparse.Namespace) -> int:
        try:
            return command(args)
        except _Exit as exc:
            return exc.code
    return run


def _validated(params: dict[str, Any]):  # type: ignore[no-untyped-def]
    from jobs.params import InvalidParams, validate_params

    try:
        return validate_params(params)
    except InvalidParams as exc:
        _error(f"invalid_params: {exc.message} {exc.details[0]['msg'] if exc.details else ''}")
        raise _Exit(EXIT_INVALID_INPUT) from exc


def _reading(read: Callable[[], Any]) -> Any:
    try:
        return read()
    except OSError as exc:
        _error(f"cannot read input: {exc.strerror or exc}: {exc.filename}")
        raise _Exit(EXIT_INVALID_INPUT) from exc


def _running(run: Callable[[], Any]) -> Any:
    """Call the pipeline; invalid input exits 2, any other pipeline failure 1."""
    from pipeline.errors import InvalidInput, PipelineError

    try:
        return run()
    except InvalidInput as exc:
        _error(f"{exc.code}: {exc.message}")
        raise _Exit(EXIT_INVALID_INPUT) from exc
    except PipelineError as exc:
        _error(f"{exc.code}: {exc.message}")
        raise _Exit(EXIT_FAILURE) from exc
    except KeyboardInterrupt as exc:
        _error("interrupted")
        raise _Exit(EXIT_FAILURE) from exc


def _write_and_list(out: Path, artifacts: dict[str, bytes],
                    state: dict[str, bytes] | None = None) -> int:
    """Write the artifacts (listed on stdout) and the ``state/`` files a variant reuses."""
    from cli.variant import STATE_DIR

    try:
        written = _write_outputs(out, artifacts)
        if state:
            _write_outputs(out / STATE_DIR, state)
    except OSError as exc:
        _error(f"cannot write outputs to {out}: {exc}")
        return EXIT_FAILURE
    for path in written:
        print(path)
    return EXIT_OK


@_exits
def reconstruct(args: argparse.Namespace) -> int:
    """``to2cad reconstruct``: the whole pipeline (OUT/state/ keeps its analysis), or with
    ``--reuse DIR`` a variant of the analysis stored in DIR."""
    from cli.variant import state_files

    requested = {
        "strategy": args.strategy, "units": args.units,
        "thickness_scale": args.thickness_scale, "target_faces": args.target_faces,
        "fea_order": args.fea_order, "fea_element_size_mm": args.fea_element_size_mm,
        "mat_method": args.mat_method,
    }
    if args.reuse is not None:
        model = _reading(args.input.read_bytes)
        return _variant(args.reuse, requested, args.out, quiet=args.quiet, model=model)
    job_params = _validated(requested)
    inputs = _reading(lambda: _read_inputs(args))
    _running(lambda: _check_model(inputs.model, inputs.model_filename))
    output = _running(lambda: _run_with_progress(inputs, job_params.pipeline_kwargs(),
                                                 quiet=args.quiet))
    state = state_files(inputs, job_params.model_dump(mode="json"), output.state)
    return _write_and_list(args.out, dict(output.artifacts), state)


@_exits
def variant(args: argparse.Namespace) -> int:
    """``to2cad variant DIR``: reconstruct → export → verify from DIR's stored analysis."""
    changes = {name: getattr(args, name) for name in
               ("strategy", "thickness_scale", "fea_order", "fea_element_size_mm")
               if getattr(args, name) is not None}
    return _variant(args.source, changes, args.out, quiet=args.quiet)


def _variant(source: Path, changes: dict[str, Any], out: Path, *, quiet: bool,
             model: bytes | None = None) -> int:
    from cli.variant import StateError, StoredRun

    try:
        stored = _reading(lambda: StoredRun(source))
        if model is not None:
            stored.check_model(model)
        merged = stored.variant_params(changes)
    except StateError as exc:
        _error(f"invalid_state: {exc}")
        raise _Exit(EXIT_INVALID_INPUT) from exc
    job_params = _validated(merged)

    def run() -> Any:
        from pipeline.analysis import analysis_from_bytes

        analysis = analysis_from_bytes(stored.analysis_bytes)
        return _run_with_progress(stored.job_inputs(), job_params.pipeline_kwargs(),
                                  quiet=quiet, analysis=analysis)

    output = _running(run)
    return _write_and_list(out, dict(output.artifacts),
                           stored.state_files(job_params.model_dump(mode="json")))


@_exits
def medial(args: argparse.Namespace) -> int:
    """``to2cad medial``: writes OUT/skeleton.ply and OUT/medial.json."""
    import json

    from pipeline.run import medial_only

    job_params = _validated({"units": args.units, "mat_method": args.mat_method})
    data = _reading(args.input.read_bytes)
    _running(lambda: _check_model(data, args.input.name))

    def run() -> Any:
        _compile_kernels_once()
        return medial_only(data, args.input.name, job_params.pipeline_kwargs())

    result = _running(run)
    summary = json.dumps(result.summary, indent=2, allow_nan=False).encode() + b"\n"
    return _write_and_list(args.out, {"skeleton.ply": result.skeleton_ply,
                                      "medial.json": summary})


def _read_inputs(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from pipeline.run import JobInputs

    def optional(path: Path | None) -> bytes | None:
        return path.read_bytes() if path is not None else None

    return JobInputs(
        model=args.input.read_bytes(), model_filename=args.input.name,
        design_space=optional(args.design_space), non_design=optional(args.non_design),
        load_case=optional(args.load_case),
    )


def _run_with_progress(inputs, params_kwargs: dict, *, quiet: bool,  # type: ignore[no-untyped-def]
                       analysis: Any = None):
    """run_pipeline (or run_variant from ``analysis``) behind a progress bar."""
    from tqdm import tqdm

    from pipeline.params import ReconstructParams
    from pipeline.run import run_pipeline, run_variant

    params = ReconstructParams(**params_kwargs)
    _compile_kernels_once()
    with tqdm(total=100, unit="%", disable=quiet, file=sys.stderr,
              bar_format="{desc:<12} {percentage:3.0f}%|{bar}| {elapsed}") as bar:

        def on_progress(stage: str, fraction: float) -> None:
            bar.set_description_str(stage)
            bar.update(max(0.0, 100.0 * fraction - bar.n))

        if analysis is not None:
            output = run_variant(analysis, inputs, params, on_progress)
        else:
            output = run_pipeline(inputs, params, on_progress=on_progress)
        bar.set_description_str("done")
        bar.update(100.0 - bar.n)
    return output


def _check_model(data: bytes, filename: str) -> None:
    """An STL that cannot be read is refused before the kernels compile (numpy only);
    the other formats are read by the pipeline's ingest."""
    from pipeline.ingest.stl import read_stl

    if Path(filename).suffix.lower() in ("", ".stl"):
        read_stl(data)


def _compile_kernels_once() -> None:
    """The first run after an install compiles the numba kernels: say so before it does."""
    from cli.warmup import ensure_kernels

    ensure_kernels(lambda text: print(f"to2cad: {text}", file=sys.stderr, flush=True))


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


# -- services ----------------------------------------------------------------


def migrate() -> int:
    from jobs.runtime import open_runtime
    from jobs.settings import get_settings

    open_runtime(get_settings())
    return EXIT_OK


def keys(args: argparse.Namespace) -> int:
    """``to2cad keys create|list|revoke`` against the configured ledger."""
    from jobs.keys import InvalidTenant, KeyStore
    from jobs.runtime import open_runtime
    from jobs.settings import get_settings

    store = KeyStore(open_runtime(get_settings()).ledger.engine)
    if args.keys_command == "create":
        try:
            record, key = store.create(args.tenant, callback_url=args.callback_url)
        except InvalidTenant as exc:
            _error(str(exc))
            return EXIT_INVALID_INPUT
        print(f"created key {record.id} for tenant {record.tenant}; it is shown only once:")
        print(key)
        return EXIT_OK
    if args.keys_command == "list":
        for item in store.list():
            state = f"revoked {item.revoked_at:%Y-%m-%dT%H:%M:%SZ}" if item.revoked_at else "active"
            print(f"{item.id}\t{item.tenant}\t{item.created_at:%Y-%m-%dT%H:%M:%SZ}\t{state}"
                  f"\t{item.callback_url or '-'}")
        return EXIT_OK
    if store.revoke(args.key_id):
        print(f"revoked {args.key_id}")
        return EXIT_OK
    _error(f"no key {args.key_id!r}")
    return EXIT_FAILURE


def api(host: str, port: int, *, graceful_shutdown_s: int = API_GRACEFUL_SHUTDOWN_S,
        on_stop_signal: Callable[[], None] | None = None) -> int:
    """Serve the API until SIGINT/SIGTERM.

    ``on_stop_signal`` is called from uvicorn's signal handler, before its graceful
    shutdown (which waits up to ``graceful_shutdown_s`` for open responses, such as
    the event streams of running jobs).
    """
    import uvicorn
    from uvicorn.config import STARTUP_FAILURE

    from app.main import create_app
    from jobs.runtime import open_runtime
    from jobs.settings import get_settings

    class Server(uvicorn.Server):
        def handle_exit(self, sig: int, frame: Any) -> None:
            super().handle_exit(sig, frame)
            if on_stop_signal is not None:
                on_stop_signal()

    settings = get_settings()
    open_runtime(settings)  # migrate before accepting connections
    server = Server(uvicorn.Config(create_app(settings), host=host, port=port,
                                   log_level=settings.log_level.lower(),
                                   timeout_graceful_shutdown=graceful_shutdown_s))
    try:
        server.run()
    except KeyboardInterrupt:  # SIGINT, re-raised by uvicorn after its graceful shutdown
        pass
    if not server.started:  # as uvicorn.run: the socket could not be bound
        sys.exit(STARTUP_FAILURE)
    return EXIT_OK


def _fill_numba_cache() -> None:
    """``to2cad warmup`` in a child process before consuming: the numba kernels compiled
    into numba's on-disk cache (or loaded from it).

    A cold cache would cost the first job 20-30 s of its time limit. A child process:
    GNU OpenMP (numba's parallel layer) used in this process would make the pool's
    forked children abort.
    """
    from cli.supervisor import terminate_with_parent

    # SIGTERM with the worker: killed while compiling, it would leave the compiler running
    done = subprocess.run([sys.executable, "-m", "cli.main", "warmup"], capture_output=True,
                          text=True, check=False, preexec_fn=terminate_with_parent)
    lines = done.stderr.strip().splitlines()
    if done.returncode == 0:
        for line in lines:
            print(line.replace("to2cad warmup:", "to2cad worker:", 1), file=sys.stderr)
    else:  # not fatal: jobs then compile on first use
        print(f"to2cad worker: kernel warm-up failed: {done.stderr.strip()[-300:]}",
              file=sys.stderr)


def worker(concurrency: int | None, loglevel: str, hostname: str | None) -> int:
    from worker.celery_app import app, settings

    _fill_numba_cache()

    argv = ["worker", f"--loglevel={loglevel}", "-Q", settings.queue_name,
            "--without-gossip", "--without-mingle"]
    if concurrency is not None:
        argv.append(f"--concurrency={concurrency}")
    if hostname is not None:
        argv.append(f"--hostname={hostname}")
    app.worker_main(argv)
    return EXIT_OK


def serve(host: str, port: int) -> int:
    """API in this process, one worker subprocess (restarted if it dies) on the same broker.

    SIGTERM or SIGINT stops both within about ``SERVE_GRACEFUL_SHUTDOWN_S``: the
    worker's grace period (cli/supervisor.py) starts with the signal and runs while
    uvicorn shuts down.
    """
    from cli.supervisor import WorkerSupervisor
    from jobs.settings import get_settings

    settings = get_settings()
    _recover_orphaned_jobs(settings)
    supervisor = WorkerSupervisor(settings.log_level,
                                  on_worker_died=lambda: _recover_orphaned_jobs(get_settings()))
    # uvicorn re-raises a captured SIGTERM after its graceful shutdown; with the
    # default handler that would end this process before the worker is stopped.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    supervisor.start()
    try:
        return api(host, port, graceful_shutdown_s=SERVE_GRACEFUL_SHUTDOWN_S,
                   on_stop_signal=supervisor.request_stop)
    except SystemExit as exc:  # the SIGTERM, or uvicorn's failure to start
        return EXIT_OK if exc.code == 128 + signal.SIGTERM else EXIT_FAILURE
    finally:
        supervisor.stop()


def _exit_on_signal(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def _recover_orphaned_jobs(settings) -> None:  # type: ignore[no-untyped-def]
    """Embedded mode: re-enqueue jobs left ``running`` by a dead worker.

    The filesystem broker removes a message when a worker takes it, so a worker
    killed mid-job cannot get it back the way Redis's visibility timeout does;
    with a single embedded worker, every ``running`` job at start-up is orphaned.
    """
    if not settings.is_embedded_broker:
        return
    from jobs.queue import enqueue_reconstruct, make_celery
    from jobs.runtime import open_runtime
    from jobs.states import JobStatus

    runtime = open_runtime(settings)
    jobs, _ = runtime.ledger.list(status=JobStatus.RUNNING, limit=1000)
    celery = make_celery(settings)
    for job in jobs:
        log.warning("re-enqueuing orphaned job %s", job.id)
        runtime.ledger.clear_heartbeat(job.id)  # its worker is dead: the new one may take it
        enqueue_reconstruct(celery, job.id)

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
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger("to2cad.cli")

EXIT_OK, EXIT_FAILURE, EXIT_INVALID_INPUT = 0, 1, 2
WORKER_STOP_TIMEOUT_S = 20.0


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


def _write_and_list(out: Path, artifacts: dict[str, bytes]) -> int:
    try:
        written = _write_outputs(out, artifacts)
    except OSError as exc:
        _error(f"cannot write outputs to {out}: {exc}")
        return EXIT_FAILURE
    for path in written:
        print(path)
    return EXIT_OK


@_exits
def reconstruct(args: argparse.Namespace) -> int:
    job_params = _validated({
        "strategy": args.strategy, "units": args.units,
        "thickness_scale": args.thickness_scale, "target_faces": args.target_faces,
        "fea_order": args.fea_order, "fea_element_size_mm": args.fea_element_size_mm,
        "mat_method": args.mat_method,
    })
    inputs = _reading(lambda: _read_inputs(args))
    output = _running(lambda: _run_with_progress(inputs, job_params.pipeline_kwargs(),
                                                 quiet=args.quiet))
    return _write_and_list(args.out, dict(output.artifacts))


@_exits
def medial(args: argparse.Namespace) -> int:
    """``to2cad medial``: writes OUT/skeleton.ply and OUT/medial.json."""
    import json

    from pipeline.medial.run_medial_only import medial_only

    job_params = _validated({"units": args.units, "mat_method": args.mat_method})
    data = _reading(args.input.read_bytes)
    result = _running(lambda: medial_only(data, args.input.name, job_params.pipeline_kwargs()))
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


def _run_with_progress(inputs, params_kwargs: dict, *, quiet: bool):  # type: ignore[no-untyped-def]
    from tqdm import tqdm

    from pipeline.params import ReconstructParams
    from pipeline.run import run_pipeline

    params = ReconstructParams(**params_kwargs)
    with tqdm(total=100, unit="%", disable=quiet, file=sys.stderr,
              bar_format="{desc:<12} {percentage:3.0f}%|{bar}| {elapsed}") as bar:

        def on_progress(stage: str, fraction: float) -> None:
            bar.set_description_str(stage)
            bar.update(max(0.0, 100.0 * fraction - bar.n))

        output = run_pipeline(inputs, params, on_progress=on_progress)
        bar.set_description_str("done")
        bar.update(100.0 - bar.n)
    return output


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


def api(host: str, port: int) -> int:
    import uvicorn

    from app.main import create_app
    from jobs.runtime import open_runtime
    from jobs.settings import get_settings

    settings = get_settings()
    open_runtime(settings)  # migrate before accepting connections
    uvicorn.run(create_app(settings), host=host, port=port, log_level=settings.log_level.lower(),
                timeout_graceful_shutdown=5)
    return EXIT_OK


def _fill_numba_cache() -> None:
    """Compile the medial kernels into numba's on-disk cache before consuming.

    A cold cache would cost the first job 20-30 s of its time limit. It runs in
    a child process: GNU OpenMP (numba's parallel layer) used in this process
    would make the pool's forked children abort.
    """
    code = ("from pipeline.medial.warmup import compile_kernels; "
            "print(f'{compile_kernels():.1f}')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)
    if done.returncode == 0:
        print(f"to2cad worker: medial kernels ready in {done.stdout.strip()} s", file=sys.stderr)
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
    """API in this process, one worker subprocess (restarted if it dies) on the same broker."""
    from jobs.settings import get_settings

    settings = get_settings()
    _recover_orphaned_jobs(settings)
    supervisor = WorkerSupervisor(settings.log_level)
    # uvicorn re-raises a captured SIGTERM after its graceful shutdown; with the
    # default handler that would end this process before the worker is stopped.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    supervisor.start()
    try:
        return api(host, port)
    except SystemExit:
        return EXIT_OK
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


def _terminate_with_parent() -> None:
    """In the child before exec: ask Linux for SIGTERM when the parent dies."""
    try:
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: serve's own shutdown still stops the worker


class WorkerSupervisor:
    """Runs one ``to2cad worker`` subprocess and restarts it if it dies."""

    def __init__(self, loglevel: str) -> None:
        self.loglevel = loglevel
        self.process: subprocess.Popen[bytes] | None = None
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)

    def _spawn(self) -> None:
        command = [sys.executable, "-m", "cli.main", "worker", "--concurrency", "1",
                   "--loglevel", self.loglevel, "--hostname", f"embedded-{os.getpid()}@%h"]
        # Same process group as ``serve`` (a signal to the group stops both), and
        # SIGTERM to the worker if ``serve`` dies without stopping it.
        self.process = subprocess.Popen(command, preexec_fn=_terminate_with_parent)
        log.info("started worker pid %s", self.process.pid)

    def start(self) -> None:
        self._spawn()
        self._thread.start()

    def _watch(self) -> None:
        while not self._stopping.wait(1.0):
            if self.process is not None and self.process.poll() is not None:
                log.warning("worker exited with %s; restarting", self.process.returncode)
                from jobs.settings import get_settings
                _recover_orphaned_jobs(get_settings())
                self._spawn()

    def stop(self) -> None:
        self._stopping.set()
        process = self.process
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGTERM)  # Celery warm shutdown
        deadline = time.monotonic() + WORKER_STOP_TIMEOUT_S
        while process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if process.poll() is None:
            process.kill()
            process.wait()

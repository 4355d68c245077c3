"""The service sub-commands of ``to2cad`` (``serve``, ``api``, ``worker``, ``migrate``, ``keys``;
heavy imports stay inside them); the in-process runs are in ``cli/local.py``."""

from __future__ import annotations

import argparse
import logging
import signal
import subprocess
import sys
from collections.abc import Callable
from typing import Any

log = logging.getLogger("to2cad.cli")

EXIT_OK, EXIT_FAILURE, EXIT_INVALID_INPUT = 0, 1, 2
#: uvicorn's wait for open responses after a stop signal: ``api``, and ``serve`` (which
#: should stop within a few seconds; an event stream of a running job never ends by itself)
API_GRACEFUL_SHUTDOWN_S = 5
SERVE_GRACEFUL_SHUTDOWN_S = 2


def _error(message: str) -> None:
    print(f"to2cad: error: {message}", file=sys.stderr)


# -- services ----------------------------------------------------------------


def migrate() -> int:
    from jobs.runtime import open_runtime
    from jobs.settings import get_settings

    open_runtime(get_settings())
    return EXIT_OK


def keys(args: argparse.Namespace) -> int:
    """``to2cad keys create|list|revoke`` against the configured ledger."""
    from jobs.keys import InvalidTenant, InvalidWebhookSecret, KeyStore
    from jobs.runtime import open_runtime
    from jobs.settings import get_settings

    store = KeyStore(open_runtime(get_settings()).ledger.engine)
    if args.keys_command == "create":
        try:
            record, key = store.create(args.tenant, callback_url=args.callback_url,
                                       webhook_secret=args.webhook_secret)
        except (InvalidTenant, InvalidWebhookSecret) as exc:
            _error(str(exc))
            return EXIT_INVALID_INPUT
        print(f"created key {record.id} for tenant {record.tenant}; it is shown only once:")
        print(key)
        return EXIT_OK
    if args.keys_command == "list":
        for item in store.list():
            state = f"revoked {item.revoked_at:%Y-%m-%dT%H:%M:%SZ}" if item.revoked_at else "active"
            secret = "own webhook secret" if item.webhook_secret else "service webhook secret"
            print(f"{item.id}\t{item.tenant}\t{item.created_at:%Y-%m-%dT%H:%M:%SZ}\t{state}"
                  f"\t{item.callback_url or '-'}\t{secret}")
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
    from app.server import JsonErrorH11Protocol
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
                                   http=JsonErrorH11Protocol,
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

"""The ``to2cad`` console script.

``reconstruct`` runs the pipeline in-process (no server, no broker); ``serve``
runs the API plus one embedded worker subprocess on the same broker; ``api``
and ``worker`` are the two halves of the distributed deployment; ``medial`` runs
ingest → prepare → medial axis only; ``variant`` re-runs reconstruct → export →
verify from the analysis a ``reconstruct`` left in its ``--out`` folder
(``state/``); ``warmup`` compiles the numba kernels into numba's cache. Exit codes
of ``reconstruct``, ``variant`` and ``medial``: 0 success, 2 invalid input (one line on
stderr), 1 other failures.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli import commands, local, submit
from cli.options import HelpFormatter, bounds_text, job_option, port, positive_int

STRATEGIES = ("auto", "faceted", "polygonal", "analytical")
UNITS = ("mm", "m", "in")
MAT_METHODS = ("shrinking_ball", "voronoi_poles")


class _Version(argparse.Action):
    """``--version``: the installed distribution's version (looked up only when asked)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the version of to2cad and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        from importlib import metadata

        try:
            version = metadata.version("to2cad")
        except metadata.PackageNotFoundError:  # a source tree that was never installed
            version = "unknown (not installed)"
        print(f"{parser.prog} {version}")
        parser.exit()


def _job_options(cmd: argparse.ArgumentParser, *, variant: bool) -> None:
    """The job parameters a run takes; in a variant unset ones keep the stored run's."""
    keep = " (default: the stored run's)" if variant else ""
    cmd.add_argument("--strategy", choices=STRATEGIES, default=None if variant else "auto",
                     help="auto tries analytical, polygonal, faceted in turn and keeps the "
                          f"first that passes every quality gate{keep}")
    cmd.add_argument("--thickness-scale", type=job_option("thickness_scale", float),
                     default=None if variant else 1.0, metavar="S",
                     help=f"scale every wall's thickness by S, {bounds_text('thickness_scale')}"
                          f"{keep}")
    cmd.add_argument("--fea-order", type=int, choices=(1, 2), default=None if variant else 1,
                     help=f"order of the tetrahedra of the FEA mesh{keep}")
    cmd.add_argument("--fea-element-size-mm", type=job_option("fea_element_size_mm", float),
                     default=None, metavar="MM",
                     help=f"tet size of the FEA mesh, {bounds_text('fea_element_size_mm')} mm "
                          + ("(default: the stored run's)" if variant else
                             "(default: from the wall thickness the medial axis gives)"))
    cmd.add_argument("--json", action="store_true",
                     help="print the end-of-run summary as one JSON object on stdout "
                          "(instead of the list of files written)")
    cmd.add_argument("--quiet", "-q", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="to2cad", description="Topology-optimisation STL to STEP, GLB and FEA meshes.",
        formatter_class=HelpFormatter)
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, description=text, formatter_class=HelpFormatter)

    rec = command("reconstruct", "run the whole pipeline in-process")
    rec.add_argument("input", type=Path, help="the mesh (STL; OBJ, PLY, OFF, 3MF by extension)")
    rec.add_argument("--out", "-o", type=Path, required=True, help="output directory")
    rec.add_argument("--units", choices=UNITS, default="mm", help="units of the input")
    rec.add_argument("--design-space", type=Path, help="design-space STL (default: none)")
    rec.add_argument("--non-design", type=Path,
                     help="non-design STL: its surface is rebuilt exactly (default: none)")
    rec.add_argument("--load-case", type=Path,
                     help="load case JSON: a stiffness check of input and result "
                          "(default: none)")
    rec.add_argument("--target-faces", type=job_option("target_faces", int), default=3000,
                     metavar="N", help="triangles the repaired mesh is decimated to before "
                                       f"the reconstruction, {bounds_text('target_faces')}")
    rec.add_argument("--mat-method", choices=MAT_METHODS, default="shrinking_ball",
                     help="how the medial axis is computed")
    _job_options(rec, variant=False)
    rec.add_argument("--reuse", type=Path, default=None, metavar="DIR",
                     help="a variant of the analysis stored in DIR/state/ by an earlier "
                          "reconstruct of the same input (no ingest/prepare/MAT again; "
                          "default: a whole run)")

    var = command("variant", "reconstruct → export → verify again from the analysis an "
                             "earlier reconstruct stored (at least one option must change)")
    var.add_argument("source", type=Path, metavar="WORKDIR_OR_JOBDIR",
                     help="an earlier `reconstruct --out` folder, or a service job folder")
    var.add_argument("--out", "-o", type=Path, required=True, help="output directory")
    _job_options(var, variant=True)

    med = command("medial", "ingest → prepare → medial axis only (skeleton.ply)")
    med.add_argument("input", type=Path, help="the mesh (STL; OBJ, PLY, OFF, 3MF by extension)")
    med.add_argument("--out", "-o", type=Path, required=True, help="output directory")
    med.add_argument("--units", choices=UNITS, default="mm", help="units of the input")
    med.add_argument("--mat-method", choices=MAT_METHODS, default="shrinking_ball",
                     help="how the medial axis is computed")

    for name, text in (("serve", "API + web page + one embedded worker"),
                       ("api", "the API alone (distributed mode)")):
        srv = command(name, text)
        srv.add_argument("--host", default="127.0.0.1",
                         help="address to listen on (0.0.0.0: every interface)")
        srv.add_argument("--port", type=port, default=8000, help="TCP port to listen on")

    wrk = command("worker", "a Celery worker (distributed mode)")
    wrk.add_argument("--concurrency", "-c", type=positive_int, default=None,
                     help="worker processes (default: one per CPU core)")
    wrk.add_argument("--loglevel", "-l", default="INFO",
                     type=str.upper, choices=("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"),
                     help="log level")
    wrk.add_argument("--hostname", "-n", default=None,
                     help="Celery node name (default: Celery's, celery@HOST)")

    command("migrate", "apply the ledger's database migrations and exit")
    command("warmup", "compile the numba kernels into numba's cache now (the first run "
                      "after an install does it otherwise, ~30 s)")

    submit.add_parser(sub)

    keys = command("keys", "API keys of tenants (create prints the key once)")
    keys_sub = keys.add_subparsers(dest="keys_command", required=True)
    create = keys_sub.add_parser("create", help="a new key; the key is the last output line",
                                 formatter_class=HelpFormatter)
    create.add_argument("--tenant", required=True, help="the tenant the key belongs to")
    create.add_argument("--callback-url", default=None,
                        help="default webhook of its jobs (default: none)")
    create.add_argument("--webhook-secret", default=None,
                        help="HMAC key signing its jobs' webhooks, at least 16 characters "
                             "(default: TO2CAD_WEBHOOK_SECRET)")
    keys_sub.add_parser("list", help="key ids, tenants, state (never the keys)")
    revoke = keys_sub.add_parser("revoke", help="revoke a key by its id")
    revoke.add_argument("key_id", help="the id `keys create` or `keys list` printed")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "reconstruct":
        return local.reconstruct(args)
    if args.command == "variant":
        return local.variant(args)
    if args.command == "medial":
        return local.medial(args)
    if args.command == "serve":
        return commands.serve(args.host, args.port)
    if args.command == "api":
        return commands.api(args.host, args.port)
    if args.command == "worker":
        return commands.worker(args.concurrency, args.loglevel, args.hostname)
    if args.command == "migrate":
        return commands.migrate()
    if args.command == "warmup":
        from cli.warmup import warmup

        return warmup()
    if args.command == "keys":
        return commands.keys(args)
    if args.command == "submit":
        return submit.run(args)
    raise AssertionError(args.command)


if __name__ == "__main__":
    sys.exit(main())

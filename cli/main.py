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

from cli import commands, submit

STRATEGIES = ("auto", "faceted", "polygonal", "analytical")
UNITS = ("mm", "m", "in")
MAT_METHODS = ("shrinking_ball", "voronoi_poles")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="to2cad", description="Topology-optimisation STL to STEP, GLB and FEA meshes.")
    sub = parser.add_subparsers(dest="command", required=True)

    rec = sub.add_parser("reconstruct", help="run the whole pipeline in-process")
    rec.add_argument("input", type=Path, help="the STL (TO result)")
    rec.add_argument("--out", "-o", type=Path, required=True, help="output directory")
    rec.add_argument("--strategy", choices=STRATEGIES, default="auto")
    rec.add_argument("--units", choices=UNITS, default="mm", help="units of the input")
    rec.add_argument("--design-space", type=Path, help="design-space STL")
    rec.add_argument("--non-design", type=Path, help="non-design STL")
    rec.add_argument("--load-case", type=Path, help="load case JSON")
    rec.add_argument("--thickness-scale", type=float, default=1.0)
    rec.add_argument("--target-faces", type=int, default=3000)
    rec.add_argument("--fea-order", type=int, choices=(1, 2), default=1)
    rec.add_argument("--fea-element-size-mm", type=float, default=None)
    rec.add_argument("--mat-method", choices=MAT_METHODS, default="shrinking_ball")
    rec.add_argument("--reuse", type=Path, default=None, metavar="DIR",
                     help="a variant of the analysis stored in DIR/state/ by an earlier "
                          "reconstruct of the same input (no ingest/prepare/MAT again)")
    rec.add_argument("--quiet", "-q", action="store_true", help="no progress bar")

    var = sub.add_parser("variant", help="reconstruct → export → verify again from the "
                                         "analysis an earlier reconstruct stored")
    var.add_argument("source", type=Path, metavar="WORKDIR_OR_JOBDIR",
                     help="an earlier `reconstruct --out` folder, or a service job folder")
    var.add_argument("--out", "-o", type=Path, required=True, help="output directory")
    var.add_argument("--thickness-scale", type=float, default=None)
    var.add_argument("--strategy", choices=STRATEGIES, default=None)
    var.add_argument("--fea-order", type=int, choices=(1, 2), default=None)
    var.add_argument("--fea-element-size-mm", type=float, default=None)
    var.add_argument("--quiet", "-q", action="store_true", help="no progress bar")

    med = sub.add_parser("medial", help="ingest → prepare → medial axis only (skeleton.ply)")
    med.add_argument("input", type=Path, help="the STL (TO result)")
    med.add_argument("--out", "-o", type=Path, required=True, help="output directory")
    med.add_argument("--units", choices=UNITS, default="mm", help="units of the input")
    med.add_argument("--mat-method", choices=MAT_METHODS, default="shrinking_ball")

    for name, text in (("serve", "API + web page + one embedded worker"),
                       ("api", "the API alone (distributed mode)")):
        srv = sub.add_parser(name, help=text)
        srv.add_argument("--host", default="127.0.0.1")
        srv.add_argument("--port", type=int, default=8000)

    wrk = sub.add_parser("worker", help="a Celery worker (distributed mode)")
    wrk.add_argument("--concurrency", "-c", type=int, default=None,
                     help="worker processes (default: one per CPU core)")
    wrk.add_argument("--loglevel", "-l", default="INFO")
    wrk.add_argument("--hostname", "-n", default=None, help="Celery node name")

    sub.add_parser("migrate", help="apply the ledger's database migrations and exit")
    sub.add_parser("warmup", help="compile the numba kernels into numba's cache now (the "
                                  "first run after an install does it otherwise, ~30 s)")

    submit.add_parser(sub)

    keys = sub.add_parser("keys", help="API keys of tenants (create prints the key once)")
    keys_sub = keys.add_subparsers(dest="keys_command", required=True)
    create = keys_sub.add_parser("create", help="a new key; the key is the last output line")
    create.add_argument("--tenant", required=True)
    create.add_argument("--callback-url", default=None, help="default webhook of its jobs")
    keys_sub.add_parser("list", help="key ids, tenants, state (never the keys)")
    revoke = keys_sub.add_parser("revoke", help="revoke a key by its id")
    revoke.add_argument("key_id")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "reconstruct":
        return commands.reconstruct(args)
    if args.command == "variant":
        return commands.variant(args)
    if args.command == "medial":
        return commands.medial(args)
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

"""One benchmark's section of docs/benchmarks.md, between its own markers, and the check
that keeps a benchmark without its input from writing one."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path


def put_section(out: Path, begin: str, end: str, section: str) -> None:
    """Write ``begin + section + end`` in place of the text between the two markers in
    ``out``, or append it when the markers are not there yet."""
    block = f"{begin}\n{section}{end}"
    text = out.read_text() if out.exists() else ""
    if begin in text and end in text:
        text = text[:text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    out.write_text(text)


def require_inputs(parser: argparse.ArgumentParser, paths: Iterable[Path],
                   cases: Iterable[Path] | None = None) -> None:
    """Exit 2 (argparse's usage and one error line) before anything runs when a path in
    ``paths`` does not exist, or when ``cases`` (the STL files found in them) is empty:
    a benchmark without its input must not replace a section of docs/benchmarks.md
    with failure rows."""
    paths = list(paths)
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        parser.error(f"input not found: {', '.join(missing)} (nothing was run or written)")
    if cases is not None and not list(cases):
        parser.error(f"no STL cases in {', '.join(str(p) for p in paths)} "
                     "(nothing was run or written)")

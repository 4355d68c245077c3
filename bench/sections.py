"""One benchmark's section of docs/benchmarks.md, between its own markers."""

from __future__ import annotations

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

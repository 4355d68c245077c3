"""Bounded JSON decoding for every JSON text a client sends (``params``, ``load_case``,
a variant's body).

``json.loads`` alone fails on hostile input with exceptions nobody expects from a
parser: an integer literal of more than 4,300 digits raises the interpreter's
int-size ``ValueError``, and ``[[[[…`` nested a few thousand deep raises
``RecursionError``. :func:`loads` refuses both (and texts over a size bound)
with :class:`UnsafeJson`, a ``ValueError`` whose message says which bound was
hit, before the parser runs or while it converts numbers.
"""

from __future__ import annotations

import json
from typing import Any

#: bytes of one JSON text
MAX_JSON_BYTES = 1 << 20
#: nesting of arrays and objects (a load case needs about 4)
MAX_JSON_DEPTH = 32
#: digits of one integer literal (CPython's own default limit on int <-> str)
MAX_INT_DIGITS = 4300


class UnsafeJson(ValueError):
    """A JSON text refused before or while decoding; ``str()`` says why."""


def nesting_depth(value: Any) -> int:
    """Deepest nesting of lists and dicts in a decoded JSON value (a scalar: 0)."""
    deepest = 0
    stack = [(value, 1)] if isinstance(value, (list, dict)) else []
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        children = item.values() if isinstance(item, dict) else item
        stack.extend((c, depth + 1) for c in children if isinstance(c, (list, dict)))
    return deepest


def _parse_int(literal: str) -> int:
    if len(literal.lstrip("-")) > MAX_INT_DIGITS:
        raise UnsafeJson(f"an integer has more than {MAX_INT_DIGITS} digits")
    return int(literal)


def loads(raw: str | bytes, *, max_bytes: int = MAX_JSON_BYTES,
          max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Decode one JSON text within the bounds.

    The C parser itself stops at the interpreter's recursion limit (a
    ``RecursionError``, turned into :class:`UnsafeJson` here); a text that nests
    less deeply than that but more than ``max_depth`` is refused after decoding.

    Raises
    ------
    UnsafeJson
        The text is longer than ``max_bytes``, nests deeper than ``max_depth``,
        holds an integer of more than :data:`MAX_INT_DIGITS` digits, or is not
        valid JSON (UTF-8) at all.
    """
    if len(raw) > max_bytes:
        raise UnsafeJson(f"the JSON text is longer than {max_bytes} bytes")
    try:
        text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
    except UnicodeDecodeError as exc:
        raise UnsafeJson(f"the JSON text is not UTF-8 (byte {exc.start})") from None
    try:
        value = json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise UnsafeJson(f"not valid JSON: {exc}") from None
    except RecursionError:
        raise UnsafeJson(f"the JSON text nests more than {max_depth} levels deep") from None
    depth = nesting_depth(value)
    if depth > max_depth:
        raise UnsafeJson(f"the JSON text nests {depth} levels deep; at most {max_depth}")
    return value

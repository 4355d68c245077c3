"""jobs.safejson: one bounded JSON decoder for every client JSON text."""

from __future__ import annotations

import pytest

from jobs.safejson import MAX_INT_DIGITS, UnsafeJson, loads, nesting_depth


@pytest.mark.parametrize("text, expected", [
    ('{"a": [1, {"b": "]]]]"}]}', {"a": [1, {"b": "]]]]"}]}),
    ("[]", []), ("3", 3), ('"x"', "x"),
    ("[" * 32 + "]" * 32, [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]),
    (f'{{"n": -{"9" * MAX_INT_DIGITS}}}', {"n": -int("9" * MAX_INT_DIGITS)}),
])
def test_ordinary_json_decodes_as_json_loads_would(text: str, expected: object) -> None:
    assert loads(text) == expected
    assert loads(text.encode()) == expected


@pytest.mark.parametrize("text, reason", [
    ('{"n": ' + "9" * (MAX_INT_DIGITS + 1) + "}", "digits"),
    ("[" * 100_000, "levels deep"),
    ('{"a":' * 50_000 + "1" + "}" * 50_000, "levels deep"),
    ("[" * 33 + "]" * 33, "33 levels deep"),
    ("[1", "not valid JSON"),
    ('"\\', "not valid JSON"),
])
def test_hostile_json_is_refused_with_the_reason(text: str, reason: str) -> None:
    with pytest.raises(UnsafeJson, match=reason):
        loads(text)


def test_size_and_encoding_bounds() -> None:
    with pytest.raises(UnsafeJson, match="longer than 10 bytes"):
        loads(b"[1, 2, 3, 4, 5]", max_bytes=10)
    with pytest.raises(UnsafeJson, match="not UTF-8"):
        loads(b'"\xff"')


def test_nesting_depth_of_decoded_values() -> None:
    assert nesting_depth(1) == 0
    assert nesting_depth([]) == 1
    assert nesting_depth({"a": [1, [2, {"b": []}]], "c": {}}) == 5

"""Option types and help of the ``to2cad`` parser.

The numeric job options take their ranges from the request schema
(``jobs.params.JobParams``), so the CLI refuses what the API refuses, with the same
bounds, while parsing (exit 2, argparse's usage line and one error line).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

__all__ = ["HelpFormatter", "bounds", "bounds_text", "job_option", "port", "positive_int"]


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's "(default: X)" after every option's help, except where there is no
    default to show (a required option, a flag, or ``None``, whose help says what
    happens instead) or the help already names it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if ("default" in text or action.required or action.default in (None, False)
                or action.default is argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def bounds(field: str) -> tuple[float | None, bool, float | None, bool]:
    """``(low, low_inclusive, high, high_inclusive)`` of a numeric ``JobParams`` field."""
    from jobs.params import JobParams

    low = high = None
    low_incl = high_incl = True
    for item in JobParams.model_fields[field].metadata:
        if getattr(item, "ge", None) is not None:
            low, low_incl = item.ge, True
        elif getattr(item, "gt", None) is not None:
            low, low_incl = item.gt, False
        if getattr(item, "le", None) is not None:
            high, high_incl = item.le, True
        elif getattr(item, "lt", None) is not None:
            high, high_incl = item.lt, False
    return low, low_incl, high, high_incl


def bounds_text(field: str) -> str:
    """The range of ``field`` for help and error texts, e.g. ``100 to 2,000,000``."""
    low, low_incl, high, high_incl = bounds(field)
    parts = []
    if low is not None:
        parts.append(f"{'' if low_incl else 'above '}{_number(low)}")
    if high is not None:
        parts.append(f"{'' if high_incl else 'below '}{_number(high)}")
    return " to ".join(parts) if low is not None and high is not None else " ".join(parts)


def _number(value: float) -> str:
    return f"{int(value):,}" if float(value).is_integer() else f"{value:g}"


def job_option(field: str, kind: type[int] | type[float]) -> Callable[[str], Any]:
    """An argparse ``type`` that parses ``kind`` and checks the range ``JobParams`` gives
    ``field``; out of range, the message says the range and the value given."""
    low, low_incl, high, high_incl = bounds(field)
    noun = "an integer" if kind is int else "a number"

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        too_low = low is not None and (value < low if low_incl else value <= low)
        too_high = high is not None and (value > high if high_incl else value >= high)
        if too_low or too_high:
            raise argparse.ArgumentTypeError(
                f"must be {noun} from {bounds_text(field)} (got {text})")
        return value

    parse.__name__ = kind.__name__
    return parse


def port(text: str) -> int:
    """A TCP port, 1 to 65535 (0, "any free port", is not a port a user can reach)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port from 1 to 65535 (got {text})")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 (got {text})")
    return value

"""Names and value helpers shared by the sweep modules: the result columns, the run
limit, number checks and short reprs for messages."""

from __future__ import annotations

import math
import os
from typing import Any, Union

PathLike = Union[str, "os.PathLike[str]"]

#: Input columns outside tables (the scenario's top-level keys).
TOP_INPUTS = ("duration", "dt", "cable", "record_every")
OUTPUTS = ("status", "message", "diverged", "diverged_time", "final_error", "final_error_std",
           "final_error_max", "max_error", "min_tension", "thrust_min", "thrust_max",
           "slack_time", "negative_tension_time", "slack_events")
#: Most runs one sweep expands to (about 2 KB of memory each while it runs); a bigger grid
#: is refused before any work. Split it into several sweeps.
MAX_RUNS = 200_000


def is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def finite_num(x: Any) -> bool:
    """A number (not a bool) that is finite and converts to a float exactly enough."""
    if not is_num(x):
        return False
    return abs(x) <= 2 ** 63 - 1 if isinstance(x, int) else math.isfinite(x)


def all_finite(x: Any) -> bool:
    """Every number in ``x`` (a value or nested lists) is :func:`finite_num`; other
    values (strings, bools) are left to the scenario schema."""
    if isinstance(x, list):
        return all(all_finite(v) for v in x)
    return finite_num(x) if is_num(x) else True


def short(v: Any) -> str:
    """A short repr for messages (never a huge integer in full)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 64:
        return f"an integer of {v.bit_length()} bits"
    if isinstance(v, list) and any(isinstance(x, int) and x.bit_length() > 64 for x in v
                                   if not isinstance(x, bool)):
        return "[" + ", ".join(short(x) for x in v[:6]) + (", ...]" if len(v) > 6 else "]")
    import reprlib

    return reprlib.repr(v)


def floats(x: Any) -> Any:
    """Numbers (and nested lists of them) as floats; other values unchanged."""
    if is_num(x):
        return float(x)
    if isinstance(x, (list, tuple)):
        return [floats(v) for v in x]
    return x

"""Small helpers that turn bad parameter values into clear ``ValueError`` messages.

Every parameter dataclass of railgym validates itself in ``__post_init__`` with these, so that a bad value
fails at construction, naming the field and the allowed range, never deep inside a compiled kernel.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any


def check_finite(owner: str, name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")


def check_positive(owner: str, name: str, value: float) -> None:
    check_finite(owner, name, value)
    if value <= 0.0:
        raise ValueError(f"{owner}.{name} must be > 0, got {value!r}")


def check_nonnegative(owner: str, name: str, value: float) -> None:
    check_finite(owner, name, value)
    if value < 0.0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")


def check_range(owner: str, name: str, value: float, lo: float, hi: float,
                lo_open: bool = False, hi_open: bool = False) -> None:
    check_finite(owner, name, value)
    bad_lo = value <= lo if lo_open else value < lo
    bad_hi = value >= hi if hi_open else value > hi
    if bad_lo or bad_hi:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{owner}.{name} must be in {lb}{lo}, {hi}{rb}, got {value!r}")


def check_choice(owner: str, name: str, value: Any, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"{owner}.{name} must be one of {allowed}, got {value!r}")


def check_integer_ratio(owner: str, name: str, period: float, base: float, base_name: str) -> int:
    """Return ``period / base`` as an int, or raise if it is not (within 1e-9 relative) a whole number >= 1."""
    ratio = period / base
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"{owner}.{name} = {period!r} must be a whole multiple (>= 1) of {base_name} = {base!r}; "
            f"the ratio is {ratio!r}"
        )
    return int(n)


def from_mapping(cls, value, owner: str):
    """Accept an instance of the dataclass ``cls`` or a dict of its fields; unknown keys raise."""
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ValueError(f"{owner}: unknown field(s) {unknown}; allowed fields are {sorted(known)}")
        return cls(**value)
    raise ValueError(f"{owner} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")

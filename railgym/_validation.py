"""Small helpers that turn bad parameter values into clear ``ValueError`` messages.

Every parameter dataclass of railgym validates itself in ``__post_init__`` with these, so that a bad value
fails at construction, naming the field and the allowed range, never deep inside a compiled kernel.

Types are checked the same way everywhere: a number is a Python or numpy integer or float (never a bool,
never a string: ``"3"`` is not silently read as 3), a flag is a Python or numpy bool, a choice is matched
by type and value. Messages show user values through :func:`short_repr`, which bounds their length
whatever the value (a huge string, a deeply nested list, an integer with a million digits).
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import fields
from typing import Any

import numpy as np

REAL_TYPES = (int, float, np.integer, np.floating)
BOOL_TYPES = (bool, np.bool_)

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 40
for _attr in ("maxlist", "maxtuple", "maxdict", "maxset", "maxfrozenset", "maxdeque", "maxarray"):
    setattr(_REPR, _attr, 6)
_REPR_LIMIT = 200


def short_repr(value: Any, limit: int = _REPR_LIMIT) -> str:
    """``repr(value)`` cut to at most ``limit`` characters; never expands large or nested values in full."""
    try:
        if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
            text = f"<int of {value.bit_length()} bits>"
        else:
            text = _REPR.repr(value)
    except Exception:  # a value whose repr fails must not hide the real error
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def short_text(text: str, limit: int = 300) -> str:
    """``text`` cut to at most ``limit`` characters (for file names and parser messages)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def short_path(path) -> str:
    """A file name for a message: as is if printable (cut to 300 characters), else its escaped repr."""
    text = str(path)
    return short_text(text) if text.isprintable() else short_repr(text, 300)


def is_real(value: Any) -> bool:
    """True for Python and numpy integers and floats; False for bools, strings and everything else."""
    return isinstance(value, REAL_TYPES) and not isinstance(value, BOOL_TYPES)


def _kind(value: Any) -> str:
    return type(value).__name__


def label(owner: str, name: str) -> str:
    """``owner.name`` for a class-like owner (``"MotorParams"``), ``owner: name`` for a phrase
    (``"scenario file line.yaml"``)."""
    return f"{owner}: {name}" if " " in owner else f"{owner}.{name}"


def is_finite_real(value: Any) -> bool:
    """:func:`is_real` and finite (an integer beyond the float range is not)."""
    if not is_real(value):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def check_finite(owner: str, name: str, value: float) -> None:
    if not is_finite_real(value):
        raise ValueError(f"{label(owner, name)} must be a finite number, got {short_repr(value)} ({_kind(value)})")


def check_positive(owner: str, name: str, value: float) -> None:
    check_finite(owner, name, value)
    if value <= 0.0:
        raise ValueError(f"{label(owner, name)} must be > 0, got {short_repr(value)}")


def check_nonnegative(owner: str, name: str, value: float) -> None:
    check_finite(owner, name, value)
    if value < 0.0:
        raise ValueError(f"{label(owner, name)} must be >= 0, got {short_repr(value)}")


def check_range(owner: str, name: str, value: float, lo: float, hi: float,
                lo_open: bool = False, hi_open: bool = False) -> None:
    check_finite(owner, name, value)
    bad_lo = value <= lo if lo_open else value < lo
    bad_hi = value >= hi if hi_open else value > hi
    if bad_lo or bad_hi:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{label(owner, name)} must be in {lb}{lo}, {hi}{rb}, got {short_repr(value)}")


def check_int(owner: str, name: str, value: int, lo: int, hi: int) -> int:
    """``value`` as a Python int if it is a Python or numpy integer (not a bool) in ``[lo, hi]``."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, BOOL_TYPES) or not lo <= value <= hi:
        raise ValueError(f"{label(owner, name)} must be an integer in [{lo}, {hi}], got {short_repr(value)} "
                         f"({_kind(value)})")
    return int(value)


def check_bool(owner: str, name: str, value: bool) -> bool:
    """``value`` as a Python bool if it is a Python or numpy bool (``"yes"``, 1 and None are refused)."""
    if not isinstance(value, BOOL_TYPES):
        raise ValueError(f"{label(owner, name)} must be True or False, got {short_repr(value)} ({_kind(value)})")
    return bool(value)


def _same_kind(value: Any, allowed: Any) -> bool:
    if allowed is None:
        return value is None
    if isinstance(allowed, str):
        return isinstance(value, str)
    if isinstance(allowed, BOOL_TYPES):
        return isinstance(value, BOOL_TYPES)
    if isinstance(allowed, (int, np.integer)):
        return isinstance(value, (int, np.integer)) and not isinstance(value, BOOL_TYPES)
    return type(value) is type(allowed)


def check_choice(owner: str, name: str, value: Any, allowed: tuple) -> Any:
    """Return the entry of ``allowed`` that ``value`` equals (same kind: a string matches only strings)."""
    for a in allowed:
        if _same_kind(value, a):
            try:
                if value is a or bool(value == a):
                    return a
            except (TypeError, ValueError):  # e.g. an array compared with a string
                continue
    raise ValueError(f"{label(owner, name)} must be one of {allowed}, got {short_repr(value)}")


def check_integer_ratio(owner: str, name: str, period: float, base: float, base_name: str) -> int:
    """Return ``period / base`` as an int, or raise if it is not a whole number >= 1.

    "Whole" within 1e-9 relative, or within the precision of ``period``'s own type if that is coarser
    (an ``np.float32(0.01)`` is 0.01 to 7 digits only).
    """
    check_positive(owner, name, period)
    tol = 1e-9
    if isinstance(period, np.floating):
        tol = max(tol, 4.0 * float(np.finfo(type(period)).eps))
    ratio = float(period) / base
    n = round(ratio)
    if n < 1 or abs(ratio - n) > tol * max(1.0, ratio):
        raise ValueError(
            f"{label(owner, name)} = {short_repr(period)} must be a whole multiple (>= 1) of {base_name} = {base!r}; "
            f"the ratio is {ratio!r}"
        )
    return int(n)


def from_mapping(cls, value, owner: str):
    """Accept an instance of the dataclass ``cls`` or a dict of its fields; unknown keys raise.

    Errors raised by ``cls`` itself are re-raised as ``ValueError`` prefixed with ``owner``.
    """
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        known = {f.name for f in fields(cls) if f.init}
        unknown = sorted((k for k in value if k not in known), key=repr)
        if unknown:
            raise ValueError(f"{owner}: unknown field(s) {short_repr(unknown)}; allowed fields are {sorted(known)}")
        try:
            return cls(**value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{owner}: {exc}") from None
    raise ValueError(f"{owner} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")

"""Checks of arguments at the public API, before anything is sent.

The server checks every number it receives and says what is wrong; but an integer the
message cannot carry at all (a negative step count, a ttl past ``uint32``) never reaches
it: protobuf refuses it with a bare ``ValueError: Value out of range``. These helpers
raise :class:`pamrc.errors.InvalidArgument` (a ``ValueError``) naming the argument, its
value and the range it must be in.
"""

from __future__ import annotations

import math
import numbers
import operator
from typing import Any, Optional

from pamrc.errors import InvalidArgument

__all__ = ["U32_MAX", "U64_MAX", "whole", "within"]

#: Largest value of a ``uint32`` field.
U32_MAX = 2**32 - 1
#: Largest value of a ``uint64`` field.
U64_MAX = 2**64 - 1


def _num(x: float) -> str:
    if x == U64_MAX:
        return "2**64 - 1"
    if x == U32_MAX:
        return "2**32 - 1"
    return str(x) if isinstance(x, int) else f"{x:g}"


def _range(lo: float, hi: Optional[float], unit: str) -> str:
    u = f" {unit}" if unit else ""
    if hi is None:
        return f">= {_num(lo)}{u}"
    return f"within {_num(lo)}..{_num(hi)}{u}"


def whole(name: str, value: Any, lo: int = 0, hi: int = U64_MAX, *, note: str = "") -> int:
    """``value`` as an ``int`` in ``lo..hi``; :class:`InvalidArgument` naming ``name``
    otherwise (a float is accepted if it is a whole number, e.g. ``1e4``). ``note`` is
    appended to the message (what the range means)."""
    if isinstance(value, bool):
        n: Optional[int] = int(value)
    else:
        try:
            n = operator.index(value)
        except TypeError:
            n = None
            if isinstance(value, numbers.Real) and math.isfinite(float(value)) and float(value).is_integer():
                n = int(float(value))
    # The range said as far as it matters: "up to 2**64 - 1" is noise for a step count.
    shown = _range(lo, None if hi in (U32_MAX, U64_MAX) else hi, "")
    extra = f" ({note})" if note else ""
    if n is None:
        if not isinstance(value, numbers.Real):
            raise TypeError(f"{name} must be a whole number {shown}{extra}, got {value!r} ({type(value).__name__})")
        raise InvalidArgument(f"{name} must be a whole number {shown}{extra}, got {value!r}")
    if not lo <= n <= hi:
        if hi in (U32_MAX, U64_MAX) and n > hi:
            shown = _range(lo, hi, "")
        raise InvalidArgument(f"{name} must be a whole number {shown}{extra}, got {value!r}")
    return n


def within(name: str, value: Any, lo: float, hi: float, unit: str = "", *, note: str = "") -> float:
    """``value`` as a finite ``float`` in ``[lo, hi]``; :class:`InvalidArgument` naming
    ``name`` otherwise."""
    if not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number {_range(lo, hi, unit)}, got {value!r} ({type(value).__name__})")
    x = float(value)
    if not (math.isfinite(x) and lo <= x <= hi):
        extra = f" ({note})" if note else ""
        raise InvalidArgument(f"{name} must be {_range(lo, hi, unit)}{extra}, got {value!r}")
    return x

"""Checks of parameters and options: one-line errors that name the parameter and what it takes.

Every parameter dataclass and the environment's arguments and reset options validate through
these, so bad input fails where it is given, with its name and valid range, instead of as a
traceback deep in the simulation or as silently wrong (NaN, empty) output. The checks never
change a valid value.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np


class ParameterTypeError(TypeError, ValueError):
    """A parameter of the wrong kind (a ``TypeError`` that callers catching ``ValueError`` see)."""


def _fmt(x: float) -> str:
    return f"{x:g}"


def _bounds(
    low: float | None,
    high: float | None,
    low_open: bool,
    high_open: bool,
    allow_inf: bool,
    unit: str = "",
) -> str:
    """The valid range as words: ``lie in [0, 1)``, ``be > 0 s and finite``, ``be finite``."""
    unit = f" {unit}" if unit else ""
    if low is not None and high is not None:
        left, right = "(" if low_open else "[", ")" if high_open else "]"
        return f"lie in {left}{_fmt(low)}, {_fmt(high)}{right}{unit}"
    finite = "" if allow_inf else " and finite"
    if low is not None:
        return f"be {'>' if low_open else '>='} {_fmt(low)}{unit}{finite}"
    if high is not None:
        return f"be {'<' if high_open else '<='} {_fmt(high)}{unit}{finite}"
    return "be a number" if allow_inf else "be finite"


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real number (Python or NumPy), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def check_real(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    allow_inf: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a float after checking it is a real number in the range (finite unless
    ``allow_inf``); ``ParameterTypeError`` or ``ValueError`` naming ``name`` otherwise."""
    words = _bounds(low, high, low_open, high_open, allow_inf, unit)
    if not is_real(value):
        raise ParameterTypeError(
            f"{name} must be a real number and {words}, got {type(value).__name__} {value!r}"
        )
    v = float(value)
    ok = not math.isnan(v) and (allow_inf or math.isfinite(v))
    ok = ok and (low is None or (v > low if low_open else v >= low))
    ok = ok and (high is None or (v < high if high_open else v <= high))
    if not ok:
        raise ValueError(f"{name} must {words}, got {value!r}")
    return v


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int after checking it is an integer (not a bool) in [low, high]."""
    unbounded = low is None and high is None
    kind = "an integer" + ("" if unbounded else f" and {_bounds(low, high, False, False, True)}")
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ParameterTypeError(f"{name} must be {kind}, got {type(value).__name__} {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return int(value)


def check_bool(name: str, value: Any) -> bool:
    """``value`` after checking it is ``True`` or ``False`` (a NumPy bool too)."""
    if not isinstance(value, bool | np.bool_):
        raise ParameterTypeError(
            f"{name} must be true or false, got {type(value).__name__} {value!r}"
        )
    return bool(value)


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """``value`` after checking it is one of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_instance(
    name: str, value: Any, kind: type | tuple[type, ...], optional: bool = False
) -> Any:
    """``value`` after checking it is an instance of ``kind`` (or ``None`` if ``optional``)."""
    if value is None and optional:
        return value
    if not isinstance(value, kind):
        kinds = kind if isinstance(kind, tuple) else (kind,)
        names = " or ".join(k.__name__ for k in kinds) + (" or None" if optional else "")
        raise ParameterTypeError(f"{name} must be a {names}, got {type(value).__name__} {value!r}")
    return value


def check_sequence(
    name: str,
    value: Any,
    length: int | None = None,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    what: str = "",
) -> tuple[float, ...]:
    """``value`` as floats after checking it is a tuple or list (of ``length``, if given) of
    finite real numbers in the range; ``what`` says what the entries are (``"one per joint"``)."""
    count = f"{length} " if length is not None else ""
    words = _bounds(low, high, low_open, high_open, False)
    kind = f"a tuple of {count}numbers{f' ({what})' if what else ''}, each of which must {words}"
    if not isinstance(value, tuple | list) or (length is not None and len(value) != length):
        raise ParameterTypeError(f"{name} must be {kind}, got {type(value).__name__} {value!r}")
    if not all(is_real(v) for v in value):
        raise ParameterTypeError(f"{name} must be {kind}, got {value!r}")
    for i, v in enumerate(value):
        check_real(f"{name}[{i}]", v, low, high, low_open=low_open, high_open=high_open)
    return tuple(float(v) for v in value)


def check_pair(
    name: str, value: Any, minimum: float = 0.0, maximum: float | None = None
) -> tuple[float, float]:
    """A (low, high) pair of finite numbers with ``minimum <= low <= high (<= maximum)``: the
    bounds of a uniform draw."""
    top = "" if maximum is None else f" <= {_fmt(maximum)}"
    rule = f"{_fmt(minimum)} <= low <= high{top}"
    if not isinstance(value, tuple | list) or len(value) != 2 or not all(map(is_real, value)):
        raise ParameterTypeError(
            f"{name} must be a (low, high) pair of numbers with {rule}, got "
            f"{type(value).__name__} {value!r}"
        )
    lo, hi = (float(v) for v in value)
    ok = math.isfinite(lo) and math.isfinite(hi) and minimum <= lo <= hi
    if not ok or (maximum is not None and hi > maximum):
        raise ValueError(f"{name} must satisfy {rule} (finite), got {value!r}")
    return lo, hi

"""Valid ranges of parameters, declared once beside each parameter.

A parameter's rule is written where the parameter is declared (``plant_src.params`` metadata, the
estimator FMUs' declarations); the same object checks a value, words the error message and is
appended to the FMU variable's description, so the three never disagree.

- :class:`Interval`: every element of a Real (or Integer) value in ``[lo, hi]``, either end open;
- :class:`Choice`: an Integer enumeration, one of the listed values (with their meaning);
- :class:`Quaternion`: four finite components of a norm neither vanishing nor huge (normalised on use).

``rule.problem(value)`` is None for a valid value, else the value as the message shows it;
:func:`check` turns it into the message ``parameter NAME = VALUE is invalid; valid: RANGE``.
No FMI here: the numerical cores use these rules too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _fmt(x: float) -> str:
    if x == math.inf:
        return "inf"
    if x == -math.inf:
        return "-inf"
    return f"{x:.6g}"


@dataclass(frozen=True)
class Interval:
    """Every element in ``lo..hi`` (``lo_open``/``hi_open``: the end excluded); always finite."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def __str__(self) -> str:
        left = "(" if self.lo_open or self.lo == -math.inf else "["
        right = ")" if self.hi_open or self.hi == math.inf else "]"
        kind = "integer in " if self.integer else ""
        return f"{kind}{left}{_fmt(self.lo)}, {_fmt(self.hi)}{right}"

    def _ok(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        if self.integer and v != math.floor(v):
            return False
        lo_ok = v > self.lo if self.lo_open else v >= self.lo
        hi_ok = v < self.hi if self.hi_open else v <= self.hi
        return lo_ok and hi_ok

    def problem(self, value) -> str | None:
        vals = np.atleast_1d(np.asarray(value, dtype=float))
        for i, v in enumerate(vals):
            if not self._ok(float(v)):
                return f"{vals.tolist()!r} (element {i + 1})" if vals.size > 1 else repr(float(v))
        return None


@dataclass(frozen=True)
class Choice:
    """One of ``values`` (Integer enumerations); ``meaning`` words them for the message."""

    values: tuple
    meaning: str = ""

    def __str__(self) -> str:
        listed = ", ".join(str(v) for v in self.values)
        return f"one of {listed}" + (f" ({self.meaning})" if self.meaning else "")

    def problem(self, value) -> str | None:
        return None if value in self.values else repr(value)


@dataclass(frozen=True)
class Quaternion:
    """Four finite components with a norm in ``[min_norm, max_norm]``: the value is normalised on use, and
    these bounds keep the normalisation exact enough (no overflow, no division by a vanishing norm)."""

    min_norm: float = 1e-3
    max_norm: float = 1e3

    def __str__(self) -> str:
        return f"a quaternion of norm in [{_fmt(self.min_norm)}, {_fmt(self.max_norm)}] (normalised on use)"

    def problem(self, value) -> str | None:
        q = np.asarray(value, dtype=float)
        if q.shape != (4,) or not np.isfinite(q).all():
            return f"{q.tolist()!r} (not finite)"
        n = math.hypot(*q.tolist())  # no overflow for huge components
        if not self.min_norm <= n <= self.max_norm:
            return f"{q.tolist()!r} (norm {n:.9g})"
        return None


def positive(hi: float = math.inf) -> Interval:
    """``(0, hi]``."""
    return Interval(0.0, hi, lo_open=True)


def non_negative(hi: float = math.inf) -> Interval:
    """``[0, hi]``."""
    return Interval(0.0, hi)


def symmetric(bound: float) -> Interval:
    """``[-bound, bound]``."""
    return Interval(-bound, bound)


def count(lo: int, hi: int) -> Interval:
    """Integers ``lo..hi``."""
    return Interval(float(lo), float(hi), integer=True)


def check(name: str, value, rule) -> str | None:
    """The error message for an invalid ``value`` of parameter ``name``, or None."""
    why = rule.problem(value)
    if why is None:
        return None
    return f"parameter {name} = {why} is invalid; valid: {rule}"


def describe(description: str, rule) -> str:
    """A variable's description with its valid range appended."""
    return f"{description}; valid: {rule}"


@dataclass(frozen=True)
class OrPreset:
    """A negative value (take the preset's value) or a value valid under ``rule``."""

    rule: Interval

    def __str__(self) -> str:
        return f"negative (the preset's value) or {self.rule}"

    def problem(self, value) -> str | None:
        for v in np.atleast_1d(np.asarray(value, dtype=float)):
            if not (math.isfinite(v) and v < 0.0):
                why = self.rule.problem(float(v))
                if why is not None:
                    return why
        return None

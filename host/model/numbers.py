"""The one check for numbers read from model files."""

from __future__ import annotations

import math


def finite_number(value, what: str, error: type[Exception] = ValueError) -> float:
    """A TOML number that must be finite (bools, strings, NaN and infinities are refused with ``error``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise error(f"{what}: expected a finite number, got {value!r}")
    return float(value)

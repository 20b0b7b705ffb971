"""Checks for numbers at the public boundary: a ValueError naming the field and the value."""

from __future__ import annotations

import math
from typing import Any


def real_number(name: str, value: Any, *, allow_inf: bool = False) -> float:
    """``value`` as a float (finite unless ``allow_inf``), or a ValueError naming ``name``."""
    if isinstance(value, (bool, str)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def positive_number(name: str, value: Any) -> float:
    """A finite float > 0, or a ValueError naming ``name``."""
    v = real_number(name, value)
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def nonnegative_number(name: str, value: Any) -> float:
    """A finite float ≥ 0, or a ValueError naming ``name``."""
    v = real_number(name, value)
    if v < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return v

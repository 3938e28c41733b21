"""Small validation helpers shared by the file formats."""

from __future__ import annotations

import math

from .errors import InputError

__all__ = ["finite_number", "reject_huge_integers"]

INT_LIMIT = 2 ** 63
"""TOML integers are 64-bit; JSON ones are held to the same limit."""


def finite_number(v: object) -> float | None:
    """``float(v)`` if ``v`` is a real number (not a bool) with a finite float value, else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        f = float(v)
    except OverflowError:
        return None
    return f if math.isfinite(f) else None


def reject_huge_integers(data: object, key: str = "") -> None:
    """Raise InputError naming the key of any integer outside the 64-bit range."""
    if isinstance(data, bool):
        return
    if isinstance(data, int):
        if not -INT_LIMIT <= data < INT_LIMIT:
            raise InputError("integer outside the 64-bit range", key=key or None)
    elif isinstance(data, dict):
        for k, v in data.items():
            reject_huge_integers(v, f"{key}.{k}" if key else str(k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            reject_huge_integers(v, f"{key}[{i}]")

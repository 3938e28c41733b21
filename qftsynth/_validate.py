"""Small validation helpers shared by the file formats."""

from __future__ import annotations

import difflib
import math
from collections.abc import Collection, Iterable, Sequence
from pathlib import Path

from .errors import InputError
from .schema import PROBLEM_SCHEMA, Table

__all__ = [
    "finite_number",
    "reject_huge_integers",
    "unknown_key",
    "did_you_mean",
    "any_spec_key",
    "csv_number",
    "unused_name_hint",
    "read_input_text",
]

INT_LIMIT = 2**63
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


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` to a misspelt ``name``, or ''
    when none is close (difflib's ratio of at least 0.6): a guess only where one is likely."""
    close = closest_name(name, choices)
    return f"; did you mean {close!r}?" if close is not None else ""


def closest_name(name: str, choices: Iterable[str]) -> str | None:
    """The one of ``choices`` that ``name`` most likely misspells, or None."""
    choices = [str(c) for c in choices]
    # a slip of case (kI for ki) is the likeliest of all, and difflib's ratio can miss it
    same = [c for c in choices if c.lower() == str(name).lower()]
    close = same or difflib.get_close_matches(str(name), choices, n=1)
    return close[0] if close else None


def unused_name_hint(name: str, names: Iterable[str], ranged: Collection[str]) -> str:
    """The hint for a range given to ``name`` that the expression does not use: where a close
    name of the expression has no range, either spelling may be the slip, so both are named
    (the expression's is not assumed right)."""
    names = list(names)
    other = closest_name(name, [n for n in names if n not in ranged])
    if other is None:
        return did_you_mean(name, names)
    return (
        f"; the expression's {other!r} has no range: one of the two is misspelt (rename "
        f"{name!r} here, or {other!r} in the expression)"
    )


def unknown_key(
    name: str,
    allowed: Iterable[str],
    *,
    lead: str = "unknown key",
    valid_elsewhere: Collection[str] = (),
) -> str:
    """The reason of an unknown-key error: ``lead``, every allowed key, then a close match
    (last, so that the existing ``lead (expected one of ...)`` text reads as before).

    ``allowed`` is listed in the order given.  A key in ``valid_elsewhere`` (a key of another
    spec kind, say) is not a typo, so no near name is offered for it: the list says what
    belongs here.
    """
    allowed = list(allowed)
    hint = "" if name in valid_elsewhere else did_you_mean(name, allowed)
    return f"{lead} (expected one of {', '.join(allowed)}){hint}"


def any_spec_key() -> frozenset[str]:
    """Every key that some spec kind takes (the schema's ``[[spec]]`` table).  Such a key in a
    spec of another kind is misplaced, not misspelt: it gets no "did you mean"."""
    spec = PROBLEM_SCHEMA.fields["spec"]
    assert isinstance(spec, Table)  # [[spec]] is an array of tables
    return frozenset(spec.fields)


def csv_number(cell: str, column: int, header: Sequence[str]) -> float:
    """The finite number in a CSV ``cell`` of the 0-based ``column``, or an InputError whose
    reason names the column (number and header) and what is wrong with the cell; the caller
    adds the file and the line."""
    where = f"column {column + 1}" + (
        f" ({header[column]!r})" if column < len(header) and header[column] else ""
    )
    text = cell.strip()
    if not text:
        raise InputError(f"empty cell in {where}")
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"non-numeric value {text!r} in {where}") from None
    if not math.isfinite(value):
        raise InputError(f"non-finite value {text!r} in {where}")
    return value


def read_input_text(path: str | Path, *, max_bytes: int, what: str) -> str:
    """The UTF-8 text of an input file (a problem, a design), size-limited.

    Raises
    ------
    InputError
        ``FILE: reason``: missing, unreadable, a directory (not ``what``), larger than
        ``max_bytes``, not UTF-8.
    """
    path = Path(path)
    name = str(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise InputError("file not found", file=name) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", file=name) from None
    if path.is_dir():
        raise InputError(f"is a directory, not {what}", file=name)
    if size > max_bytes:
        raise InputError(f"file is {size} bytes, larger than the {max_bytes} accepted", file=name)
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", file=name) from None

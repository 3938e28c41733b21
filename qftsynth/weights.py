"""Weights: the bounds of a spec as functions of frequency (and of the plant member).

A bound is a positive constant, a rational expression in ``s`` (its magnitude on ``s = jω``),
or a table of measured ``(ω, |W|)`` points interpolated log-log (:class:`Weight`); one of those
per model of a model list (:class:`MemberWeights`); or an expression of the plant family's
parameters, one value per member (:class:`ParameterWeight`).  :func:`parse_weight` reads any of
them from a TOML value.  The specs that use them are in :mod:`qftsynth.specs`.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._validate import csv_number, did_you_mean, finite_number, unknown_key
from .errors import InputError
from .expr import Expression, parse_expression

__all__ = ["Weight", "Tabulated", "MemberWeights", "ParameterWeight", "parse_weight"]


def _read_table(path: Path, source: str) -> str:
    """The text of a weight table, or an InputError naming it."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"weight table {source!r} not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read weight table {source!r}: {err}") from None


@dataclass(frozen=True)
class Tabulated:
    """A bound sampled at frequencies, e.g. from measured data: ``(ω_k, |W_k|)`` points.

    Between points the magnitude is interpolated linearly in log-magnitude against log-frequency
    (straight lines on a Bode plot); outside ``[ω_0, ω_last]`` it is not defined, and asking for
    it raises instead of extrapolating.

    Attributes
    ----------
    omega, magnitude : tuple of float
        Increasing positive frequencies (rad/s) and positive absolute magnitudes.
    source : str
        The file as written in the problem file (for messages and reports).
    """

    omega: tuple[float, ...]
    magnitude: tuple[float, ...]
    source: str = ""
    column: str = ""
    """The column read from a wide CSV (``{ table, column }``), '' for an (ω, magnitude) file."""
    omega_column: str = ""
    """The frequency column named in ``{ table, column, omega }``, '' for the first column."""

    @property
    def range(self) -> tuple[float, float]:
        return self.omega[0], self.omega[-1]

    @classmethod
    def read_csv(
        cls,
        path: Path,
        source: str,
        *,
        unit: str = "abs",
        column: str | None = None,
        omega: str | None = None,
    ) -> Tabulated:
        """Read a header row then ``omega, magnitude`` rows (``#`` lines are comments).

        ``unit`` is ``"abs"`` (absolute magnitude) or ``"db"`` (20·log10 of it).  With
        ``column`` the file may be wider (e.g. a measured-plant file that also carries the
        bound): the magnitudes are the column with that header, the frequencies the column
        headed ``omega`` (default: the first column).
        """
        if column is not None:
            return cls._read_column(path, source, unit, column, omega)
        text = _read_table(path, source)
        # keep the file's line numbers for the messages (comments and blank lines count)
        rows = [
            (n, row)
            for n, ln in enumerate(text.splitlines(), start=1)
            if ln.strip() and not ln.lstrip().startswith("#")
            for row in csv.reader([ln])
        ]
        if len(rows) < 3:
            raise InputError(
                f"weight table {source!r} needs a header row and at least two "
                "(omega, magnitude) rows"
            )
        header = [h.strip() for h in rows[0][1]]
        values = []
        for line, row in rows[1:]:
            if len(row) != 2:
                raise InputError(
                    f"weight table {source!r}, line {line}: expected 2 "
                    f"columns (omega, magnitude), got {len(row)}"
                )
            values.append(_table_row(row, (0, 1), header, source, line))
        return cls._from_points(np.array(values).T, source, unit)

    @classmethod
    def _read_column(
        cls, path: Path, source: str, unit: str, column: str, omega: str | None
    ) -> Tabulated:
        """The named ``column`` (and ``omega`` column) of a wide CSV, see :meth:`read_csv`."""
        text = _read_table(path, source)
        rows = [
            (n, row)
            for n, ln in enumerate(text.splitlines(), start=1)
            if ln.strip() and not ln.lstrip().startswith("#")
            for row in csv.reader([ln])
        ]
        if len(rows) < 3:
            raise InputError(
                f"weight table {source!r} needs a header row and at least two data rows"
            )
        header = [h.strip() for h in rows[0][1]]
        if column not in header:
            raise InputError(
                f"weight table {source!r} has no column {column!r}{did_you_mean(column, header)}",
                key="column",
            )
        if omega is not None and omega not in header:
            raise InputError(
                f"weight table {source!r} has no column {omega!r}{did_you_mean(omega, header)}",
                key="omega",
            )
        jw = 0 if omega is None else header.index(omega)
        jm = header.index(column)
        if jm == jw:
            raise InputError(f"column {column!r} is the frequency column", key="column")
        values = []
        for line, row in rows[1:]:
            if len(row) != len(header):
                raise InputError(
                    f"weight table {source!r}, line {line}: row has {len(row)} "
                    f"columns, header has {len(header)}"
                )
            values.append(_table_row(row, (jw, jm), header, source, line))
        t = cls._from_points(np.array(values).T, source, unit)
        return cls(t.omega, t.magnitude, source, column, omega or "")

    @classmethod
    def _from_points(cls, values: np.ndarray, source: str, unit: str) -> Tabulated:
        """Validated table from ``(omega, magnitude)`` arrays as read (``unit`` applied)."""
        w, m = values
        if unit == "db":
            m = 10 ** (m / 20)
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(m))):
            raise InputError(f"weight table {source!r} has a non-finite value")
        if np.any(w <= 0) or np.any(np.diff(w) <= 0):
            raise InputError(
                f"weight table {source!r}: frequencies must be positive and strictly increasing"
            )
        if np.any(m <= 0):
            raise InputError(f"weight table {source!r}: magnitudes must be positive")
        return cls(tuple(w.tolist()), tuple(m.tolist()), source)

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        w = np.asarray(omega, dtype=float)
        lo, hi = self.range
        if w.size and (np.min(w) < lo * (1 - 1e-9) or np.max(w) > hi * (1 + 1e-9)):
            raise InputError(
                f"weight table {self.source!r} covers {lo:g}..{hi:g} rad/s; "
                f"{_outside(w, lo, hi):g} rad/s was asked for (no extrapolation)"
            )
        return np.exp(
            np.interp(np.log(np.clip(w, lo, hi)), np.log(self.omega), np.log(self.magnitude))
        )


def _table_row(
    row: list[str], columns: tuple[int, int], header: list[str], source: str, line: int
) -> tuple[float, float]:
    """The (omega, magnitude) cells ``columns`` of a weight table's ``row``, or an InputError
    naming the table, the line and the column of an empty, non-numeric or non-finite cell."""
    try:
        return csv_number(row[columns[0]], columns[0], header), csv_number(
            row[columns[1]], columns[1], header
        )
    except InputError as err:
        raise InputError(f"weight table {source!r}, line {line}: {err.reason}") from None


def _outside(w: np.ndarray, lo: float, hi: float) -> float:
    return float(np.min(w)) if np.min(w) < lo * (1 - 1e-9) else float(np.max(w))


@dataclass(frozen=True)
class Weight:
    """A bound as a function of frequency: a positive constant, a rational expression in s, or
    a table of (ω, magnitude) points.

    Parameters
    ----------
    value : float, Expression or Tabulated
        The constant, an expression without free parameters (its magnitude on ``s = j*omega``
        is the bound), or a table interpolated log-log.
    """

    value: float | Expression | Tabulated

    @property
    def table_range(self) -> tuple[float, float] | None:
        """Frequency range of a tabulated weight, else None."""
        return self.value.range if isinstance(self.value, Tabulated) else None

    @classmethod
    def parse(cls, raw: object, key: str = "bound", base: Path | None = None) -> Weight:
        """Build from a TOML value: a positive number, an expression string, or a table
        ``{ table = "file.csv", unit = "abs" | "db" }`` (path relative to ``base``)."""
        if isinstance(raw, dict):
            return cls(_parse_table(raw, key, base))
        if isinstance(raw, bool):
            raise InputError("must be a number or an expression in s", key=key)
        if isinstance(raw, (int, float)):
            v = finite_number(raw)
            if v is None or v <= 0:
                raise InputError(f"must be a finite positive number, got {raw}", key=key)
            return cls(v)
        if isinstance(raw, str):
            try:
                e = parse_expression(raw)
                if e.parameters:
                    raise InputError(f"weight has free parameters {', '.join(e.parameters)}")
                if e.has_delay:
                    raise InputError("a weight cannot contain a delay")
                num, den, _ = e.rational()
                if np.all(num == 0):
                    raise InputError("weight is identically zero")
            except InputError as err:
                raise err.located(key_prefix=key) from None
            return cls(e)
        raise InputError(
            f'must be a number, an expression in s or {{ table = "file.csv" }}, '
            f"got {type(raw).__name__}",
            key=key,
        )

    def magnitude(self, omega: np.ndarray) -> np.ndarray:
        """``|W(j*omega)|``, shape of ``omega``."""
        w = np.asarray(omega, dtype=float)
        if isinstance(self.value, Expression):
            return np.abs(self.value.frequency_response(w))
        if isinstance(self.value, Tabulated):
            return self.value(w).reshape(w.shape)
        return np.full(w.shape, self.value)

    def magnitude_for(self, omega: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
        """``|W(j*omega)|`` as a row, shape ``(1, n_freq)``: the same for every member."""
        return self.magnitude(np.asarray(omega, dtype=float).ravel())[None, :]

    per_member = False

    def describe(self) -> str:
        """Text as written in the problem file."""
        if isinstance(self.value, Expression):
            return self.value.text
        if isinstance(self.value, Tabulated):
            return f"table {self.value.source}" + (
                f" column {self.value.column}" if self.value.column else ""
            )
        return f"{self.value:g}"

    def to_json(self) -> float | str | dict:
        if isinstance(self.value, Expression):
            return self.value.text
        if isinstance(self.value, Tabulated):
            t = self.value
            return (
                {"table": t.source}
                | ({"column": t.column} if t.column else {})
                | ({"omega": t.omega_column} if t.omega_column else {})
            )
        return self.value


@dataclass(frozen=True)
class MemberWeights:
    """One bound per member of a model list (``bound = [w_0, w_1, ...]``, aligned with
    ``[plant] models``): the spec holds for member ``i`` with its own bound ``w_i``.

    Template rows are mapped to members by :attr:`qftsynth.plants.PlantSet.member_index`
    (a disk around model ``i`` uses ``w_i`` for every point of its disk).
    """

    weights: tuple[Weight, ...]
    per_member = True

    @property
    def table_range(self) -> tuple[float, float] | None:
        ranges = [w.table_range for w in self.weights if w.table_range is not None]
        if not ranges:
            return None
        return max(r[0] for r in ranges), min(r[1] for r in ranges)

    def magnitude_for(self, omega: np.ndarray, members: np.ndarray | None) -> np.ndarray:
        """Bounds of the given members, shape ``(len(members), n_freq)``."""
        if members is None:
            raise ValueError("a per-member bound needs the member index of every template row")
        w = np.asarray(omega, dtype=float).ravel()
        table = np.array([x.magnitude(w) for x in self.weights]).reshape(len(self.weights), w.size)
        return table[np.asarray(members, dtype=int)]

    def magnitude(self, omega: np.ndarray) -> np.ndarray:
        """Not defined without members: a per-member bound has no single value."""
        raise ValueError("a per-member bound has one value per member; use magnitude_for")

    def describe(self) -> str:
        return "per member [" + ", ".join(w.describe() for w in self.weights) + "]"

    def to_json(self) -> list:
        return [w.to_json() for w in self.weights]


@dataclass(frozen=True)
class ParameterWeight:
    """A bound that is a function of the plant family's parameters (``bound = "0.05*k"``,
    ``"2*s/(s + a)"``): the spec holds for every member with the bound evaluated at that
    member's parameter values.

    Template rows are mapped to parameter values by
    :attr:`qftsynth.plants.PlantSet.member_keys`; the expression may use ``s`` and any
    parameter of the family (interval or fixed).
    """

    value: Expression
    per_member = True
    table_range = None

    def magnitude_for(self, omega: np.ndarray, members: np.ndarray | None) -> np.ndarray:
        """Bounds of the given members, shape ``(len(members), n_freq)``."""
        names = getattr(getattr(members, "dtype", None), "names", None)
        if members is None or names is None:
            raise ValueError(
                "a bound that is a function of the family parameters needs the "
                "parameter values of every template row (PlantSet.member_keys)"
            )
        w = np.asarray(omega, dtype=float).ravel()
        env = {n: np.asarray(members[n], dtype=float)[:, None] for n in self.value.parameters}
        return np.abs(self.value.evaluate(1j * w[None, :], env)).reshape(len(members), w.size)

    def magnitude(self, omega: np.ndarray) -> np.ndarray:
        """Not defined without members: the bound depends on the member's parameters."""
        raise ValueError(
            "a bound of the family parameters has one value per member; use magnitude_for"
        )

    def describe(self) -> str:
        return f"{self.value.text} (per member, of {', '.join(self.value.parameters)})"

    def to_json(self) -> str:
        return self.value.text


def parse_weight(
    raw: object, key: str, base: Path | None = None
) -> Weight | MemberWeights | ParameterWeight:
    """A weight (number, expression, table), a list of them (one per model), or an
    expression of the family parameters (one value per member)."""
    if isinstance(raw, list):
        if not raw:
            raise InputError("a per-member bound list needs one bound per model", key=key)
        return MemberWeights(
            tuple(Weight.parse(x, key=f"{key}[{i}]", base=base) for i, x in enumerate(raw))
        )
    if isinstance(raw, str):
        try:
            e = parse_expression(raw)
        except InputError as err:
            raise err.located(key_prefix=key) from None
        if e.parameters:
            if e.has_delay:
                raise InputError("a weight cannot contain a delay", key=key)
            return ParameterWeight(e)
    return Weight.parse(raw, key=key, base=base)


def _parse_table(raw: Mapping, key: str, base: Path | None) -> Tabulated:
    for k in raw:
        if k not in ("table", "unit", "column", "omega"):
            raise InputError(unknown_key(k, ("table", "unit", "column", "omega")), key=f"{key}.{k}")
    names = {}
    for k in ("column", "omega"):
        if k in raw:
            if not isinstance(raw[k], str) or not raw[k].strip():
                raise InputError("must be a column header of the table's CSV", key=f"{key}.{k}")
            names[k] = raw[k].strip()
    if "omega" in names and "column" not in names:
        raise InputError(
            "omega names the frequency column of a wide CSV: give column too", key=f"{key}.omega"
        )
    src = raw.get("table")
    if not isinstance(src, str) or not src.strip():
        raise InputError(
            "must be the path of a CSV file (omega, magnitude), relative to the problem file",
            key=f"{key}.table",
        )
    unit = raw.get("unit", "abs")
    if unit not in ("abs", "db"):
        raise InputError(f'must be "abs" or "db", got {unit!r}', key=f"{key}.unit")
    path = Path(src)
    if not path.is_absolute():
        path = (base or Path(".")) / path
    try:
        return Tabulated.read_csv(path, src, unit=unit, **names)
    except InputError as err:
        if err.key in ("column", "omega"):
            raise InputError(err.reason, key=f"{key}.{err.key}") from None
        raise err.located(key_prefix=f"{key}.table") from None

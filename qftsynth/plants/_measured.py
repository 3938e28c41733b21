"""Measured frequency-response data (FRD): validation, the CSV layouts (pairs after an
``omega`` column, or named ``NAME_re``/``NAME_im`` columns), and the interpolation between
measured frequencies."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .._validate import csv_number, did_you_mean
from ..errors import InputError


def frd_source(
    omega: Sequence[float] | np.ndarray,
    responses: np.ndarray,
    names: Sequence[str] | None,
    nominal: int,
) -> tuple[list[str], dict]:
    """Labels and source of a measured set, validated: its frequencies and each member's
    log-magnitude and unwrapped phase (what :func:`frd_response` interpolates)."""
    w = np.asarray(omega, dtype=float)
    r = np.atleast_2d(np.asarray(responses, dtype=complex))
    if w.ndim != 1 or w.size < 2:
        raise InputError("frd needs at least two frequencies", key="frd")
    if not np.all(np.isfinite(w)) or np.any(w <= 0) or np.any(np.diff(w) <= 0):
        raise InputError("frd frequencies must be finite, positive and increasing", key="frd")
    if r.shape[1] != w.size:
        raise InputError(
            f"frd responses have {r.shape[1]} columns for {w.size} frequencies", key="frd"
        )
    if not np.all(np.isfinite(r)) or np.any(r == 0):
        raise InputError("frd responses must be finite and non-zero", key="frd")
    if not 0 <= nominal < r.shape[0]:
        raise InputError(f"nominal index {nominal} outside 0..{r.shape[0] - 1}", key="nominal")
    labels = list(names) if names is not None else [f"measured {i}" for i in range(len(r))]
    logmag = np.log(np.abs(r))
    phase = np.unwrap(np.angle(r), axis=1)
    return labels, {"omega": w, "logmag": logmag, "phase": phase}


def frd_response(src: Mapping, w: np.ndarray) -> np.ndarray:
    """Every member's response at ``w``: log-magnitude and unwrapped phase interpolated
    linearly against log frequency; outside the measured range it is refused."""
    om = src["omega"]
    tol = 1e-9 * om[-1]
    if np.any(w < om[0] * (1 - 1e-9)) or np.any(w > om[-1] + tol):
        raise InputError(
            f"measured data covers {om[0]:g}..{om[-1]:g} rad/s only; "
            "frequencies outside it were asked for",
            key="frd",
        )
    lw, lom = np.log(w), np.log(om)
    mag = np.array([np.interp(lw, lom, row) for row in src["logmag"]])
    ph = np.array([np.interp(lw, lom, row) for row in src["phase"]])
    return np.exp(mag + 1j * ph)


def read_frd_csv(
    path: Path, omega: str | None, ignore: Sequence[str] | None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(omega, responses, names)`` of a measured-data CSV file (the layouts of
    :meth:`~qftsynth.plants.PlantSet.from_csv`), every cell used checked.

    Raises
    ------
    InputError
        Naming the file and the offending line or header.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("file not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read: {err}", file=str(path)) from None
    # keep the file's line numbers for the messages
    rows = [
        (n, row)
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
        for row in csv.reader([line])
    ]
    if len(rows) < 3:
        raise InputError("needs a header row and at least two data rows", file=str(path))
    (_, header), data = rows[0], rows[1:]
    header = [h.strip() for h in header]
    width = len(header)
    try:
        if omega is None and ignore is None:
            if width < 3 or (width - 1) % 2:
                raise InputError(
                    f"{width} columns: columns must be omega then real/imag "
                    f"pairs per plant ({width - 1} after omega, not pairs)",
                    key="header",
                )
            w_col, pairs = 0, [(j, j + 1) for j in range(1, width, 2)]
            names = [
                h.removesuffix("_re").removesuffix(".re") or f"measured {j}"
                for j, h in enumerate(header[1::2])
            ]
        else:
            w_col, pairs, names = named_frd_columns(header, omega, list(ignore or ()))
    except InputError as err:
        raise err.located(file=str(path)) from None
    # only the frequency and member columns are read: an ignored column is not plant
    # data (a Hz column, a bound with gaps), so its cells are not held to be numbers
    used = sorted({w_col, *(j for pair in pairs for j in pair)})
    values = np.full((len(data), width), np.nan)
    for i, (line, row) in enumerate(data):
        if len(row) != width:
            raise InputError(
                f"row has {len(row)} columns, header has {width}",
                file=str(path),
                key=f"line {line}",
            )
        try:
            values[i, used] = [csv_number(row[j], j, header) for j in used]
        except InputError as err:
            # the cell's column and what is wrong with it; the line is the key
            raise InputError(err.reason, file=str(path), key=f"line {line}") from None
    w = values[:, w_col]
    for i in range(len(data)):
        if not w[i] > 0:
            raise InputError(
                f"frequency {w[i]:g} is not positive", file=str(path), key=f"line {data[i][0]}"
            )
        if i and not w[i] > w[i - 1]:
            raise InputError(
                f"frequency {w[i]:g} does not exceed the previous one "
                f"{w[i - 1]:g} (frequencies must strictly increase; "
                "duplicates are refused)",
                file=str(path),
                key=f"line {data[i][0]}",
            )
    resp = np.array([values[:, a] + 1j * values[:, b] for a, b in pairs])
    return w, resp, names


def named_frd_columns(
    header: list[str], omega: str | None, ignore: list[str]
) -> tuple[int, list[tuple[int, int]], list[str]]:
    """Frequency column, member ``(re, im)`` column pairs and member names of a
    named-column FRD header (see :meth:`~qftsynth.plants.PlantSet.from_csv`)."""
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise InputError(f"repeated column name {dup[0]!r}", key="header")
    if omega is None:
        w_col = 0
    elif omega in header:
        w_col = header.index(omega)
    else:
        raise InputError(
            f"no column {omega!r} in the header{did_you_mean(omega, header)}", key="omega"
        )
    for k, name in enumerate(ignore):
        if name in ignore[:k]:
            # a repeat is a slip (often a different column meant): refused, not merged
            raise InputError(
                f"duplicate entry {name!r} (already at index {ignore.index(name)})",
                key=f"ignore[{k}]",
            )
        if name not in header:
            raise InputError(
                f"no column {name!r} in the header{did_you_mean(name, header)}", key=f"ignore[{k}]"
            )
        if header.index(name) == w_col:
            raise InputError(f"{name!r} is the frequency column", key=f"ignore[{k}]")
    rest = [j for j, h in enumerate(header) if j != w_col and h not in ignore]
    if not rest:
        raise InputError("no member columns (NAME_re, NAME_im) left", key="header")
    if len(rest) % 2:
        raise InputError(
            f"{len(rest)} member columns, an odd number: every member needs "
            "NAME_re followed by NAME_im",
            key="header",
        )
    pairs, names = [], []
    for a, b in zip(rest[::2], rest[1::2], strict=True):
        ha, hb = header[a], header[b]
        if not (ha.endswith("_re") and hb == ha.removesuffix("_re") + "_im" and b == a + 1):
            raise InputError(
                f"column {a + 1} {ha!r} and column {b + 1} {hb!r} are not a "
                "member's NAME_re, NAME_im pair side by side",
                key="header",
            )
        pairs.append((a, b))
        names.append(ha.removesuffix("_re"))
    return w_col, pairs, names

"""Measured MIMO plants: a model list of frequency responses, one CSV file per member.

``[plant] frd = ["m1.csv", "m2.csv", …]`` (paths relative to the problem file); each file in
one of the SISO measured-data layouts (:func:`qftsynth.plants._measured.read_frd_csv`):

- positional: ``omega`` then n² real/imaginary column pairs, the elements in row-major order
  (``p11``, ``p12``, …, ``pnn``);
- named: an entry ``{file = "m1.csv", omega = "w", ignore = [...]}`` and columns
  ``p11_re, p11_im, p12_re, …`` (every element once, any order, 1-based indices).

Every member must be measured on the same frequencies: the checker evaluates the loop there
and nowhere else (no interpolation between members' grids, no extrapolation).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..plants import read_frd_csv

__all__ = ["MeasuredMimo", "parse_frd_list"]


@dataclass(frozen=True)
class MeasuredMimo:
    """The measured members: ``omega`` (n_freq,) and ``responses`` (members, n_freq, n, n)."""

    omega: np.ndarray
    responses: np.ndarray

    def at(self, index: int, omega: np.ndarray) -> np.ndarray:
        """Member ``index`` on ``omega``, which must be measured frequencies (shape
        (n_freq, n, n)); anything else is refused rather than interpolated."""
        w = np.asarray(omega, dtype=float)
        k = np.searchsorted(self.omega, w)
        k = np.clip(k, 0, self.omega.size - 1)
        lo = np.clip(k - 1, 0, self.omega.size - 1)
        near = np.where(
            np.abs(self.omega[lo] - w) < np.abs(self.omega[k] - w), lo, k
        )  # the closest measured point
        if np.any(np.abs(self.omega[near] - w) > 1e-9 * np.maximum(w, 1e-300)):
            raise InputError(
                "a measured plant is known at its measured frequencies only", key="plant.frd"
            )
        return self.responses[index][near]


def _entry(raw: object, key: str, base: Path) -> tuple[Path, str | None, list | None]:
    if isinstance(raw, str):
        return base / raw, None, None
    if isinstance(raw, Mapping):
        for k in raw:
            if k not in ("file", "omega", "ignore"):
                raise InputError(
                    f"unknown key {k!r}; expected file, omega, ignore", key=f"{key}.{k}"
                )
        f = raw.get("file")
        if not isinstance(f, str):
            raise InputError("missing required key (a CSV path)", key=f"{key}.file")
        om = raw.get("omega")
        if om is not None and not isinstance(om, str):
            raise InputError("must be a column name", key=f"{key}.omega")
        ig = raw.get("ignore", [])
        if not isinstance(ig, list) or not all(isinstance(x, str) for x in ig):
            raise InputError("must be an array of column names", key=f"{key}.ignore")
        return base / f, om, ig
    raise InputError("must be a CSV path or a table {file, omega, ignore}", key=key)


def _member(path: Path, omega: str | None, ignore: list | None, key: str) -> tuple:
    named = omega is not None or ignore is not None
    try:
        w, resp, names = read_frd_csv(path, omega if named else None, ignore if named else None)
    except InputError as err:
        # as the SISO format words it: PROBLEM: plant.frd[k]: DATA.csv: header: reason
        where = f"{err.key}: " if err.key else ""
        raise InputError(f"{path.name}: {where}{err.reason}", key=key) from None
    m = len(resp)
    n = math.isqrt(m)
    if n * n != m or n < 1:
        raise InputError(
            f"{path.name}: {m} element column pairs, not n² for a square plant", key=key
        )
    if named:
        want = [f"p{i + 1}{j + 1}" for i in range(n) for j in range(n)]
        if sorted(names) != sorted(want):
            raise InputError(
                f"{path.name}: the element columns must be {', '.join(want)} (each as "
                f"NAME_re, NAME_im), got {', '.join(names)}",
                key=key,
            )
        order = [names.index(x) for x in want]
        resp = resp[order]
    if not np.all(np.isfinite(resp)):
        raise InputError(f"{path.name}: responses must be finite", key=key)
    # (elements, n_freq) -> (n_freq, n, n), row-major
    return w, np.moveaxis(resp.reshape(n, n, w.size), -1, 0), n


def parse_frd_list(raw: object, key: str, base: Path, max_size: int) -> tuple[MeasuredMimo, int]:
    """``[plant] frd``: the members, validated; returns ``(measured, n)``."""
    if not isinstance(raw, list) or not raw:
        raise InputError("must be a non-empty array of CSV paths (one per member)", key=key)
    members = [_member(*_entry(e, f"{key}[{k}]", base), f"{key}[{k}]") for k, e in enumerate(raw)]
    w0, _, n = members[0]
    if n > max_size:
        raise InputError(f"{n}×{n} is larger than the {max_size}×{max_size} accepted", key=key)
    for k, (w, _, nk) in enumerate(members):
        if nk != n:
            raise InputError(f"is {nk}×{nk}; member 0 is {n}×{n}", key=f"{key}[{k}]")
        if w.size != w0.size or not np.allclose(w, w0, rtol=1e-12, atol=0):
            raise InputError(
                "measured on other frequencies than member 0 (every member must share "
                "its frequencies)",
                key=f"{key}[{k}]",
            )
    return MeasuredMimo(w0, np.array([m[1] for m in members])), n

"""State-space MIMO plants: ``[plant] A, B, C, D`` (numbers), or a model list of them.

The realisation a file gives *is* the plant for the checker: its frequency response is
``C·(jωI − A)⁻¹·B + D`` evaluated from the matrices, and the closed loop's poles are those of
python-control's ``feedback(ss(A, B, C, D)·C_ctrl, I)`` — every mode of the given realisation,
hidden ones included (a hidden unstable mode is a real mode of the plant).  For the synthesis
methods, which read elements, each element ``c_i·(sI − A)⁻¹·b_j + d_ij`` is also converted to a
rational expression (SISO realisations only, so python-control needs no slycot).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .._validate import finite_number
from ..errors import InputError
from ..expr import Expression, parse_expression

__all__ = ["SS_KEYS", "parse_state_space", "ss_response", "ss_elements"]

SS_KEYS = ("A", "B", "C", "D")
MAX_STATES = 200
"""Largest state dimension accepted (the checker forms dense n_x×n_x solves per frequency)."""


def _real_matrix(raw: object, key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
    """A matrix of finite numbers given as an array of rows; ``shape`` entries None are free."""
    if not isinstance(raw, list) or not raw or not all(isinstance(r, list) for r in raw):
        raise InputError("must be a matrix: a non-empty array of rows of numbers", key=key)
    width = len(raw[0])
    rows = []
    for i, row in enumerate(raw):
        if len(row) != width:
            raise InputError(
                f"row {i + 1} has {len(row)} entries, row 1 has {width}", key=f"{key}[{i}]"
            )
        vals = []
        for j, v in enumerate(row):
            f = finite_number(v)
            if f is None:
                raise InputError(f"must be a finite number, got {v!r}", key=f"{key}[{i}][{j}]")
            vals.append(f)
        rows.append(vals)
    m = np.array(rows, dtype=float).reshape(len(rows), width)
    want_r, want_c = shape
    if (want_r is not None and m.shape[0] != want_r) or (
        want_c is not None and m.shape[1] != want_c
    ):
        wr = "n" if want_r is None else str(want_r)
        wc = "n" if want_c is None else str(want_c)
        raise InputError(f"is {m.shape[0]}×{m.shape[1]}, expected {wr}×{wc}", key=key)
    return m


def _one(raw: Mapping, key: str, max_size: int) -> tuple[np.ndarray, ...]:
    for k in raw:
        if k not in SS_KEYS:
            raise InputError(
                f"unknown key {k!r}; a state-space plant has A, B, C, D", key=f"{key}.{k}"
            )
    for k in ("A", "B", "C"):
        if k not in raw:
            raise InputError("missing required key (A, B, C and D)", key=f"{key}.{k}")
    A = _real_matrix(raw["A"], f"{key}.A", (None, None))
    nx = A.shape[0]
    if A.shape[1] != nx:
        raise InputError(f"is {A.shape[0]}×{A.shape[1]}, must be square", key=f"{key}.A")
    if nx > MAX_STATES:
        raise InputError(f"{nx} states, more than the {MAX_STATES} accepted", key=f"{key}.A")
    B = _real_matrix(raw["B"], f"{key}.B", (nx, None))
    n = B.shape[1]
    if n > max_size:
        raise InputError(f"{n} inputs, more than the {max_size} accepted", key=f"{key}.B")
    C = _real_matrix(raw["C"], f"{key}.C", (None, nx))
    if C.shape[0] != n:
        # neither matrix is wrong alone: the pair makes the plant non-square
        raise InputError(
            f"{C.shape[0]} outputs (rows of C) but B has {n} inputs (columns): the plant must "
            "be square",
            key=f"{key}.C",
        )
    if "D" not in raw:
        raise InputError("missing required key (A, B, C and D; D may be zeros)", key=f"{key}.D")
    D = _real_matrix(raw["D"], f"{key}.D", (n, n))
    return A, B, C, D


def parse_state_space(
    raw: Mapping, key: str, max_size: int
) -> tuple[tuple[tuple[np.ndarray, ...], ...], int]:
    """The realisations of ``[plant]``: ``A, B, C, D`` at its top (one plant) or
    ``state_space = [{A, B, C, D}, …]`` (a model list); returns ``(realisations, n)``.

    The plant must be square (``B`` n_x×n, ``C`` n×n_x, ``D`` n×n) and every model the same
    size n; the state dimension may differ from model to model."""
    if "state_space" in raw:
        lst = raw["state_space"]
        if not isinstance(lst, list) or not lst or not all(isinstance(m, Mapping) for m in lst):
            raise InputError(
                "must be a non-empty array of tables {A, B, C, D}", key=f"{key}.state_space"
            )
        out = tuple(_one(m, f"{key}.state_space[{k}]", max_size) for k, m in enumerate(lst))
    else:
        out = (_one({k: raw[k] for k in SS_KEYS if k in raw}, key, max_size),)
    n = out[0][1].shape[1]
    for k, m in enumerate(out):
        if m[1].shape[1] != n:
            raise InputError(
                f"has {m[1].shape[1]} inputs; model 0 has {n}", key=f"{key}.state_space[{k}].B"
            )
    return out, n


def ss_response(real: Sequence[np.ndarray], omega: np.ndarray) -> np.ndarray:
    """``C·(jωI − A)⁻¹·B + D`` on ``omega``: shape ``(n_freq, n, n)``."""
    A, B, C, D = real
    w = np.asarray(omega, dtype=float)
    nx = A.shape[0]
    if nx == 0:
        return np.broadcast_to(D.astype(complex), (w.size, *D.shape)).copy()
    M = 1j * w[:, None, None] * np.eye(nx) - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (w.size, *B.shape)))
    return C[None] @ X + D[None]


def _poly_text(c: np.ndarray) -> str:
    deg = c.size - 1
    terms = []
    for k, a in enumerate(c):
        p = deg - k
        if a == 0:
            continue
        coef = repr(float(a))
        terms.append(coef if p == 0 else f"{coef}*s" if p == 1 else f"{coef}*s^{p}")
    return "(" + " + ".join(terms).replace("+ -", "- ") + ")" if terms else "0"


def ss_elements(real: Sequence[np.ndarray]) -> tuple[tuple[Expression, ...], ...]:
    """Each element of ``C·(sI − A)⁻¹·B + D`` as a rational expression (for the synthesis
    methods, which read elements; the checker uses the matrices).  Each element is realised
    SISO (``control.ss2tf`` of one input and one output) and its numerator and denominator
    written with full float precision; a common factor is not cancelled."""
    import control

    A, B, C, D = real
    n = B.shape[1]
    rows = []
    for i in range(n):
        row = []
        for j in range(n):
            if A.shape[0] == 0:
                row.append(parse_expression(repr(float(D[i, j]))))
                continue
            tf = control.ss2tf(A, B[:, [j]], C[[i], :], D[[i], [j]].reshape(1, 1))
            num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
            den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
            scale = np.max(np.abs(num)) if num.size else 0.0
            num = np.where(np.abs(num) <= 1e-13 * max(scale, 1e-300), 0.0, num)
            num = np.trim_zeros(num, "f")
            if num.size == 0:
                row.append(parse_expression("0"))
                continue
            row.append(parse_expression(f"{_poly_text(num)}/{_poly_text(den)}"))
        rows.append(tuple(row))
    return tuple(rows)

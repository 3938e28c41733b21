"""MIMO design files (``qftsynth-mimo-design/1``, JSON): a diagonal controller, fixed, and an
optional diagonal prefilter.

::

    {"format": "qftsynth-mimo-design/1", "problem": "NAME", "name": "...",
     "description": "...",
     "controller": {"diagonal": [CHANNEL_1, ..., CHANNEL_n]},
     "prefilter": {"diagonal": [CHANNEL_1, ..., CHANNEL_n]},
     "parameters": {...}}

The prefilter ``F = diag(f_1, …, f_n)`` acts on the reference outside the loop
(``y = T·F·r``); without it ``F = I``.

Each channel is ``{"expr": "2.0532e6*(s^4 + ...)/(s^5 + ...)"}`` (read by the safe expression
parser, no free parameters, no delay) or ``{"num": [...], "den": [...]}`` (descending powers of
s).  Errors are ``FILE: key: reason`` (exit 2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validate import finite_number, reject_huge_integers, unknown_key
from ..design import read_design_json
from ..errors import InputError
from ..expr import Expression, parse_expression

__all__ = [
    "MIMO_DESIGN_FORMAT",
    "Channel",
    "MimoDesign",
    "load_mimo_design",
    "mimo_design_from_dict",
]

MIMO_DESIGN_FORMAT = "qftsynth-mimo-design/1"
_KEYS = (
    "format",
    "problem",
    "name",
    "description",
    "controller",
    "prefilter",
    "parameters",
    "status",
    "certificate",
)
MAX_COEFFS = 200


@dataclass(frozen=True)
class Channel:
    """One diagonal entry ``c_i(s)`` of the controller.

    Attributes
    ----------
    num, den : tuple of float
        Descending powers of s (``den`` monic).
    text : str
        The expression as written (``expr`` form), or '' for the coefficient form; the
        frequency response follows the written form, which keeps precision the expanded
        coefficients may lose.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    text: str = ""
    _expr: Expression | None = field(default=None, repr=False, compare=False)

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """``c_i(jω)``.

        Parameters
        ----------
        omega : ndarray
            Frequencies in rad/s.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        w = np.asarray(omega, dtype=float)
        if self._expr is not None:
            return self._expr.frequency_response(w)
        s = 1j * w
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def to_control(self):
        """The channel as a :class:`control.TransferFunction`.

        Returns
        -------
        control.TransferFunction
            Continuous, SISO.
        """
        import control

        return control.tf(list(self.num), list(self.den))

    def state_space(self):
        """A state-space realisation (factor by factor for the ``expr`` form).

        Returns
        -------
        control.StateSpace
            Continuous, SISO.
        """
        import control

        if self._expr is not None and self._expr.depends_on_s:
            return self._expr.state_space()
        return control.ss(self.to_control())

    def to_json(self) -> dict:
        """The channel's entry of the design file: ``{"expr"}`` or ``{"num", "den"}``.

        Returns
        -------
        dict
            JSON-ready.
        """
        if self.text:
            return {"expr": self.text}
        return {"num": list(self.num), "den": list(self.den)}


@dataclass(frozen=True)
class MimoDesign:
    """A fixed diagonal controller ``C = diag(c_1, …, c_n)`` and optional diagonal prefilter.

    Parameters
    ----------
    channels : tuple of Channel
        ``c_i``, one per plant input, in channel order.
    prefilter : tuple of Channel, or None
        ``f_i`` of ``F = diag(f_1, …, f_n)`` (reference → loop input, ``y = T·F·r``); None is
        ``F = I``.
    problem : str
        The problem's name.
    name : str
        The design's name.
    description : str
        Free text.
    parameters : mapping
        The synthesis's parameter values per channel (informational).
    """

    channels: tuple[Channel, ...]
    prefilter: tuple[Channel, ...] | None = None
    problem: str = ""
    name: str = ""
    description: str = ""
    parameters: Mapping = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.channels)

    def prefilter_response(self, omega: np.ndarray) -> np.ndarray:
        """``f_i(jω)``, shape ``(n, n_freq)``; ones without a prefilter."""
        w = np.asarray(omega, dtype=float)
        if self.prefilter is None:
            return np.ones((self.size, w.size), dtype=complex)
        return np.array([f.frequency_response(w) for f in self.prefilter])

    def to_json(self) -> dict:
        """The MIMO design file's object (``qftsynth-mimo-design/1``).

        Returns
        -------
        dict
            JSON-ready.
        """
        out = {
            "format": MIMO_DESIGN_FORMAT,
            "problem": self.problem,
            "name": self.name,
            "description": self.description,
            "controller": {"diagonal": [c.to_json() for c in self.channels]},
            "parameters": dict(self.parameters),
        }
        if self.prefilter is not None:
            out["prefilter"] = {"diagonal": [f.to_json() for f in self.prefilter]}
        return out


def load_mimo_design(path: str | Path) -> MimoDesign:
    """Read and validate a MIMO design file; errors are ``FILE: key: reason`` (exit 2).

    Parameters
    ----------
    path : str or Path
        A MIMO design file.

    Returns
    -------
    MimoDesign
        The diagonal controller (and prefilter) per channel, as stored.
    """
    path = Path(path)
    name = str(path)
    # the single-loop designs' reader: the same limits and messages
    data = read_design_json(path)
    try:
        design = mimo_design_from_dict(data)
    except InputError as err:
        raise err.located(file=name) from None
    if not design.name:
        design = dataclasses.replace(design, name=path.stem)
    return design


def mimo_design_from_dict(data: object) -> MimoDesign:
    """Validate a MIMO design given as a mapping (the parsed JSON) and build it."""
    if not isinstance(data, Mapping):
        raise InputError("a MIMO design file must be a JSON object")
    reject_huge_integers(dict(data))
    if data.get("format") != MIMO_DESIGN_FORMAT:
        raise InputError(
            f"unsupported format {data.get('format')!r}; expected {MIMO_DESIGN_FORMAT!r}",
            key="format",
        )
    for k in data:
        if k not in _KEYS:
            raise InputError(unknown_key(str(k), _KEYS), key=k)
    for k in ("problem", "name", "description"):
        if not isinstance(data.get(k, ""), str):
            raise InputError("must be a string", key=k)
    if "controller" not in data:
        raise InputError("missing required key", key="controller")
    ctrl = data["controller"]
    if not isinstance(ctrl, Mapping):
        raise InputError('must be an object {"diagonal": [...]}', key="controller")
    for k in ctrl:
        if k != "diagonal":
            raise InputError(
                "unknown key (expected diagonal; non-diagonal controllers are not supported yet)",
                key=f"controller.{k}",
            )
    diag = ctrl.get("diagonal")
    if not isinstance(diag, list) or not diag:
        raise InputError("must be a non-empty array of channels", key="controller.diagonal")
    channels = tuple(_channel(c, f"controller.diagonal[{i}]") for i, c in enumerate(diag))
    prefilter = None
    if "prefilter" in data:
        pf = data["prefilter"]
        if not isinstance(pf, Mapping):
            raise InputError('must be an object {"diagonal": [...]}', key="prefilter")
        for k in pf:
            if k != "diagonal":
                raise InputError(
                    "unknown key (expected diagonal: the prefilter is diagonal)",
                    key=f"prefilter.{k}",
                )
        pdiag = pf.get("diagonal")
        if not isinstance(pdiag, list) or len(pdiag) != len(channels):
            raise InputError(
                f"must be an array of {len(channels)} channels, one per controller channel",
                key="prefilter.diagonal",
            )
        prefilter = tuple(_channel(c, f"prefilter.diagonal[{i}]") for i, c in enumerate(pdiag))
    params = data.get("parameters", {})
    if not isinstance(params, Mapping):
        raise InputError("must be an object", key="parameters")
    return MimoDesign(
        channels=channels,
        prefilter=prefilter,
        problem=data.get("problem", ""),
        name=data.get("name", ""),
        description=data.get("description", ""),
        parameters=params,
    )


def _coeffs(v: object, key: str) -> list[float]:
    if not isinstance(v, list) or not v or len(v) > MAX_COEFFS:
        raise InputError(f"must be an array of 1 to {MAX_COEFFS} numbers", key=key)
    out = []
    for i, x in enumerate(v):
        f = finite_number(x)
        if f is None:
            raise InputError(f"must be a finite number, got {x!r}", key=f"{key}[{i}]")
        out.append(f)
    return out


def _channel(raw: object, key: str) -> Channel:
    if not isinstance(raw, Mapping):
        raise InputError('must be an object {"expr": ...} or {"num": [...], "den": [...]}', key=key)
    keys = set(raw)
    if keys == {"expr"}:
        try:
            e = parse_expression(raw["expr"])
            if e.parameters:
                raise InputError(f"has free parameters {', '.join(e.parameters)}")
            if e.has_delay:
                raise InputError("a controller channel cannot contain a delay")
            num, den, _ = e.rational()
        except InputError as err:
            raise err.located(key_prefix=f"{key}.expr") from None
        ch = Channel(num=tuple(num), den=tuple(den), text=raw["expr"], _expr=e)
    elif keys == {"num", "den"}:
        num = np.trim_zeros(np.asarray(_coeffs(raw["num"], f"{key}.num")), "f")
        den = np.trim_zeros(np.asarray(_coeffs(raw["den"], f"{key}.den")), "f")
        if den.size == 0:
            raise InputError("denominator is identically zero", key=f"{key}.den")
        if num.size == 0:
            num = np.zeros(1)
        ch = Channel(num=tuple(num / den[0]), den=tuple(den / den[0]))
    else:
        raise InputError(
            f"must have exactly expr, or num and den (got {', '.join(sorted(keys)) or 'nothing'})",
            key=key,
        )
    nn = 0 if not np.any(ch.num) else np.trim_zeros(np.asarray(ch.num), "f").size - 1
    if nn > len(ch.den) - 1:
        raise InputError("improper channel (numerator degree above denominator)", key=key)
    return ch


def _as_channels(items: Sequence) -> tuple[Channel, ...]:
    """Channels from python-control SISO transfer functions (for the Python API)."""
    out = []
    for i, sys in enumerate(items):
        num = np.atleast_1d(np.squeeze(sys.num[0][0])).astype(float)
        den = np.atleast_1d(np.squeeze(sys.den[0][0])).astype(float)
        out.append(_channel({"num": list(num), "den": list(den)}, f"controller.diagonal[{i}]"))
    return tuple(out)

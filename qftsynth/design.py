"""Design files (``qftsynth-design/1``, JSON): controllers, prefilters, ESO settings.

Hand-shaped designs are written by hand in the same format as synthesised ones, so ``check`` and
``compare`` treat both alike.  Rational functions are ``{"num": [...], "den": [...]}`` in
descending powers of ``s`` (continuous time), or of ``z`` when ``"dt"`` (the sample time, s) is
given.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._io import atomic_write_json
from ._validate import finite_number, reject_huge_integers
from .errors import InputError, InputTypeError
from .status import Status

#: the statuses a design (and a design file) can have; ``not_found`` is a run's, not a design's
DESIGN_STATUSES = (Status.FEASIBLE, Status.INFEASIBLE, Status.FAILED, Status.UNCHECKED)

if TYPE_CHECKING:
    import control

__all__ = [
    "RationalFunction",
    "EsoDesign",
    "Design",
    "load_design",
    "design_from_dict",
    "save_design",
    "as_design",
    "FORMAT",
]

FORMAT = "qftsynth-design/1"
MAX_DESIGN_BYTES = 5_000_000


@dataclass(frozen=True)
class RationalFunction:
    """A rational transfer function: continuous (``dt`` None) or discrete (``dt`` > 0).

    Parameters
    ----------
    num, den : tuple of float
        Coefficients in descending powers of s (or of z when ``dt``).
    dt : float, optional
        Sample time in seconds; None for continuous time.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    dt: float | None = None

    @classmethod
    def from_arrays(cls, num, den, dt: float | None = None) -> RationalFunction:
        """A rational function from coefficient arrays, made monic (leading zeros trimmed).

        Parameters
        ----------
        num, den : array_like
            Coefficients in descending powers of s (or of z when ``dt``).
        dt : float, optional
            Sample time in seconds; None for continuous time.

        Returns
        -------
        RationalFunction
            The function with ``den[0] == 1``.

        Raises
        ------
        InputError
            A zero denominator, or coefficients that overflow when divided by its leading one.
        """
        n = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        d = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if d.size == 0:
            raise InputError("denominator is zero", key="den")
        if n.size == 0:
            n = np.zeros(1)
        scale = d[0]
        with np.errstate(all="ignore"):
            n, d = n / scale, d / scale
        if not (np.all(np.isfinite(n)) and np.all(np.isfinite(d))):
            raise InputError(
                "coefficients overflow when the denominator is made monic "
                f"(leading coefficient {scale:g})",
                key="den",
            )
        return cls(tuple(n.tolist()), tuple(d.tolist()), dt)

    @classmethod
    def from_control(cls, sys) -> RationalFunction:
        """A rational function from a SISO python-control model (discrete keeps its dt).

        Parameters
        ----------
        sys : control.TransferFunction or control.StateSpace
            The model.

        Returns
        -------
        RationalFunction
            The monic transfer function of ``sys``.
        """
        import control

        tf = control.tf(sys)
        dt = None if tf.isctime() else float(tf.dt)
        return cls.from_arrays(tf.num[0][0], tf.den[0][0], dt)

    @property
    def is_discrete(self) -> bool:
        return self.dt is not None

    def frequency_response(self, omega) -> np.ndarray:
        """Response at ``s = j*omega`` or, when discrete, at ``z = exp(j*omega*dt)``.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        w = np.asarray(omega, dtype=float)
        x = np.exp(1j * w * self.dt) if self.dt else 1j * w
        return np.polyval(self.num, x) / np.polyval(self.den, x)

    def to_control(self):
        """A :class:`control.TransferFunction` (discrete when ``dt`` is set).

        Returns
        -------
        control.TransferFunction
            The same coefficients.
        """
        import control

        return control.tf(list(self.num), list(self.den), *([self.dt] if self.dt else []))

    @property
    def relative_degree(self) -> int:
        return len(self.den) - len(self.num)

    def hf_gain(self) -> float:
        """|leading num / leading den| (continuous), the high-frequency gain.

        Returns
        -------
        float
            The ratio of the leading coefficients (linear, not dB).
        """
        return abs(self.num[0] / self.den[0])

    def to_json(self) -> dict:
        """The design file's form: ``{"num", "den"}`` and ``"dt"`` when discrete.

        Returns
        -------
        dict
            JSON-ready.
        """
        out: dict = {"num": [float(x) for x in self.num], "den": [float(x) for x in self.den]}
        if self.dt is not None:
            out["dt"] = self.dt
        return out


@dataclass(frozen=True)
class EsoDesign:
    """ESO settings of a design: model order n, b0, ω0 and the feed-forward F_o (chapter 3).

    Parameters
    ----------
    order : int
        The plant model's order n (``y⁽ⁿ⁾ = f + b0·u``); the observer has n + 1 states.
    b0 : float
        The input gain of the model (Ranka (2016), eq. (3.1)).
    omega0 : float
        The observer bandwidth, rad/s (every observer pole at −ω0).
    feedforward : RationalFunction
        The ESO feed-forward filter ``F_o`` (Ranka (2016), Fig. 3.4).
    """

    order: int
    b0: float
    omega0: float
    feedforward: RationalFunction

    def to_json(self) -> dict:
        """The design file's ``eso`` table.

        Returns
        -------
        dict
            ``order``, ``b0``, ``omega0`` and ``feedforward`` (JSON-ready).
        """
        return {
            "order": self.order,
            "b0": self.b0,
            "omega0": self.omega0,
            "feedforward": self.feedforward.to_json(),
        }


@dataclass(frozen=True)
class Design:
    """A controller design: C (or C_o), optional prefilter F and ESO, parameters, certificate.

    Attributes
    ----------
    problem : str
        Name of the problem it was made for.
    controller : RationalFunction
    prefilter : RationalFunction or None
    eso : EsoDesign or None
    parameters : dict
        Named parameter values (structure parameters, synthesis metadata).
    certificate : dict or None
        The checker's certificate (JSON form), when certified.
    status : Status
        One of :data:`DESIGN_STATUSES`: :data:`~qftsynth.FEASIBLE` (certified),
        ``INFEASIBLE``, ``FAILED`` (the checker rejected it: a not-found run's best candidate)
        or ``UNCHECKED``; a string subclass, equal to ``"feasible"`` etc.
    """

    problem: str
    controller: RationalFunction
    prefilter: RationalFunction | None = None
    eso: EsoDesign | None = None
    parameters: Mapping = field(default_factory=dict)
    certificate: Mapping | None = None
    status: Status = Status.UNCHECKED
    name: str = ""

    def __post_init__(self) -> None:
        # a plain string ("feasible") becomes its constant; an unknown one is refused here,
        # not when the file is written
        status = Status(self.status)
        if status not in DESIGN_STATUSES:
            # not_found is what a run concludes; its best candidate is a FAILED design
            raise ValueError(
                f"a design's status is one of {', '.join(DESIGN_STATUSES)}, not {status!s}"
            )
        object.__setattr__(self, "status", status)

    def to_control(self) -> tuple[control.TransferFunction, control.TransferFunction | None]:
        """``(C, F)`` as :class:`control.TransferFunction` objects; ``F`` is None if absent.

        ``C`` is the design's controller: for an ESO design the outer controller C_o (the
        whole feedback controller is :meth:`c_total`).  A discrete controller keeps its
        sample time.

        Returns
        -------
        C : control.TransferFunction
            The controller.
        F : control.TransferFunction or None
            The prefilter.
        """
        f = self.prefilter.to_control() if self.prefilter is not None else None
        return self.controller.to_control(), f

    def c_total(self) -> control.TransferFunction:
        """The whole feedback controller ``u = -C_total·y`` as a :class:`control.TransferFunction`.

        For an ESO design this is ``C_total = H1'·(F_o·C_o + H2)`` of the linear ESO with
        its bandwidth ω0 and b0 (Ranka 2016, §3.1.3, Figs. 3.3-3.4), built from the closed forms
        of :func:`qftsynth.eso.total_controller`, the same controller whose loop ``P·C_total``
        the checker tests; without an ESO it is the controller C itself.

        Returns
        -------
        control.TransferFunction
            ``C_total`` (discrete with the controller's sample time for a discrete design).

        References
        ----------
        - Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank
          Telescope*. PhD dissertation, Case Western Reserve University, §3.1.3.
        """
        if self.eso is None:
            return self.controller.to_control()
        # python-control is imported on first use only (import qftsynth stays light)
        from .eso import ExtendedStateObserver, total_controller

        e = self.eso
        if self.controller.dt is not None:
            from .sampling import discrete_eso_total

            return discrete_eso_total(
                e.order,
                e.b0,
                e.omega0,
                self.controller.to_control(),
                e.feedforward.to_control(),
                float(self.controller.dt),
            )
        return total_controller(
            ExtendedStateObserver(order=e.order, b0=e.b0, omega0=e.omega0),
            self.controller.to_control(),
            e.feedforward.to_control(),
        )

    def with_certificate(self, certificate: Mapping, status: str) -> Design:
        """A copy of the design with a checker's certificate and status.

        Parameters
        ----------
        certificate : mapping
            The certificate in its JSON form.
        status : str
            The design's new status (``feasible``, ``failed``, ...).

        Returns
        -------
        Design
            The copy; this design is unchanged.
        """
        return replace(self, certificate=certificate, status=Status(status))

    def _repr_html_(self) -> str:
        """Jupyter: problem, status, C (and F) as coefficient lists, and the parameters."""
        import html

        rows = [
            ("problem", self.problem),
            ("status", self.status),
            ("controller", f"num {list(self.controller.num)}  den {list(self.controller.den)}"),
        ]
        if self.prefilter is not None:
            rows.append(
                ("prefilter", f"num {list(self.prefilter.num)}  den {list(self.prefilter.den)}")
            )
        rows += [(f"parameter {k}", str(v)) for k, v in self.parameters.items()]
        body = "".join(
            f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>" for k, v in rows
        )
        return f"<p><b>Design {html.escape(self.name)}</b></p><table>{body}</table>"

    def to_json(self) -> dict:
        """The design file's object (``qftsynth-design/1``): what :func:`save_design` writes.

        Returns
        -------
        dict
            JSON-ready; ``name``, ``prefilter``, ``eso``, ``parameters`` and ``certificate``
            only when set.
        """
        out: dict = {
            "format": FORMAT,
            "problem": self.problem,
            "controller": self.controller.to_json(),
            "status": self.status,
        }
        if self.name:
            out["name"] = self.name
        if self.prefilter is not None:
            out["prefilter"] = self.prefilter.to_json()
        if self.eso is not None:
            out["eso"] = self.eso.to_json()
        if self.parameters:
            out["parameters"] = dict(self.parameters)
        if self.certificate is not None:
            out["certificate"] = dict(self.certificate)
        return out


def save_design(design: Design, path: str | Path) -> Path:
    """Write the design atomically as key-sorted JSON (same design, same bytes).

    Parameters
    ----------
    design : Design
        The design to write.
    path : str or Path
        The file written (its folder must exist).

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_json(path, design.to_json())


def load_design(path: str | Path) -> Design:
    """Read and validate a design file.

    Parameters
    ----------
    path : str or Path
        A design file (``qftsynth-design/1``, JSON).

    Returns
    -------
    Design
        The design as stored (named after the file's stem when it has no name).

    Raises
    ------
    InputError
        ``FILE: key: reason``.
    """
    path = Path(path)
    name = str(path)
    data = read_design_json(path)
    try:
        design = design_from_dict(data)
    except InputError as err:
        raise err.located(file=name) from None
    if not design.name:
        design = replace(design, name=path.stem)
    return design


def read_design_json(path: str | Path) -> object:
    """The parsed JSON of a design file (single-loop or cascade), size-limited.

    Raises
    ------
    InputError
        ``FILE: reason``: missing, a directory, too large, not UTF-8, invalid JSON.
    """
    path = Path(path)
    name = str(path)
    try:
        if path.stat().st_size > MAX_DESIGN_BYTES:
            raise InputError("file too large for a design", file=name)
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("file not found", file=name) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a design file", file=name) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"invalid JSON: {err}", file=name) from None
    except RecursionError:
        raise InputError("invalid JSON: nested too deeply", file=name) from None


_KEYS = {
    "format",
    "problem",
    "controller",
    "prefilter",
    "eso",
    "parameters",
    "certificate",
    "status",
    "name",
    "description",
}


def design_from_dict(data: object) -> Design:
    """Validate a design given as a mapping (parsed JSON).

    Parameters
    ----------
    data : object
        The parsed JSON of a design file.

    Returns
    -------
    Design
        The validated design.

    Raises
    ------
    InputError
        The key at fault and the reason (unknown key, wrong format, improper controller or
        prefilter, a cascade design).
    """
    if not isinstance(data, dict):
        raise InputError("a design must be a JSON object")
    reject_huge_integers(data)
    if data.get("format") == "qftsynth-cascade-design/1":
        raise InputError(
            "is a cascade design (two loops); check it against its cascade file "
            "(qftsynth-cascade/1)",
            key="format",
        )
    for k in data:
        if k not in _KEYS:
            raise InputError(f"unknown key (expected one of {', '.join(sorted(_KEYS))})", key=k)
    if data.get("format") != FORMAT:
        raise InputError(f"format must be {FORMAT!r}", key="format")
    problem = data.get("problem", "")
    if not isinstance(problem, str):
        raise InputError("must be a string", key="problem")
    if "controller" not in data:
        raise InputError("missing required key", key="controller")
    controller = _rational(data["controller"], "controller")
    prefilter = _rational(data["prefilter"], "prefilter") if data.get("prefilter") else None
    if prefilter is not None and prefilter.relative_degree < 0:
        raise InputError("improper prefilter", key="prefilter")
    if controller.relative_degree < 0:
        raise InputError(
            "improper controller (numerator degree above denominator)", key="controller"
        )
    eso = _eso(data["eso"]) if data.get("eso") is not None else None
    if eso is not None:
        _eso_times(eso, controller, prefilter)
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        raise InputError("must be an object", key="parameters")
    cert = data.get("certificate")
    if cert is not None and not isinstance(cert, dict):
        raise InputError("must be an object", key="certificate")
    raw_status = data.get("status", "unchecked")
    if raw_status not in DESIGN_STATUSES:
        raise InputError(f"unknown status {raw_status!r}", key="status")
    status = Status(raw_status)
    name = data.get("name", "")
    if not isinstance(name, str):
        raise InputError("must be a string", key="name")
    return Design(
        problem=problem,
        controller=controller,
        prefilter=prefilter,
        eso=eso,
        parameters=params,
        certificate=cert,
        status=status,
        name=name,
    )


def _coeffs(v: object, key: str) -> list[float]:
    if not isinstance(v, list) or not v or len(v) > 200:
        raise InputError("must be a non-empty array of at most 200 numbers", key=key)
    out = []
    for i, x in enumerate(v):
        if finite_number(x) is None:
            raise InputError(f"element {i} is not a finite number", key=key)
        out.append(float(x))
    return out


def _rational(v: object, key: str) -> RationalFunction:
    if not isinstance(v, dict):
        raise InputError("must be an object with num and den", key=key)
    for k in v:
        if k not in ("num", "den", "dt"):
            raise InputError("unknown key (expected num, den, dt)", key=f"{key}.{k}")
    if "num" not in v or "den" not in v:
        raise InputError("needs num and den", key=key)
    num = _coeffs(v["num"], f"{key}.num")
    den = _coeffs(v["den"], f"{key}.den")
    if all(x == 0 for x in den):
        raise InputError("denominator is zero", key=f"{key}.den")
    if all(x == 0 for x in num):
        raise InputError("numerator is zero", key=f"{key}.num")
    dt = v.get("dt")
    if dt is not None:
        if (
            isinstance(dt, bool)
            or not isinstance(dt, (int, float))
            or not (math.isfinite(dt) and dt > 0)
        ):
            raise InputError("dt must be a positive sample time in seconds", key=f"{key}.dt")
        if dt > 1e4:
            raise InputError(f"dt = {dt:g} s is not a plausible sample time", key=f"{key}.dt")
        dt = float(dt)
    try:
        return RationalFunction.from_arrays(num, den, dt)
    except InputError as err:
        raise err.located(key_prefix=key) from None


def _eso_times(
    eso: EsoDesign, controller: RationalFunction, prefilter: RationalFunction | None
) -> None:
    """An ESO design is continuous, or discrete as a whole: C_o, F_o (unless a constant) and F
    discrete with one Ts, the observer then being the linear ESO mapped by Tustin at that Ts
    (docs/howto/sampled-data.md)."""
    dt = controller.dt
    ff = eso.feedforward
    parts = (
        [("eso.feedforward", ff)] if len(ff.num) > 1 or len(ff.den) > 1 or ff.is_discrete else []
    )
    if prefilter is not None:
        parts.append(("prefilter", prefilter))
    for key, f in parts:
        if f.dt is None or dt is None:
            same = f.dt is None and dt is None
        else:
            same = abs(f.dt - dt) <= 1e-9 * dt
        if not same:
            raise InputError(
                "an ESO design is continuous or discrete as a whole: C_o, F_o and "
                "F need the same sample time",
                key=f"{key}.dt",
            )


def _eso(v: object) -> EsoDesign:
    if not isinstance(v, dict):
        raise InputError("must be an object", key="eso")
    for k in v:
        if k not in ("order", "b0", "omega0", "feedforward"):
            raise InputError(
                "unknown key (expected order, b0, omega0, feedforward)", key=f"eso.{k}"
            )
    order = v.get("order")
    if not isinstance(order, int) or isinstance(order, bool) or not 1 <= order <= 6:
        raise InputError("must be an integer from 1 to 6", key="eso.order")
    vals = {}
    for k in ("b0", "omega0"):
        x = v.get(k)
        if (
            isinstance(x, bool)
            or not isinstance(x, (int, float))
            or not math.isfinite(x)
            or x == 0
            or (k == "omega0" and x <= 0)
        ):
            raise InputError(
                "must be a finite non-zero number" + (" > 0" if k == "omega0" else ""),
                key=f"eso.{k}",
            )
        if abs(float(x)) > 1e9:
            raise InputError(f"|{k}| = {abs(float(x)):g} is beyond 1e9", key=f"eso.{k}")
        vals[k] = float(x)
    ff = v.get("feedforward", {"num": [1.0], "den": [1.0]})
    feedforward = _rational(ff, "eso.feedforward")
    if feedforward.relative_degree < 0:
        raise InputError("improper F_o", key="eso.feedforward")
    return EsoDesign(order=order, b0=vals["b0"], omega0=vals["omega0"], feedforward=feedforward)


# -- designs given in Python ------------------------------------------------------------


def as_design(
    controller: Any, prefilter: Any = None, *, problem: str = "", name: str = ""
) -> Design:
    """A :class:`~qftsynth.design.Design` from a controller (and prefilter) given in Python.

    Parameters
    ----------
    controller : Design, control.TransferFunction, control.StateSpace or RationalFunction
        A SISO, proper controller ``C``; continuous, or discrete with a numeric ``dt``
        (checked as a sampled-data loop).  A Design is returned as it is (with ``prefilter``
        replaced when given).
    prefilter : LTI or RationalFunction, optional
        A SISO, proper, continuous prefilter ``F``.
    problem : str
        The name of the problem the design is for (stored in the design file).
    name : str
        The design's name.

    Returns
    -------
    Design
        Status ``unchecked`` (a Design given as ``controller`` keeps its own fields).

    Raises
    ------
    InputError
        Key ``controller`` or ``prefilter`` and the reason (MIMO, improper, zero, no
        sample time, wrong type).
    """
    f = _controller_rational(prefilter, "prefilter") if prefilter is not None else None
    if f is not None and f.is_discrete:
        raise InputError("the prefilter must be continuous-time", key="prefilter")
    if isinstance(controller, Design):
        return controller if f is None else replace(controller, prefilter=f)
    c = _controller_rational(controller, "controller")
    return Design(problem=problem, controller=c, prefilter=f, name=name)


def _controller_rational(sys: Any, key: str) -> RationalFunction:
    if isinstance(sys, RationalFunction):
        r = sys
    elif _is_lti(sys):
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise InputError(f"must be SISO, got {sys.noutputs}x{sys.ninputs}", key=key)
        if sys.dt is True:
            raise InputError("a discrete model needs a numeric sample time dt", key=key)
        try:
            r = RationalFunction.from_control(sys)
        except InputError as err:
            raise err.located(key_prefix=key) from None
    else:
        raise InputTypeError(
            "must be a control.TransferFunction, control.StateSpace or "
            f"RationalFunction, got {type(sys).__name__}",
            key=key,
        )
    if all(x == 0 for x in r.num):
        raise InputError("is identically zero", key=key)
    if r.relative_degree < 0:
        raise InputError("is improper (numerator degree above denominator)", key=key)
    if not all(math.isfinite(x) for x in (*r.num, *r.den)):
        raise InputError("has non-finite coefficients", key=key)
    return r


def _is_lti(sys: Any) -> bool:
    """Whether ``sys`` is a python-control transfer function or state space (imported only
    for an object that is neither a RationalFunction nor a Design: it takes seconds)."""
    import control

    return isinstance(sys, (control.TransferFunction, control.StateSpace))

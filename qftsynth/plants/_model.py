"""Rational plant models: :class:`RationalModel`, conversions from expressions and
python-control objects, plants given in z, and the response of one model."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..expr import Expression, parse_expression

SS_DEGREE = 5
"""Models of this order or more also carry a factor-by-factor state-space realisation."""


@dataclass(frozen=True)
class RationalModel:
    """A rational model with an optional pure delay: ``num(s)/den(s) * exp(-delay*s)``.

    ``ss`` optionally keeps a state-space realisation the model came from, which the checker
    prefers for closed-loop poles because expanded coefficients of high-order, lightly damped
    models lose precision.  ``dt`` marks a discrete-time model (a plant given in z):
    ``num(z)/den(z)`` in powers of z with sample time ``dt``, and ``delay`` a whole number of
    samples in seconds (the factor ``z^-k``, ``k = delay/dt``).

    Attributes
    ----------
    num, den : ndarray
        Coefficients in descending powers of s (or of z when ``dt`` is set).
    delay : float
        The pure delay in seconds (0: none).
    ss : control.StateSpace or None
        The realisation the model came from, when it had one.
    dt : float or None
        The sample time of a model given in z; None for a continuous model.
    """

    num: np.ndarray
    den: np.ndarray
    delay: float = 0.0
    ss: object | None = field(default=None, compare=False, repr=False)
    dt: float | None = None

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """Response at ``s = j*omega`` (at ``z = exp(j*omega*dt)`` for a discrete model;
        evaluated from coefficients; see ``ss``)."""
        s = 1j * np.asarray(omega, dtype=float)
        x = np.exp(s * self.dt) if self.dt else s
        out = np.polyval(self.num, x) / np.polyval(self.den, x)
        if self.delay:
            out = out * np.exp(-s * self.delay)
        return out

    def transfer_function(self):
        """The rational part as a :class:`control.TransferFunction` (discrete with ``dt``)."""
        import control

        if self.dt:
            return control.tf(self.num, self.den, self.dt)
        return control.tf(self.num, self.den)


def lti_to_rational(sys, dt: float | None = None) -> tuple[RationalModel, object]:
    """A SISO python-control model as a :class:`RationalModel`: continuous-time, or discrete
    with exactly the sample time ``dt`` of a discrete plant set."""
    import control

    if not isinstance(sys, (control.TransferFunction, control.StateSpace)):
        raise InputError(f"expected a python-control LTI model, got {type(sys).__name__}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(f"plant models must be SISO, got {sys.noutputs}x{sys.ninputs}")
    if dt is None and not sys.isctime():
        raise InputError(
            "plant models must be continuous-time (a discrete model needs the plant's dt)"
        )
    if dt is not None and (sys.isctime() or sys.dt is True or abs(float(sys.dt) - dt) > 1e-9 * dt):
        raise InputError(
            f"a discrete plant with dt = {dt:g} s needs discrete models with "
            f"that sample time, got dt = {sys.dt}"
        )
    tf = control.tf(sys)
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
    if dt is not None:
        return RationalModel(num / den[0], den / den[0], 0.0, None, float(dt)), sys
    ss = sys if isinstance(sys, control.StateSpace) else None
    return RationalModel(num / den[0], den / den[0], 0.0, ss), sys


def discrete_sample_time(dt) -> float | None:
    """The sample time of a plant given in z, validated (None: a continuous plant)."""
    if dt is None:
        return None
    if isinstance(dt, (np.integer, np.floating)):
        dt = float(dt)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
        raise InputError(f"must be a positive sample time in seconds, got {dt!r}", key="dt")
    if dt > 1e4 or dt < 1e-9:
        raise InputError(f"dt = {dt:g} s is not a plausible sample time (1e-9 to 1e4 s)", key="dt")
    return float(dt)


def plant_expression(expr: str | Expression, dt: float | None, key: str) -> Expression:
    """Parse (or check) an expression in s, or in z when the plant has a sample time."""
    variable = "s" if dt is None else "z"
    if isinstance(expr, Expression):
        if expr.variable != variable:
            raise InputError(
                f"is an expression in {expr.variable}; "
                + (
                    "a plant given in z needs dt"
                    if dt is None
                    else f"a plant with dt = {dt:g} s is written in z"
                ),
                key=key,
            )
        return expr
    try:
        return parse_expression(expr, variable=variable)
    except InputError as err:
        raise err.located(key_prefix=key) from None


def born_sampled(dt: float) -> dict:
    """Source entries of a plant given in z: its sample time and its
    :attr:`~qftsynth.plants.PlantSet.sampling`."""
    from ..sampling import Sampling

    return {"discrete_dt": float(dt), "sampling": Sampling(float(dt))}


def expression_model(
    e: Expression,
    env: Mapping[str, float],
    dt: float | None = None,
    coefficients: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> RationalModel:
    """Rational model of an expression; high-order ones keep a sectioned state space so that
    closed-loop poles come from eigenvalues, not from roots of expanded coefficients.  An
    expression in z (``dt``) is a discrete model in coefficients (no state space).
    ``coefficients`` are ``e.rational(env)`` when already computed."""
    num, den, delay = e.rational(env) if coefficients is None else coefficients
    if dt is not None:
        return RationalModel(num, den, 0.0, None, float(dt))
    ss = None
    if den.size - 1 >= SS_DEGREE and num.size <= den.size:
        ss = e.state_space(env)
    return RationalModel(num, den, delay, ss)


def model_list_source(
    models: Sequence[str | Expression | object],
    names: Sequence[str] | None,
    nominal: int,
    dt: float | None,
) -> tuple[list[str], dict]:
    """Labels and source of a model list: the rational model of every entry and, for a
    continuous expression, the expression itself (its responses are evaluated from it).

    Raises
    ------
    InputError
        Keyed ``models[i]`` of the first entry that is not a model without parameters in the
        plant's variable (s, or z with ``dt``), or ``nominal``, ``names``, ``dt``.
    """
    dt = discrete_sample_time(dt)
    if len(models) == 0:
        raise InputError("a model list needs at least one model", key="models")
    rationals: list[RationalModel] = []
    exprs: list[Expression | None] = []
    for i, m in enumerate(models):
        try:
            if isinstance(m, (str, Expression)):
                e = plant_expression(m, dt, "") if dt is not None or isinstance(m, str) else m
                if e.variable == "z" and dt is None:
                    raise InputError(
                        "is an expression in z: a plant given in z needs its sample time dt"
                    )
                if e.parameters:
                    raise InputError(f"model has free parameters {', '.join(e.parameters)}")
                rationals.append(expression_model(e, {}, dt))
                exprs.append(e if dt is None else None)
            else:
                rationals.append(lti_to_rational(m, dt)[0])
                exprs.append(None)
        except InputError as err:
            raise err.located(key_prefix=f"models[{i}]") from None
    if not 0 <= nominal < len(models):
        raise InputError(f"nominal index {nominal} outside 0..{len(models) - 1}", key="nominal")
    labels = list(names) if names is not None else [f"model {i}" for i in range(len(models))]
    if len(labels) != len(models):
        raise InputError("names and models differ in length", key="names")
    source: dict = {"rationals": rationals, "exprs": exprs}
    if dt is not None:
        source.update(born_sampled(dt))
    return labels, source


def model_list_response(src: Mapping, w: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Responses ``(idx.size, n_freq)`` of the members ``idx`` of a model list at
    ``s = j*w``: from the expression where the member came as one, else from its model."""
    rows = []
    for i in idx:
        e = src["exprs"][i]
        rows.append(
            e.frequency_response(w) if e is not None else model_response(src["rationals"][i], w)
        )
    return np.array(rows).reshape(len(idx), w.size)


def member_model(m) -> RationalModel:
    """One member of a model list: an expression without parameters or an LTI object."""
    if isinstance(m, (str, Expression)):
        e = m if isinstance(m, Expression) else parse_expression(m)
        if e.parameters:
            raise InputError(f"model has free parameters {', '.join(e.parameters)}")
        return expression_model(e, {})
    return lti_to_rational(m)[0]


def fixed_model(m, key: str) -> RationalModel:
    """A model without parameters (a disk's nominal or weight): an expression, a
    :class:`RationalModel` or an LTI object (an expression gives coefficients only)."""
    if isinstance(m, (str, Expression)):
        e = m if isinstance(m, Expression) else parse_expression(m)
        if e.parameters:
            raise InputError(f"has free parameters {', '.join(e.parameters)}", key=key)
        return RationalModel(*e.rational())
    if isinstance(m, RationalModel):
        return m
    return lti_to_rational(m)[0]


def model_response(m: RationalModel, w: np.ndarray) -> np.ndarray:
    """Response of a model at ``s = j*w``: from its state space where it keeps one (the
    accurate form of a high-order model), else from its coefficients."""
    if m.ss is not None:
        import control

        resp = control.frequency_response(m.ss, w)
        out = np.asarray(resp.complex).reshape(-1)
        return out * np.exp(-1j * w * m.delay) if m.delay else out
    return m.frequency_response(w)

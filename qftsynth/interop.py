"""python-control in and out: problems, specs and designs from python-control objects.

This is the one place where python-control objects (:class:`control.TransferFunction`,
:class:`control.StateSpace`, :class:`control.FrequencyResponseData`) become qftsynth objects.
Everything it builds goes through the same validators as a problem file, so a mistake raises
:class:`~qftsynth.errors.InputError` naming the argument (``plants[2]``, ``specs[0].bound``,
``check.points``) and the reason, before any computation.

The way out is on the design itself: :meth:`qftsynth.design.Design.to_control` gives the
controller and prefilter, :meth:`qftsynth.design.Design.c_total` the whole feedback controller
of an ESO design, ``C_total = H1'·(F_o·C_o + H2)`` (Ranka 2016, §3.1.3, Fig. 3.4), built from
the closed forms of :func:`qftsynth.eso.total_controller`.  :func:`to_control` and
:func:`c_total` here are the same calls as functions.

Examples
--------
>>> import control
>>> from qftsynth import interop
>>> s = control.tf("s")
>>> problem = interop.make_problem(
...     "lead", interop.plant_family(lambda k, a: k * a / (s * (s + a)),
...                                  {"k": [1, 10], "a": [1, 10]}),
...     [0.1, 1, 10], [interop.spec("stability", bound=1.2)],
...     controller=("k*(s/z + 1)/(s/p + 1)",
...                 {"k": [0.01, 1e4], "z": [0.01, 1e3], "p": [0.1, 1e4]}))
>>> problem.plant.size
26

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*.
  PhD dissertation, Case Western Reserve University.
  Chapter 3: the ESO loop and the total controller.
- Borghesani, C., Chait, Y. and Yaniv, O. (2003). *The QFT Frequency Domain Control
  Design Toolbox for use with MATLAB, User's Guide*.  Terasoft.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import control
import numpy as np

from .design import Design, as_design
from .errors import InputError, InputTypeError
from .parsing import (  # the file path's own validators: a problem built here meets its rules
    CheckOptions,
    EsoSetup,
    SolverOptions,
    parse_check,
    parse_eso,
    parse_solver,
    proper_set,
)
from .plants import PlantSet
from .problem import Problem
from .specs import Spec
from .structures import Structure
from .weights import Weight

__all__ = [
    "plant_set",
    "plant_family",
    "weight",
    "spec",
    "structure",
    "make_problem",
    "as_design",
    "to_control",
    "c_total",
    "expression_of",
]

_LTI = (control.TransferFunction, control.StateSpace)


# -- in: plants ----------------------------------------------------------------------------


def plant_set(plants: Any, *, names: Sequence[str] | None = None, nominal: int = 0) -> PlantSet:
    """A plant set from python-control objects.

    Parameters
    ----------
    plants : LTI, FrequencyResponseData, PlantSet or sequence of them
        A list of SISO continuous-time ``TransferFunction``/``StateSpace`` models (one member
        each; expression strings are accepted too), or one or more SISO
        ``FrequencyResponseData`` on a common frequency grid (measured members), or a
        :class:`~qftsynth.plants.PlantSet` (returned as it is).
    names : sequence of str, optional
        One label per member.
    nominal : int
        Index of the nominal member.

    Returns
    -------
    PlantSet
        ``kind == "models"`` for LTI models, ``"frd"`` for frequency-response data.

    Raises
    ------
    InputError
        Key ``plants[i]`` for a member that is not SISO, not continuous-time, improper or of
        an unsupported type; ``plants`` when FRD and models are mixed or grids differ.
    """
    if isinstance(plants, PlantSet):
        return plants
    if isinstance(plants, (*_LTI, control.FrequencyResponseData, str)):
        plants = [plants]
    if not isinstance(plants, Sequence) or not plants:
        raise InputTypeError(
            f"must be a non-empty list of python-control models, got {type(plants).__name__}",
            key="plants",
        )
    frd = [isinstance(p, control.FrequencyResponseData) for p in plants]
    if any(frd) and not all(frd):
        raise InputError("mixes FrequencyResponseData with models; give one kind", key="plants")
    if all(frd):
        return _frd_set(plants, names, nominal)
    for i, p in enumerate(plants):
        if not isinstance(p, (*_LTI, str)):
            raise InputTypeError(
                f"must be a control.TransferFunction, control.StateSpace or "
                f"an expression string, got {type(p).__name__}",
                key=f"plants[{i}]",
            )
        if isinstance(p, _LTI):
            _check_siso_continuous(p, f"plants[{i}]")
    try:
        ps = PlantSet.from_models(list(plants), names=names, nominal=nominal)
    except InputError as err:
        raise _plants_key(err) from None
    return _proper(ps)


def plant_family(
    family: Callable[..., Any],
    params: Mapping[str, float | Sequence[float]],
    nominal: Mapping[str, float] | None = None,
    *,
    samples: int | None = None,
    random: int = 0,
    seed: int = 0,
) -> PlantSet:
    """A parametric family given as a Python function returning a python-control model.

    ``family(**values)`` is called at the nominal point, at every point of a grid of
    ``samples`` values per interval parameter (which contains every vertex of the box) and
    at ``random`` seeded points, exactly as an expression family is sampled; the checker
    calls it again on its own denser sample.  The templates of a QFT problem (chapter 2 of
    Ranka 2016) are the responses of these members.

    Parameters
    ----------
    family : callable
        ``family(**params) -> control.TransferFunction | control.StateSpace``.
    params : mapping
        Each parameter as a number or an interval ``[lo, hi]``.
    nominal : mapping, optional
        Nominal values (default: the lower corner of the box).
    samples, random, seed
        Grid points per interval, extra random members and their seed.  Without ``samples``
        the grid is chosen from the number of interval parameters
        (:func:`qftsynth.plants.default_axis_samples` with ``top = 5``: 5 per axis for up to
        three parameters, 4 for four, 3 for five, the box's vertices from six on); the
        checker's own sample is the one of ``samples = 5`` either way.

    Returns
    -------
    PlantSet
        An explicit family: its members' models, their parameter values and the nominal.

    Examples
    --------
    >>> import control
    >>> s = control.tf("s")
    >>> plant_family(lambda k, a: k / (s * (s + a)), {"k": [1, 10], "a": 2}).size
    6
    """
    ps = PlantSet.from_family(family, params, nominal, samples=samples, random=random, seed=seed)
    return _proper(ps)


def _frd_set(plants: Sequence, names: Sequence[str] | None, nominal: int) -> PlantSet:
    # every member on the grid of the first (the caller has checked that there is one)
    omega = np.asarray(plants[0].omega, dtype=float)
    rows = []
    for i, f in enumerate(plants):
        key = f"plants[{i}]"
        if f.ninputs != 1 or f.noutputs != 1:
            raise InputError(f"must be SISO, got {f.noutputs}x{f.ninputs}", key=key)
        w = np.asarray(f.omega, dtype=float)
        data = np.asarray(f.frdata if hasattr(f, "frdata") else f.fresp)
        if i > 0 and (w.shape != omega.shape or not np.allclose(w, omega, rtol=1e-12, atol=0)):
            raise InputError(
                "every FrequencyResponseData must share one frequency grid "
                f"(plants[0] has {omega.size} points)",
                key=key,
            )
        rows.append(data.reshape(-1))
    if names is not None and len(names) != len(rows):
        raise InputError(f"{len(names)} names for {len(rows)} members", key="names")
    return PlantSet.from_frd(omega, np.array(rows), names=names, nominal=nominal)


def _check_siso_continuous(sys: Any, key: str) -> None:
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(f"must be SISO, got {sys.noutputs}x{sys.ninputs}", key=key)
    if not sys.isctime():
        raise InputError("must be continuous-time (dt = 0)", key=key)


def _plants_key(err: InputError) -> InputError:
    # PlantSet names members as in a file's [plant] models; here the argument is ``plants``
    key = err.key or ""
    if key.startswith("models"):
        return InputError(err.reason, key="plants" + key[len("models") :])
    return err


def _proper(ps: PlantSet) -> PlantSet:
    try:
        return proper_set(ps)
    except InputError as err:
        raise _plants_key(err) from None


# -- in: specs and structures --------------------------------------------------------------


def expression_of(sys: Any, key: str = "model") -> str:
    """The expression text of a SISO continuous-time LTI model, coefficients to round-off.

    Coefficients are printed with ``repr(float)``, so parsing the text gives the same
    polynomials bit for bit.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        A SISO continuous-time model.
    key : str
        The name used in error messages.

    Returns
    -------
    str
        ``(b_m*s^m + ...)/(a_n*s^n + ...)`` in ``s``.

    Raises
    ------
    InputError
        Not an LTI model, not SISO or not continuous-time, or identically zero (naming
        ``key``).
    """
    if not isinstance(sys, _LTI):
        raise InputTypeError(
            f"must be a control.TransferFunction or StateSpace, got {type(sys).__name__}", key=key
        )
    _check_siso_continuous(sys, key)
    tf = control.tf(sys)
    num = np.trim_zeros(np.atleast_1d(np.asarray(tf.num[0][0], dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(tf.den[0][0], dtype=float)), "f")
    if num.size == 0:
        raise InputError("is identically zero", key=key)
    return f"({_poly_text(num)})/({_poly_text(den)})"


def _poly_text(c: np.ndarray) -> str:
    n = c.size - 1
    terms = []
    for i, a in enumerate(c):
        if a == 0:
            continue
        k = n - i
        mag = repr(abs(float(a)))
        body = mag if k == 0 else f"{mag}*s" if k == 1 else f"{mag}*s^{k}"
        sign = "-" if a < 0 else "+"
        terms.append((sign, body))
    if not terms:
        return "0"
    first = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    return " ".join([first] + [f"{sg} {b}" for sg, b in terms[1:]])


def weight(value: Any, key: str = "bound") -> Weight:
    """A spec bound from a positive number, an expression string or a python-control model.

    The magnitude ``|W(jω)|`` is the bound; a model is stored as its expression text
    (:func:`expression_of`), so the problem reads the same as the equivalent TOML file.

    Parameters
    ----------
    value : float, str or control LTI
        A positive number, an expression in ``s`` or a SISO continuous-time model.
    key : str
        The name used in error messages.

    Returns
    -------
    Weight
        The bound's magnitude function.
    """
    if isinstance(value, Weight):
        return value
    if isinstance(value, _LTI):
        value = expression_of(value, key)
    if isinstance(value, (np.integer, np.floating)):
        value = float(value)
    return Weight.parse(value, key=key)


def spec(
    kind: str,
    *,
    bound: Any = None,
    lower: Any = None,
    upper: Any = None,
    form: Literal["bounds", "spread"] = "bounds",
    band: Sequence[float] | None = None,
    name: str = "",
) -> Spec:
    """One specification; bounds as numbers, expression strings or python-control models.

    Parameters
    ----------
    kind : str
        One of :data:`qftsynth.specs.SPEC_KINDS` (``stability``: ``|T| <= bound``;
        ``tracking``: ``lower <= |F·T| <= upper``, ...; see :mod:`qftsynth.specs`).
    bound, lower, upper
        Bounds: a positive number, an expression in ``s`` or a SISO LTI model.
    form : {"bounds", "spread"}
    band : (lo, hi), optional
        rad/s.
    name : str

    Returns
    -------
    Spec
        The validated spec.

    Examples
    --------
    >>> import control
    >>> spec("tracking", lower=control.tf([120], [1, 17, 82, 120]),
    ...      upper=control.tf([0.6584, 19.752], [1, 4, 19.752]), band=(0, 15)).kind
    'tracking'
    """
    # the weights first: their errors come before the band's
    bound_w = None if bound is None else weight(bound, "bound")
    lower_w = None if lower is None else weight(lower, "lower")
    upper_w = None if upper is None else weight(upper, "upper")
    if band is not None:
        if (
            isinstance(band, (str, bytes))
            or not isinstance(band, (Sequence, np.ndarray))
            or len(band) != 2
        ):
            raise InputError("band must be (lo, hi) in rad/s", key="band")
        band = (float(band[0]), float(band[1]))
    return Spec(
        kind=kind,
        form=form,
        band=band,
        name=name,
        bound=bound_w,
        lower=lower_w,
        upper=upper_w,
    )


def structure(
    expr: str, params: Mapping[str, Any], initial: Mapping[str, float] | None = None
) -> Structure:
    """A controller or prefilter structure: an expression and the range of each parameter.

    The same as a ``[controller]`` table: ``params`` maps every parameter of ``expr`` to a
    range ``[lo, hi]`` (or a number to fix it).

    Parameters
    ----------
    expr : str
        The transfer function in ``s`` (or ``z``) of the named parameters, e.g.
        ``"k*(s/z + 1)/(s/p + 1)"``.
    params : mapping
        Each parameter's range ``[lo, hi]``, or a number to fix it.
    initial : mapping, optional
        Starting values of some parameters.

    Returns
    -------
    Structure
        The validated structure.
    """
    return Structure.parse(expr, params, initial)


def _structure_arg(value: Any, key: str) -> Structure | None:
    if value is None or isinstance(value, Structure):
        return value
    try:
        if isinstance(value, Mapping):
            unknown = set(value) - {"structure", "params", "initial"}
            if unknown:
                raise InputError(
                    f"unknown key {sorted(unknown)[0]!r} (expected structure, params, initial)"
                )
            return structure(value["structure"], value.get("params", {}), value.get("initial"))
        if isinstance(value, tuple) and len(value) in (2, 3):
            return structure(*value)
    except KeyError:
        raise InputError("needs a structure", key=key) from None
    except InputError as err:
        raise err.located(key_prefix=key) from None
    raise InputTypeError(
        "must be a Structure, a (structure, params) pair or a mapping with "
        f"structure and params, got {type(value).__name__}",
        key=key,
    )


def _spec_arg(value: Any, i: int) -> Spec:
    try:
        if isinstance(value, Spec):
            return value
        if isinstance(value, Mapping):
            raw = dict(value)
            for k in ("bound", "lower", "upper"):
                if k in raw:
                    raw[k] = weight(raw[k], k)
            kind = raw.pop("kind", None)
            if kind is None:
                raise InputError("missing kind", key="kind")
            return spec(kind, **raw)
    except TypeError as err:
        raise InputError(f"invalid spec arguments: {err}") from None
    except InputError as err:
        raise err.located(key_prefix=f"specs[{i}]") from None
    raise InputTypeError(
        f"must be a Spec or a mapping, got {type(value).__name__}", key=f"specs[{i}]"
    )


# -- in: problems --------------------------------------------------------------------------


def make_problem(
    name: str,
    plants: Any,
    design_frequencies: Sequence[float],
    specs: Sequence[Spec | Mapping[str, Any]],
    *,
    controller: Any = None,
    prefilter: Any = None,
    eso: EsoSetup | Mapping[str, Any] | None = None,
    objective: str = "min_hf_gain",
    check: CheckOptions | Mapping[str, Any] | None = None,
    solver: SolverOptions | Mapping[str, Any] | None = None,
    description: str = "",
    phase_step: float = 1.0,
) -> Problem:
    """A validated :class:`~qftsynth.problem.Problem` from Python objects.

    The counterpart of a problem file: the result synthesises and checks exactly like the
    equivalent TOML problem (``tests/test_interop.py`` shows identical certificates).

    Parameters
    ----------
    name : str
        ``[a-z0-9_-]+``.
    plants : PlantSet, LTI models, FrequencyResponseData
        Anything :func:`plant_set` accepts; use :func:`plant_family` for a parametric family.
    design_frequencies : sequence of float
        rad/s, positive; sorted here.
    specs : sequence of Spec or mapping
        Loop specifications (mappings take the keys of a ``[[spec]]`` table; bounds may be
        python-control models).
    controller, prefilter : Structure, (expr, params) or mapping, optional
        The structures to synthesise (a ``[controller]`` table as a mapping).
    eso : EsoSetup or mapping, optional
        The ``[eso]`` table (order, b0, omega0, feedforward, spec).
    objective : str
        ``min_hf_gain``, ``max_lf_gain`` or ``min_crossover``.
    check : CheckOptions or mapping, optional
        Checker settings; a mapping takes ``min``, ``max``, ``points`` (the
        ``[frequencies.check]`` keys) and ``plants``, ``seed``, ``refine`` (``[check]``).
        Defaults as in a file: one decade beyond the design frequencies on each side.
    solver : SolverOptions or mapping, optional
        ``backend``, ``seed``, ``time_limit``.
    description : str
    phase_step : float
        Nichols-bound phase step, degrees.

    Returns
    -------
    Problem
        The validated problem.

    Raises
    ------
    InputError
        Naming the argument (``plants[1]``, ``specs[0].bound``, ``check.points``, ...).
    """
    ps = plant_set(plants)
    if isinstance(design_frequencies, (str, bytes)) or not isinstance(
        design_frequencies, (Sequence, np.ndarray)
    ):
        raise InputTypeError("must be a sequence of frequencies in rad/s", key="design_frequencies")
    freqs = []
    for i, v in enumerate(design_frequencies):
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float, np.integer, np.floating))
            or not math.isfinite(float(v))
            or float(v) <= 0
        ):
            raise InputError(
                f"must be a finite positive number, got {v!r}", key=f"design_frequencies[{i}]"
            )
        freqs.append(float(v))
    if len(set(freqs)) != len(freqs):
        raise InputError("repeated frequency", key="design_frequencies")
    freqs.sort()
    if isinstance(specs, (Spec, Mapping)):
        specs = [specs]
    spec_objs = tuple(_spec_arg(s, i) for i, s in enumerate(specs))
    if isinstance(check, CheckOptions):
        check_opts = check
    else:
        raw = dict(check or {})
        unknown = set(raw) - {"min", "max", "points", "plants", "seed", "refine"}
        if unknown:
            raise InputError(
                f"unknown key {sorted(unknown)[0]!r} (expected min, max, points, "
                "plants, seed, refine)",
                key="check",
            )
        grid = {k: raw[k] for k in ("min", "max", "points") if k in raw}
        opts = {k: raw[k] for k in ("plants", "seed", "refine") if k in raw}
        try:
            check_opts = parse_check(grid, opts, tuple(freqs) or (1.0,), ps)
        except InputError as err:
            raise _check_key(err) from None
    if isinstance(solver, SolverOptions):
        solver_opts = solver
    else:
        try:
            solver_opts = parse_solver(dict(solver or {}))
        except InputError as err:
            raise err.located(key_prefix="solver") from None
    if eso is None or isinstance(eso, EsoSetup):
        eso_setup = eso
    else:
        try:
            eso_setup = parse_eso(_eso_mapping(eso))
        except KeyError as err:
            raise InputError("missing required key", key=f"eso.{err.args[0]}") from None
        except InputError as err:
            raise err.located(key_prefix="eso") from None
    return Problem(
        name=name,
        description=description,
        plant=ps,
        design_frequencies=tuple(freqs),
        specs=spec_objs,
        controller=_structure_arg(controller, "controller"),
        prefilter=_structure_arg(prefilter, "prefilter"),
        objective=objective,
        solver=solver_opts,
        check=check_opts,
        eso=eso_setup,
        phase_step=phase_step,
    )


def _check_key(err: InputError) -> InputError:
    # the file validator names keys as in [frequencies.check] / [check]
    key = err.key or "check"
    return InputError(err.reason, key=key if key.startswith("check") else f"check.{key}")


def _eso_mapping(raw: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(raw)
    ff = out.get("feedforward")
    if isinstance(ff, Structure):
        out["feedforward"] = {
            "structure": ff.expression.text,
            "params": {k: list(v) for k, v in ff.ranges.items()},
            "initial": dict(ff.initial),
        }
    elif isinstance(ff, tuple):
        out["feedforward"] = {"structure": ff[0], "params": ff[1]}
    specs = out.get("spec", [])
    if specs and isinstance(specs[0], Spec):
        out["spec"] = [s.to_json() for s in specs]
    return out


# -- in: designs ---------------------------------------------------------------------------


# -- out -----------------------------------------------------------------------------------


def to_control(design: Design) -> tuple[control.TransferFunction, control.TransferFunction | None]:
    """``(C, F)`` of a design as python-control transfer functions (``F`` None if absent).

    For an ESO design ``C`` is the outer controller C_o; see :func:`c_total`.

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    C : control.TransferFunction
        The controller (``C_o`` for an ESO design).
    F : control.TransferFunction or None
        The prefilter.
    """
    return design.to_control()


def c_total(design: Design) -> control.TransferFunction:
    """The whole feedback controller ``u = -C_total·y`` (for an ESO design
    ``C_total = H1'·(F_o·C_o + H2)``, Ranka 2016 §3.1.3; otherwise C itself).

    Parameters
    ----------
    design : Design
        A plain or an ESO design.

    Returns
    -------
    control.TransferFunction
        ``C_total`` (discrete for a discrete design).
    """
    return design.c_total()

"""Uncertain plant sets and their templates (dissertation chapter 2, eq. 3.8).

A :class:`PlantSet` is a finite, sampled family of plants.  Every kind answers the same
questions: the frequency response of every member on a grid (the *templates*, an array of shape
``(n_plants, n_freq)``), the nominal member, a rational model per member where one exists, and a
denser re-sampling for the independent checker.

Kinds
-----
``parametric``
    An expression with interval parameters, sampled on a grid of ``samples`` points per interval
    parameter plus every vertex of the box and a seeded random fill.
``models``
    A finite list of models (expressions or python-control LTI objects), e.g. one per telescope
    elevation.
``frd``
    Measured frequency-response data (no rational model).
``disk``
    A nominal with multiplicative (``P0*(1 + W*Δ)``) or additive (``P0 + W*Δ``) disk uncertainty
    ``|Δ| <= 1`` (eq. 3.8), represented at each frequency by points on the boundary of the disk.

A parametric family or a model list may also carry a disk around *every* member
(:meth:`PlantSet.with_member_disks`): its responses are the members' (the disks' centres) and
consumers take the worst case over each disk from its centre and radius.

A parametric family or a model list may also be given directly in discrete time, in ``z`` with a
sample time (``dt``; :meth:`PlantSet.from_expression`, :meth:`PlantSet.from_models`): a plant
seen by a digital controller, whose members are the pulse transfer functions themselves.  Such
a set is born sampled (:attr:`PlantSet.sampling`), so it enters the sampled-data path exactly
where a ZOH-sampled continuous set does, with the ZOH step skipped
(:meth:`PlantSet.zoh_models`).
"""

from __future__ import annotations

import csv
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ._validate import csv_number, did_you_mean, finite_number, unused_name_hint
from .errors import InputError
from .expr import Expression, parse_expression

__all__ = [
    "PlantSet",
    "RationalModel",
    "Interval",
    "MAX_MEMBERS",
    "DESIGN_BUDGET",
    "DEFAULT_SAMPLES",
    "default_axis_samples",
]

MAX_MEMBERS = 200_000
"""Largest parameter grid accepted (members)."""

DEFAULT_SAMPLES = 10
"""Per-axis count an expression family without ``samples`` is checked as if it had stated: the
checker's dense sample (:meth:`PlantSet.resample`) derives from it, so choosing a smaller
design grid never thins the check."""

FAMILY_SAMPLES = 5
"""Per-axis count of a callable family without ``samples`` (:meth:`PlantSet.from_family`): the
top of its default design grid and what its checker sample derives from."""

DESIGN_BUDGET = 300
"""Most grid members the default design sample (no ``samples``) has while more than the box's
vertices fit: a few hundred members keep one exchange round at seconds, and the exchange adds
the checker's violating members anyway (docs/synthesis.md, §4)."""

Interval = tuple[float, float]


@dataclass(frozen=True)
class RationalModel:
    """A rational model with an optional pure delay: ``num(s)/den(s) * exp(-delay*s)``.

    ``ss`` optionally keeps a state-space realisation the model came from, which the checker
    prefers for closed-loop poles because expanded coefficients of high-order, lightly damped
    models lose precision.  ``dt`` marks a discrete-time model (a plant given in z):
    ``num(z)/den(z)`` in powers of z with sample time ``dt``, and ``delay`` a whole number of
    samples in seconds (the factor ``z^-k``, ``k = delay/dt``).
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


def _lti_to_rational(sys, dt: float | None = None) -> tuple[RationalModel, object]:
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


def _discrete_dt(dt) -> float | None:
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


def _z_expression(expr: str | Expression, dt: float | None, key: str) -> Expression:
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


def default_axis_samples(
    n_free: int, *, top: int = DEFAULT_SAMPLES, budget: int = DESIGN_BUDGET
) -> int:
    """Per-axis grid points of the default design sample over ``n_free`` interval parameters.

    The largest count ``p <= top`` whose full grid ``p**n_free`` has at most ``budget``
    members, but never below 2: every vertex of the box is always a design plant, even when
    the vertices alone exceed the budget (``2**n_free``).

    Parameters
    ----------
    n_free : int
        Interval parameters with ``lo < hi`` (fixed or degenerate ones add no axis).
    top : int
        The count used while the budget allows it (the default of one or two parameters).
    budget : int
        Most grid members wanted.

    Returns
    -------
    int
        E.g. with the defaults: 10 for one or two parameters, 6 for three, 4 for four, 3 for
        five and 2 (the vertices) from six on.

    Examples
    --------
    >>> [default_axis_samples(n) for n in range(1, 9)]
    [10, 10, 6, 4, 3, 2, 2, 2]
    """
    per = max(2, int(top))
    # a grid of p points per axis has p**n members: step down until it fits, vertices last
    while per > 2 and per**n_free > budget:
        per -= 1
    return per


def _design_samples(
    intervals: Mapping[str, Interval], samples: int | None, top: int
) -> tuple[int, int]:
    """``(design, basis)`` per-axis counts: the design grid's and the one the checker's
    resample derives from.  An explicit ``samples`` is both; without one the design grid is
    :func:`default_axis_samples` and the checker keeps ``top``, today's default."""
    if samples is not None:
        return int(samples), int(samples)
    n_free = sum(1 for lo, hi in intervals.values() if lo < hi)
    if 2**n_free > MAX_MEMBERS:
        raise InputError(
            f"{n_free} interval parameters have {2**n_free} vertices "
            f"(limit {MAX_MEMBERS}); fix some parameters",
            key="params",
        )
    return default_axis_samples(n_free, top=top), int(top)


class PlantSet:
    """A finite sampled family of SISO plants.

    Do not call the constructor; use :meth:`from_expression`, :meth:`from_models`,
    :meth:`from_frd`, :meth:`from_csv` or :meth:`from_disk`.  Instances are immutable.

    Attributes
    ----------
    kind : {"parametric", "models", "frd", "disk"}
    size : int
        Number of members.
    nominal_index : int
        Index of the nominal member in every response array.
    labels : tuple of str
        A human-readable name per member (parameter values, model name, disk angle).
    """

    kind: str

    def __init__(self, *, kind: str, labels: Sequence[str], nominal_index: int, source: dict):
        self.kind = kind
        self.labels = tuple(labels)
        self.nominal_index = int(nominal_index)
        self._source = source
        # a plant set never changes, so derived members are computed once: the checker asks
        # for the same sample and its rational models at every exchange round
        self._memo: dict = {}

    # -- constructors -----------------------------------------------------------------------

    @classmethod
    def from_expression(
        cls,
        expr: str | Expression,
        params: Mapping[str, float | Sequence[float]],
        nominal: Mapping[str, float] | None = None,
        *,
        samples: int | None = None,
        random: int = 0,
        seed: int = 0,
        dt: float | None = None,
    ) -> PlantSet:
        """Sample an expression whose parameters are numbers or intervals ``[lo, hi]``.

        The sample is the grid of ``samples`` points per interval parameter (which contains
        every vertex of the box), plus ``random`` seeded uniform points, plus the nominal.
        Without ``samples`` the per-axis count depends on the number of interval parameters
        (:func:`default_axis_samples`: at most :data:`DESIGN_BUDGET` grid members, never fewer
        than the vertices); the checker's :meth:`resample` is then the one of
        ``samples = DEFAULT_SAMPLES``, as dense as before.

        Parameters
        ----------
        expr : str or Expression
            Rational function of ``s``, e.g. ``"k*a/(s*(s+a))"``.
        params : mapping
            Each parameter of ``expr`` as a number (fixed) or ``[lo, hi]`` interval.
        nominal : mapping, optional
            Nominal values; default the lower corner of the box.
        samples : int, optional
            Grid points per interval parameter (>= 2); default: chosen from the number of
            interval parameters (see above).
        random : int
            Extra uniformly random members (seeded by ``seed``).
        dt : float, optional
            A plant given directly in discrete time: ``expr`` is a transfer function in ``z``
            with sample time ``dt`` (no ZOH is applied to it; :attr:`sampling` is set).
        """
        dt = _discrete_dt(dt)
        e = _z_expression(expr, dt, "expr") if dt is not None or isinstance(expr, str) else expr
        if isinstance(e, Expression) and e.variable == "z" and dt is None:
            raise InputError(
                "is an expression in z: a plant given in z needs its sample time dt", key="expr"
            )
        fixed, intervals = _split_params(e, params)
        if samples is not None and samples < 2 and intervals:
            raise InputError("samples must be >= 2 so that every vertex is included", key="samples")
        nom = _nominal(fixed, intervals, nominal)
        _check_box_defined(e, fixed, intervals, nom)
        per, basis = _design_samples(intervals, samples, DEFAULT_SAMPLES)
        names, pts = _box_points(intervals, nom, per, random, seed)
        out = cls._parametric(e, fixed, intervals, names, pts, nom, basis)
        # kept so that the w-plane family of a sampled-data problem has the same members
        out._source.update(random=int(random), seed=int(seed))
        if dt is not None:
            out._source.update(_born_sampled(dt))
        return out

    @classmethod
    def _parametric(
        cls,
        e: Expression,
        fixed: dict,
        intervals: dict,
        names: list[str],
        pts: np.ndarray,
        nom: dict,
        samples: int = 5,
    ) -> PlantSet:
        # ``samples`` is the per-axis count the checker's resample derives from, which is not
        # the design grid's when the default chose a coarser one (_design_samples)
        labels = [
            ", ".join(f"{n}={v:.6g}" for n, v in zip(names, row, strict=True)) or "nominal"
            for row in pts
        ]
        return cls(
            kind="parametric",
            labels=labels,
            nominal_index=0,
            source={
                "expr": e,
                "fixed": fixed,
                "intervals": intervals,
                "names": names,
                "points": pts,
                "nominal": nom,
                "samples": samples,
            },
        )

    @classmethod
    def from_models(
        cls,
        models: Sequence[str | Expression | object],
        *,
        names: Sequence[str] | None = None,
        nominal: int = 0,
        dt: float | None = None,
    ) -> PlantSet:
        """A finite set of models: expressions in ``s`` or python-control SISO LTI objects.

        With ``dt`` the models are given in discrete time, all with that sample time:
        expressions in ``z`` or discrete python-control models (no ZOH is applied to them;
        :attr:`sampling` is set).
        """
        dt = _discrete_dt(dt)
        if len(models) == 0:
            raise InputError("a model list needs at least one model", key="models")
        rationals: list[RationalModel] = []
        exprs: list[Expression | None] = []
        for i, m in enumerate(models):
            try:
                if isinstance(m, (str, Expression)):
                    e = _z_expression(m, dt, "") if dt is not None or isinstance(m, str) else m
                    if e.variable == "z" and dt is None:
                        raise InputError(
                            "is an expression in z: a plant given in z needs its sample time dt"
                        )
                    if e.parameters:
                        raise InputError(f"model has free parameters {', '.join(e.parameters)}")
                    rationals.append(_expression_model(e, {}, dt))
                    exprs.append(e if dt is None else None)
                else:
                    rationals.append(_lti_to_rational(m, dt)[0])
                    exprs.append(None)
            except InputError as err:
                raise err.located(key_prefix=f"models[{i}]") from None
        if not 0 <= nominal < len(models):
            raise InputError(f"nominal index {nominal} outside 0..{len(models) - 1}", key="nominal")
        labels = list(names) if names is not None else [f"model {i}" for i in range(len(models))]
        if len(labels) != len(models):
            raise InputError("names and models differ in length", key="names")
        out = cls(
            kind="models",
            labels=labels,
            nominal_index=nominal,
            source={"rationals": rationals, "exprs": exprs},
        )
        if dt is not None:
            out._source.update(_born_sampled(dt))
        return out

    @classmethod
    def from_family(
        cls,
        family: Callable[..., object],
        params: Mapping[str, float | Sequence[float]],
        nominal: Mapping[str, float] | None = None,
        *,
        samples: int | None = None,
        random: int = 0,
        seed: int = 0,
    ) -> PlantSet:
        """A family given as a function of named parameters, e.g. ``lambda k, a: control.tf(...)``.

        The function is sampled like an expression (:meth:`from_expression`): the nominal,
        the grid of ``samples`` points per interval parameter (every vertex of the box among
        them) and ``random`` seeded points.  Without ``samples`` the per-axis count is
        :func:`default_axis_samples` with ``top = 5`` (every member is a call of user code)
        and the checker's sample is the one of ``samples = 5``.  Each call must return a model
        accepted by :meth:`from_models` (a python-control SISO LTI object or an expression
        string).
        The checker's :meth:`resample` calls the function again on its own, denser sample.

        Parameters
        ----------
        family : callable
            Called with the parameters as keyword arguments.
        params : mapping
            Each parameter as a number (fixed) or an interval ``[lo, hi]``.
        nominal : mapping, optional
            Nominal values; default the lower corner of the box.
        samples : int, optional
            Grid points per interval parameter (>= 2); default: chosen from the number of
            interval parameters.
        """
        if not callable(family):
            raise InputError(f"must be callable, got {type(family).__name__}", key="family")
        if not params:
            raise InputError("a family needs at least one parameter", key="params")
        # names sorted as an expression's parameters are: the same family written either way
        # gets the same members in the same order
        fixed, intervals = _split_named(sorted(params), params)
        if samples is not None and samples < 2 and intervals:
            raise InputError("samples must be >= 2 so that every vertex is included", key="samples")
        nom = _nominal(fixed, intervals, nominal)
        per, basis = _design_samples(intervals, samples, FAMILY_SAMPLES)
        names, pts = _box_points(intervals, nom, per, random, seed)
        rationals: list[RationalModel] = []
        labels: list[str] = []
        for row in pts:
            values = {**fixed, **dict(zip(names, row.tolist(), strict=True))}
            label = ", ".join(f"{n}={v:.6g}" for n, v in zip(names, row, strict=True)) or "nominal"
            try:
                model = family(**values)
            except Exception as exc:  # a user function: report where it failed, not a trace
                raise InputError(
                    f"the family raised {type(exc).__name__}: {exc} at {label}", key="family"
                ) from exc
            try:
                rationals.append(_as_member(model))
            except InputError as err:
                raise err.located(key_prefix=f"family({label})") from None
            labels.append(label)
        return cls(
            kind="models",
            labels=labels,
            nominal_index=0,
            source={
                "rationals": rationals,
                "exprs": [None] * len(rationals),
                "family": (family, fixed, intervals, nom, basis),
            },
        )

    @classmethod
    def from_frd(
        cls,
        omega: Sequence[float],
        responses: np.ndarray,
        *,
        names: Sequence[str] | None = None,
        nominal: int = 0,
    ) -> PlantSet:
        """Measured frequency responses ``responses[i, k]`` of plant ``i`` at ``omega[k]``.

        Between measured frequencies the response is interpolated linearly in log-magnitude and
        unwrapped phase against log frequency; outside the measured range it is not defined and
        evaluation raises.
        """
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
        return cls(
            kind="frd",
            labels=labels,
            nominal_index=nominal,
            source={"omega": w, "logmag": logmag, "phase": phase},
        )

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        *,
        nominal: int = 0,
        omega: str | None = None,
        ignore: Sequence[str] | None = None,
    ) -> PlantSet:
        """Read measured data from a CSV file (``#`` lines are comments, ``omega`` in rad/s).

        Two layouts.  Without ``omega`` and ``ignore``: a header row, then
        ``omega, re_1, im_1, re_2, im_2, ...`` (the names come from the header, a ``_re`` /
        ``.re`` suffix dropped).  With either (the *named-column* layout): the column headed
        ``omega`` holds the frequencies (default: the first column), the columns named in
        ``ignore`` are not plant data (a tabulated bound in the same file, a frequency in Hz),
        and every other column is one member's real part ``NAME_re`` immediately followed by
        its imaginary part ``NAME_im``; the members are named ``NAME``, in file order.

        Parameters
        ----------
        path : str or Path
        nominal : int
            Index (0-based, in file order) of the nominal member.
        omega : str, optional
            Header of the frequency column (named-column layout).
        ignore : sequence of str, optional
            Headers of the columns that are not plant data (named-column layout).

        Raises
        ------
        InputError
            Naming the file and the offending line or header: a missing file, a ragged row, a
            non-numeric or non-finite value, an unpaired column, frequencies that do not
            strictly increase, a nominal index out of range.
        """
        path = Path(path)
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
                w_col, pairs, names = _named_frd_columns(header, omega, list(ignore or ()))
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
        try:
            return cls.from_frd(w, resp, names=names, nominal=nominal)
        except InputError as err:
            raise err.located(file=str(path)) from None

    @classmethod
    def from_disk(
        cls,
        nominal: str | Expression | object,
        weight: str | Expression | object,
        kind: Literal["multiplicative", "additive"] = "multiplicative",
        *,
        points: int = 24,
    ) -> PlantSet:
        """Nominal ``P0`` with disk uncertainty ``|Δ| <= 1`` weighted by ``W`` (eq. 3.8).

        Members are ``P0*(1 + W*exp(j*θ_k))`` (multiplicative) or ``P0 + W*exp(j*θ_k)``
        (additive) for ``points`` angles ``θ_k`` on the disk boundary, plus the nominal.  They are
        template points, not LTI systems; stability of the whole disk family is the robust
        stability condition ``|W*T0| < 1`` (multiplicative) or ``|W*C*S0| < 1`` (additive),
        which the checker tests.
        """
        if kind not in ("multiplicative", "additive"):
            raise InputError(f"unknown uncertainty kind {kind!r}", key="uncertainty.kind")
        if points < 3:
            raise InputError("disk needs at least 3 boundary points", key="uncertainty.points")
        p0 = _as_model(nominal, "expr")
        w = _as_model(weight, "uncertainty.weight")
        theta = 2 * np.pi * np.arange(points) / points
        labels = ["nominal"] + [f"disk θ={np.degrees(t):.0f}°" for t in theta]
        return cls(
            kind="disk",
            labels=labels,
            nominal_index=0,
            source={"p0": p0, "w": w, "mode": kind, "theta": theta},
        )

    def with_member_disks(
        self,
        weight: str | Expression | object,
        kind: Literal["multiplicative", "additive"] = "multiplicative",
    ) -> PlantSet:
        """The same family with a disk ``|Δ| <= 1`` around every member (eq. 3.8 per member).

        Member ``P_i`` becomes the set ``P_i*(1 + W*Δ)`` (multiplicative) or ``P_i + W*Δ``
        (additive).  Responses stay those of the members (the disks' centres); the checker
        and synthesis take the worst case over each disk exactly, from its centre and radius
        (:meth:`disk_radius`), and stability of every disk is the robust-stability condition
        around each member.  Parametric families and model lists only.
        """
        if self.kind not in ("parametric", "models"):
            raise InputError(
                "disks around members need a parametric family or a model list", key="uncertainty"
            )
        if self.discrete_dt is not None:
            raise InputError(
                "disk uncertainty is not supported with a plant given in z (dt)", key="uncertainty"
            )
        if kind not in ("multiplicative", "additive"):
            raise InputError(f"unknown uncertainty kind {kind!r}", key="uncertainty.kind")
        w = _as_model(weight, "uncertainty.weight")
        return PlantSet(
            kind=self.kind,
            labels=self.labels,
            nominal_index=self.nominal_index,
            source={**self._source, "member_disk": (w, kind)},
        )

    @property
    def member_disk(self) -> tuple[RationalModel, str] | None:
        """``(W, kind)`` of the disks around every member (:meth:`with_member_disks`), else
        None."""
        return self._source.get("member_disk")

    def disk_radius(self, omega: np.ndarray, centers: np.ndarray) -> np.ndarray:
        """Radius of each member's disk at ``omega`` for member responses ``centers``
        (n_rows, n_freq): ``|P_i·W|`` (multiplicative) or ``|W|`` (additive)."""
        assert self.member_disk is not None, "disk_radius needs disks around the members"
        w, mode = self.member_disk
        W = np.abs(_model_response(w, np.asarray(omega, dtype=float)))
        return (
            np.abs(centers) * W[None, :]
            if mode == "multiplicative"
            else np.broadcast_to(W[None, :], np.shape(centers)).copy()
        )

    # -- queries ----------------------------------------------------------------------------

    @property
    def size(self) -> int:
        return len(self.labels)

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"PlantSet(kind={self.kind!r}, size={self.size})"

    @property
    def has_rational_members(self) -> bool:
        """Whether every member has a rational model (closed-loop poles can be computed)."""
        return self.kind in ("parametric", "models")

    @property
    def frequency_range(self) -> tuple[float, float] | None:
        """Measured range for ``frd`` sets (responses exist only there), else None."""
        if self.kind == "frd":
            w = self._source["omega"]
            return float(w[0]), float(w[-1])
        return None

    @property
    def measured_frequencies(self) -> np.ndarray | None:
        """The measured frequencies (rad/s) of an ``frd`` set, else None."""
        return self._source["omega"].copy() if self.kind == "frd" else None

    @property
    def member_index(self) -> np.ndarray:
        """For every response row, the index of the model it belongs to (per-member bounds).

        A model list answers ``0..n-1``; a disk around each model repeats the model's index
        for every point of its disk.  Other kinds have one member per row.
        """
        idx = self._source.get("member_index")
        return np.arange(self.size) if idx is None else np.asarray(idx).copy()

    @property
    def member_keys(self) -> np.ndarray:
        """What a per-member bound reads of every response row.

        A parametric family answers its parameter values: a structured array with one float
        field per parameter (interval and fixed), one record per member, for bounds that are
        functions of the parameters (:class:`~qftsynth.specs.ParameterWeight`).  Every other
        set answers :attr:`member_index`.  Rows are indexed, sliced and concatenated like the
        response rows.
        """
        if self.kind != "parametric" or "names" not in self._source:
            return self.member_index
        if "member_keys" not in self._memo:
            src = self._source
            names = list(src["names"])
            fixed = {k: float(v) for k, v in src["fixed"].items() if k not in names}
            pts = np.asarray(src["points"], dtype=float)
            if pts.ndim != 2:  # reshape(-1, 0) is ambiguous: a fixed plant has no columns
                pts = pts.reshape(-1, len(names))
            keys = np.zeros(pts.shape[0], dtype=[(n, "f8") for n in names + list(fixed)])
            for j, n in enumerate(names):
                keys[n] = pts[:, j]
            for n, v in fixed.items():
                keys[n] = v
            self._memo["member_keys"] = keys
        return self._memo["member_keys"].copy()

    @property
    def model_count(self) -> int | None:
        """Number of models of a model list (with or without disks around them), else None."""
        if self.kind == "models":
            return len(self._source["rationals"])
        return None

    def response(
        self, omega: Sequence[float] | np.ndarray, members: slice | np.ndarray | None = None
    ) -> np.ndarray:
        """Templates: the response of every member at ``s = j*omega``.

        Returns
        -------
        ndarray of complex, shape (n_members, n_freq)
        """
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        sel = slice(None) if members is None else members
        src = self._source
        if "sampling" in src:
            return self._sampled_response(w, sel)
        if self.kind == "parametric":
            pts = src["points"][sel]
            env = dict(src["fixed"])
            for j, n in enumerate(src["names"]):
                env[n] = pts[:, j : j + 1]
            out = src["expr"].frequency_response(w, env)
            return np.broadcast_to(out, (pts.shape[0], w.size)).copy()
        if self.kind == "models":
            idx = np.arange(self.size)[sel]
            rows = []
            for i in idx:
                e = src["exprs"][i]
                rows.append(
                    e.frequency_response(w)
                    if e is not None
                    else _ss_or_tf_response(src["rationals"][i], w)
                )
            return np.array(rows).reshape(len(idx), w.size)
        if self.kind == "frd":
            return self._frd_interp(w)[sel]
        p0 = _model_response(src["p0"], w)
        wt = _model_response(src["w"], w)
        delta = np.concatenate([[0.0], np.exp(1j * src["theta"])])[sel]
        if src["mode"] == "multiplicative":
            return p0[None, :] * (1 + wt[None, :] * np.atleast_1d(delta)[:, None])
        return p0[None, :] + wt[None, :] * np.atleast_1d(delta)[:, None]

    def nominal_response(self, omega) -> np.ndarray:
        """Response of the nominal member, shape ``(n_freq,)``."""
        idx = np.array([self.nominal_index])
        return self.response(omega, idx)[0]

    def member_rationals(self, idx: Sequence[int]) -> list[RationalModel]:
        """Coefficient-only rational models of the members ``idx`` — of a parametric set
        without converting the whole sample (the design set adds a few checker members)."""
        if self.kind == "parametric" and "sampling" not in self._source:
            src = self._source
            points = src["points"][np.asarray(idx, dtype=int)]
            return [
                RationalModel(num, den, delay, dt=src.get("discrete_dt"))
                for num, den, delay in _member_coefficients(src, points)
            ]
        models = self.rational_models()
        return [models[i] for i in idx]

    def rational_models(self) -> list[RationalModel]:
        """A rational model per member (parametric and model-list sets only)."""
        if "rational" not in self._memo:
            self._memo["rational"] = tuple(self._rational_models())
        return list(self._memo["rational"])

    def _rational_models(self) -> list[RationalModel]:
        src = self._source
        if "sampling" in src:
            # the computational delay is a delay of whole samples in front of the plant: the
            # ZOH-sampled member times z^-k, which the checker's discrete closed loop builds
            extra = src["sampling"].compute_delay * src["sampling"].dt
            base = PlantSet(
                kind=self.kind,
                labels=self.labels,
                nominal_index=self.nominal_index,
                source={k: v for k, v in src.items() if k != "sampling"},
            )
            return [
                RationalModel(m.num, m.den, m.delay + extra, m.ss, m.dt)
                for m in base.rational_models()
            ]
        if self.kind == "models":
            return list(src["rationals"])
        if self.kind == "parametric":
            points = src["points"]
            return [
                _expression_model(
                    src["expr"], _point_env(src, row), src.get("discrete_dt"), coefficients
                )
                for row, coefficients in zip(points, _member_coefficients(src, points), strict=True)
            ]
        raise InputError(f"a {self.kind} plant set has no rational members")

    def parameter_values(self) -> tuple[tuple[str, ...], np.ndarray] | None:
        """Names and values (one row per member) of interval parameters, parametric sets."""
        if self.kind != "parametric":
            return None
        return tuple(self._source["names"]), self._source["points"].copy()

    def disk(self):
        """(nominal, weight, kind) of a disk set, else None."""
        if self.kind != "disk":
            return None
        src = self._source
        return src["p0"], src["w"], src["mode"]

    def transfer_functions(self) -> list:
        """python-control transfer functions of the rational members (delays dropped)."""
        return [m.transfer_function() for m in self.rational_models()]

    def nominal_model(self) -> RationalModel | None:
        """Rational model of the nominal member, where one exists."""
        if "sampling" in self._source:
            return self.rational_models()[self.nominal_index]
        if self.has_rational_members:
            if self.kind == "parametric":
                src = self._source
                env = dict(src["fixed"])
                env.update(src["nominal"])
                return RationalModel(*src["expr"].rational(env))
            return self._source["rationals"][self.nominal_index]
        if self.kind == "disk":
            p0 = self._source["p0"]
            return p0 if isinstance(p0, RationalModel) else None
        return None

    def resample(
        self, *, random: int, seed: int, samples: int | None = None, disk_points: int = 72
    ) -> PlantSet:
        """A denser sample of the same family, for the independent checker.

        Parametric sets get every vertex, a grid of ``samples`` points per parameter (default
        5), and ``random`` uniform members drawn with ``seed`` — points the optimiser has
        not seen; so do families given as a function (:meth:`from_family`).  Model lists and
        measured data are returned whole; disks get ``disk_points`` boundary points.
        """
        key = ("resample", int(random), int(seed), samples, int(disk_points))
        if key not in self._memo:
            out = self._resample(random=random, seed=seed, samples=samples, disk_points=disk_points)
            if self.sampling is not None and out.sampling != self.sampling:
                # a plant given in z is born sampled without the computational delay
                out = out.sampled(self.sampling)
            self._memo[key] = out
        return self._memo[key]

    def _resample(
        self, *, random: int, seed: int, samples: int | None, disk_points: int
    ) -> PlantSet:
        src = self._source
        if "resampler" in src:
            # a derived set (the w-plane set of a sampled-data problem) re-draws its source
            return src["resampler"](
                random=random, seed=seed, samples=samples, disk_points=disk_points
            )
        if self.kind == "parametric":
            n_free = sum(1 for lo, hi in src["intervals"].values() if lo < hi)
            per = samples or max(5, src.get("samples", 5))
            while per > 2 and per**n_free > MAX_MEMBERS // 10:
                per -= 1
            if 2**n_free > MAX_MEMBERS // 10:
                raise InputError(
                    f"{n_free} interval parameters have too many vertices to check exhaustively"
                )
            out = PlantSet.from_expression(
                src["expr"],
                {**src["fixed"], **src["intervals"]},
                src["nominal"],
                samples=per,
                random=random,
                seed=seed,
                dt=src.get("discrete_dt"),
            )
            out = out._members(_first_occurrences(out._source["points"]))
            if self.member_disk is not None:
                out = PlantSet(
                    kind=out.kind,
                    labels=out.labels,
                    nominal_index=out.nominal_index,
                    source={**out._source, "member_disk": self.member_disk},
                )
            return out
        if self.kind == "disk":
            theta = 2 * np.pi * (np.arange(disk_points) + 0.5) / disk_points
            labels = ["nominal"] + [f"disk θ={np.degrees(t):.1f}°" for t in theta]
            return PlantSet(
                kind="disk", labels=labels, nominal_index=0, source={**src, "theta": theta}
            )
        if "family" in src:
            # a callable family is re-drawn like a parametric set: the checker sees points
            # the optimiser has not seen
            family, fixed, intervals, nom, n = src["family"]
            n_free = sum(1 for lo, hi in intervals.values() if lo < hi)
            per = samples or max(5, n)
            while per > 2 and per**n_free > MAX_MEMBERS // 100:
                per -= 1  # every member is a call of user code: keep the grid moderate
            out = PlantSet.from_family(
                family, {**fixed, **intervals}, nom, samples=per, random=random, seed=seed
            )
            # the family's points, drawn again (from_family keeps only their models)
            return out._members(
                _first_occurrences(_box_points(intervals, nom, per, random, seed)[1])
            )
        return self

    def _members(self, keep: np.ndarray) -> PlantSet:
        """The members ``keep`` (increasing, the nominal among them) of a parametric set or of
        a family given as a function: the checker's sample without repeated members."""
        if keep.size == self.size:
            return self
        src = dict(self._source)
        if "points" in src:
            src["points"] = src["points"][keep]
        for k in ("rationals", "exprs"):
            if k in src:
                src[k] = [src[k][i] for i in keep]
        nominal = int(np.flatnonzero(keep == self.nominal_index)[0])
        return PlantSet(
            kind=self.kind, labels=[self.labels[i] for i in keep], nominal_index=nominal, source=src
        )

    # -- sampled-data (docs/howto/sampled-data.md) -----------------------------------------

    @property
    def sampling(self):
        """The :class:`~qftsynth.sampling.Sampling` of a ZOH-sampled set (:meth:`sampled`) or of
        a plant given in z (its ``dt``, no computational delay until :meth:`sampled`), or
        None."""
        return self._source.get("sampling")

    @property
    def discrete_dt(self) -> float | None:
        """The sample time of a plant given directly in z (``dt``), else None."""
        return self._source.get("discrete_dt")

    def sampled(self, sampling) -> PlantSet:
        """The same members seen by a digital controller through a ZOH and a sampler.

        Responses become those of the ZOH discretisation at ``z = e^{jωTs}``, times ``z^-k``
        for delays of whole samples (the member's own and the computational delay of
        ``sampling``); rational models keep the continuous member with the computational
        delay added, which the checker discretises for the discrete closed-loop poles.
        Parametric families and model lists without member disks only.  A plant given in z is
        sampled already: this adds the computational delay of ``sampling``, whose ``dt`` must
        be the plant's.
        """
        from .sampling import delay_samples

        if self.kind not in ("parametric", "models") or self.member_disk is not None:
            raise InputError(
                "sampled-data problems ([controller] dt) need rational plant "
                "members (expr or models, without disk uncertainty)",
                key="frd" if self.kind == "frd" else "uncertainty",
            )
        if "family" in self._source:
            raise InputError("sampled-data problems need an expr or a models plant")
        ddt = self.discrete_dt
        if ddt is not None and abs(sampling.dt - ddt) > 1e-9 * ddt:
            raise InputError(
                f"the plant is given in z with dt = {ddt:g} s; the controller's "
                f"sample time must be the same, got {sampling.dt:g} s",
                key="dt",
            )
        models = self.rational_models() if self.kind == "models" else [self.nominal_model()]
        for i, m in enumerate(models):  # every delay must be whole samples, checked now
            if m is not None and m.delay:
                try:
                    delay_samples(m.delay, sampling.dt)
                except InputError as err:
                    raise err.located(
                        key_prefix="expr" if self.kind == "parametric" else f"models[{i}]"
                    ) from None
        return PlantSet(
            kind=self.kind,
            labels=self.labels,
            nominal_index=self.nominal_index,
            source={**self._source, "sampling": sampling},
        )

    def zoh_models(self) -> list[tuple]:
        """The ZOH discretisation of every member of a sampled set, ``(form, data, k)``.

        A plant given in z (:attr:`discrete_dt`) bypasses the ZOH: its members are their own
        ``("tf", (num(z), den(z)), k)``.

        ``form`` is ``"tf"`` with ``data = (num_d, den_d)`` in powers of z (low-order members,
        computed for the whole set in one stacked matrix exponential,
        :func:`~qftsynth.sampling.zoh_batch`) or ``"ss"`` with a discrete
        :class:`control.StateSpace` (members that carry a state space); ``k`` is the delay in
        samples (the member's own plus the computational delay).
        """
        if "zoh" not in self._memo and self.discrete_dt is not None:
            from .sampling import delay_samples

            # a plant given in z is already the pulse transfer function: no ZOH; the delay
            # (the computational one) is whole samples
            dt = self._source["sampling"].dt
            self._memo["zoh"] = [
                ("tf", (m.num, m.den), delay_samples(m.delay, dt) if m.delay else 0)
                for m in self.rational_models()
            ]
        if "zoh" not in self._memo:
            from .sampling import delay_samples, zoh_batch

            dt = self._source["sampling"].dt
            models = self.rational_models()
            forms: list = [None] * len(models)
            groups: dict[int, list[int]] = {}
            for i, m in enumerate(models):
                k = delay_samples(m.delay, dt) if m.delay else 0
                if m.ss is not None:
                    import control

                    forms[i] = ("ss", control.sample_system(m.ss, dt, method="zoh"), k)
                else:
                    groups.setdefault(int(np.trim_zeros(m.den, "f").size), []).append(i)
                    forms[i] = ("tf", None, k)
            for idx in groups.values():
                dens = [np.trim_zeros(models[i].den, "f") for i in idx]
                nums = [
                    np.trim_zeros(models[i].num, "f") if np.any(models[i].num) else np.zeros(1)
                    for i in idx
                ]
                for i, nd in zip(idx, zoh_batch(nums, dens, dt), strict=True):
                    forms[i] = ("tf", nd, forms[i][2])
            self._memo["zoh"] = forms
        return list(self._memo["zoh"])

    def _sampled_response(self, w: np.ndarray, sel) -> np.ndarray:
        """``P_d(e^{jωTs})·e^{-jωkTs}`` of the selected members."""
        dt = self._source["sampling"].dt
        forms = self.zoh_models()
        idx = np.arange(self.size)[sel]
        z = np.exp(1j * w * dt)
        out = np.empty((idx.size, w.size), dtype=complex)
        for row, i in enumerate(idx):
            form, sysd, k = forms[i]
            if form == "ss":
                import warnings

                import control

                with warnings.catch_warnings():
                    # the grid's end is π/Ts up to round-off; above it the response is still
                    # that of z = e^{jωTs}, which is what is wanted
                    warnings.filterwarnings("ignore", "__call__: evaluation above Nyquist")
                    r = np.asarray(control.frequency_response(sysd, w).complex).reshape(-1)
            else:
                r = np.polyval(sysd[0], z) / np.polyval(sysd[1], z)
            out[row] = r * z ** (-k) if k else r
        return out

    def w_plane(self) -> PlantSet:
        """The w-plane equivalents ``P_w(w) = P_d((1 + wTs/2)/(1 − wTs/2))`` of a sampled set.

        Continuous-time members (rational in w) for the synthesis engine, with the same
        members, labels and nominal, as a model list; its :meth:`resample` is the w-plane set
        of this set's resample, so the engine's own checks see the same dense members the
        final check on the sampled loop does.
        """
        from .sampling import discrete_to_w, w_from_discrete

        smp = self._source.get("sampling")
        if smp is None:
            raise ValueError("w_plane needs a sampled set (PlantSet.sampled)")
        if "w_plane" in self._memo:
            return self._memo["w_plane"]
        rationals = []
        for form, sysd, k in self.zoh_models():
            if form == "tf":
                rationals.append(RationalModel(*w_from_discrete(sysd[0], sysd[1], k, smp.dt)))
                continue
            import control

            if k:
                sysd = control.ss(sysd * control.tf([1.0], [1.0] + [0.0] * k, smp.dt))
            Pw = discrete_to_w(sysd)
            rationals.append(_lti_to_rational(Pw)[0])
        parent = self

        def resampler(**kw) -> PlantSet:
            return parent.resample(**kw).w_plane()

        out = PlantSet(
            kind="models",
            labels=self.labels,
            nominal_index=self.nominal_index,
            source={
                "rationals": rationals,
                "exprs": [None] * len(rationals),
                "resampler": resampler,
            },
        )
        self._memo["w_plane"] = out
        return out

    def _frd_interp(self, w: np.ndarray) -> np.ndarray:
        src = self._source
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


# ------------------------------------------------------------------------------------------


SS_DEGREE = 5
"""Models of this order or more also carry a factor-by-factor state-space realisation."""


def _named_frd_columns(
    header: list[str], omega: str | None, ignore: list[str]
) -> tuple[int, list[tuple[int, int]], list[str]]:
    """Frequency column, member ``(re, im)`` column pairs and member names of a
    named-column FRD header (see :meth:`PlantSet.from_csv`)."""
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


def _point_env(src: Mapping, row: np.ndarray) -> dict[str, float]:
    """Parameter values of one member of a parametric source: its fixed values and a row of
    its sampled points."""
    env = dict(src["fixed"])
    env.update(zip(src["names"], row.tolist(), strict=True))
    return env


def _member_coefficients(
    src: Mapping, points: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(num, den, delay) of the members at ``points`` (rows over ``src["names"]``), computed
    together (:meth:`Expression.rational_many`: thousands of checker members in one pass)."""
    params: dict[str, object] = dict(src["fixed"])
    params.update({n: points[:, j] for j, n in enumerate(src["names"])})
    return src["expr"].rational_many(params, points.shape[0])


def _expression_model(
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


def _born_sampled(dt: float) -> dict:
    """Source entries of a plant given in z: its sample time and its :attr:`sampling`."""
    from .sampling import Sampling

    return {"discrete_dt": float(dt), "sampling": Sampling(float(dt))}


def _box_points(
    intervals: Mapping[str, Interval],
    nom: Mapping[str, float],
    samples: int,
    random: int,
    seed: int,
) -> tuple[list[str], np.ndarray]:
    """Sample points of a parameter box: the nominal first, then the grid of ``samples`` points
    per interval (every vertex among them), then ``random`` seeded points."""
    names = list(intervals)
    n_grid = int(np.prod([samples if lo < hi else 1 for lo, hi in intervals.values()]))
    if n_grid > MAX_MEMBERS:
        raise InputError(
            f"samples={samples} over {len(names)} interval parameters gives "
            f"{n_grid} members (limit {MAX_MEMBERS}); lower samples",
            key="samples",
        )
    grids = [
        np.linspace(lo, hi, samples) if lo < hi else np.array([lo]) for lo, hi in intervals.values()
    ]
    pts = (
        np.array(list(itertools.product(*grids)), dtype=float).reshape(-1, len(names))
        if names
        else np.zeros((1, 0))
    )
    if random and names:
        rng = np.random.default_rng(seed)
        lo = np.array([intervals[n][0] for n in names])
        hi = np.array([intervals[n][1] for n in names])
        u = rng.random((int(random), len(names)))
        # every other member has some coordinates on the box's faces: edges and faces of
        # the template, where its boundary lies, get samples too
        # (docs/architecture.md#known-pitfalls)
        snap = (rng.random(u.shape) < 0.5) & (np.arange(int(random)) % 2 == 1)[:, None]
        u = np.where(snap, np.round(rng.random(u.shape)), u)
        pts = np.vstack([pts, lo + (hi - lo) * u])
    nom_row = np.array([[nom[n] for n in names]], dtype=float).reshape(1, len(names))
    pts = np.vstack([nom_row, pts])
    return names, pts


def _first_occurrences(pts: np.ndarray) -> np.ndarray:
    """Indices, increasing, of the rows of a sample's parameter points that repeat no earlier
    row.  The nominal is prepended to a grid that holds it when it is a vertex (the default,
    the lower corner), a fixed plant's "grid" is the nominal itself, and a random point
    snapped to every face is a vertex: a count of the members checked must not count those
    twice."""
    if pts.shape[1] == 0:
        return np.arange(min(1, pts.shape[0]))
    _, first = np.unique(pts, axis=0, return_index=True)
    return np.sort(first)


def _split_params(e: Expression, params: Mapping[str, object]) -> tuple[dict, dict]:
    unknown = set(params) - set(e.parameters)
    if unknown:
        first = sorted(unknown)[0]
        has = (
            f"its parameters: {', '.join(e.parameters)}" if e.parameters else "it has no parameters"
        )
        raise InputError(
            f"parameter {first!r} does not appear in the expression ({has})"
            f"{unused_name_hint(first, e.parameters, params)}",
            key=f"params.{first}",
        )
    return _split_named(e.parameters, params)


def _split_named(parameters: Sequence[str], params: Mapping[str, object]) -> tuple[dict, dict]:
    """Fixed values and intervals of the named parameters, validated."""
    fixed: dict[str, float] = {}
    intervals: dict[str, Interval] = {}
    for name in parameters:
        if name not in params:
            raise InputError(
                f"parameter {name!r} of the expression has no value or interval",
                key=f"params.{name}",
            )
        v = params[name]
        key = f"params.{name}"
        if isinstance(v, bool):
            raise InputError("must be a number or [lo, hi]", key=key)
        if isinstance(v, (int, float, np.floating, np.integer)):
            fv = finite_number(float(v) if isinstance(v, (np.floating, np.integer)) else v)
            if fv is None:
                raise InputError(f"value {fv} is not finite", key=key)
            fixed[name] = fv
            continue
        if (
            not isinstance(v, (list, tuple))
            or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        ):
            raise InputError("must be a number or an interval [lo, hi] of two numbers", key=key)
        lo, hi = finite_number(v[0]), finite_number(v[1])
        if lo is None or hi is None:
            raise InputError(f"interval [{v[0]}, {v[1]}] is not finite", key=key)
        if lo > hi:
            raise InputError(f"interval [{lo:g}, {hi:g}] has lo > hi", key=key)
        intervals[name] = (lo, hi)
    return fixed, intervals


#: up to this many interval parameters every vertex of the box is tested by
#: :func:`_check_box_defined` (2**8 = 256 expressions), beyond it each end alone
VERTEX_TEST_PARAMETERS = 8


#: points of the s-plane (off the imaginary axis, no round values) where
#: :func:`_check_box_defined` evaluates the expression
_DEFINED_TEST_POINTS = np.array([0.3177 + 0.7411j, -0.0519 + 2.913j, 1.709 + 0.0533j])


def _check_box_defined(
    e: Expression,
    fixed: Mapping[str, float],
    intervals: Mapping[str, Interval],
    nom: Mapping[str, float],
) -> None:
    """Refuse a family that is undefined at its nominal, at an interval's end or middle (the
    others at their nominal) or at a vertex of the box: ``s/c`` with ``c = [0, 60]`` has no
    member at ``c = 0``, and the design grid, which contains every vertex, would carry it into
    the rows.

    Raises
    ------
    InputError
        Keyed ``params.NAME`` of the first interval parameter that, moved elsewhere in its
        interval, makes the point defined (``params`` when no single one does).
    """
    base = {**fixed, **nom}
    points = [base]
    for name, (lo, hi) in intervals.items():
        points += [{**base, name: v} for v in (lo, hi, 0.5 * (lo + hi)) if lo < hi]
    free = [n for n, (lo, hi) in intervals.items() if lo < hi]
    if 1 < len(free) <= VERTEX_TEST_PARAMETERS:
        points += [
            {**base, **dict(zip(free, corner, strict=True))}
            for corner in itertools.product(*[intervals[n] for n in free])
        ]
    for env in points:
        if _defined(e, env):
            continue
        cause = next(
            (
                n
                for n in free
                if any(
                    _defined(e, {**env, n: v})
                    for v in (*intervals[n], 0.5 * sum(intervals[n]), nom[n])
                    if v != env[n]
                )
            ),
            None,
        )
        at = ", ".join(f"{n} = {env[n]:g}" for n in intervals) or ", ".join(
            f"{n} = {v:g}" for n, v in fixed.items()
        )
        where = f" at {at}" if at else ""
        hint = "; keep the intervals away from that value" if intervals else ""
        raise InputError(
            f"the plant is undefined{where} (a division by zero or a vanishing denominator){hint}",
            key=f"params.{cause}" if cause else "params" if base else "expr",
        )


def _defined(e: Expression, env: Mapping[str, float]) -> bool:
    """Whether the expression has finite coefficients, a nonzero denominator and a value at
    ``env``.  The coefficients can cancel a division by zero (``1/(s/c + 1)`` at c = 0 gives
    0/s); the expression's own value cannot: nan at every point.  A pole that happens to sit
    on one test point leaves the others finite."""
    try:
        with np.errstate(all="ignore"):
            num, den, _ = e.rational(env)
            values = e.evaluate(_DEFINED_TEST_POINTS, env)
    except InputError:
        return False
    return bool(
        np.all(np.isfinite(num))
        and np.all(np.isfinite(den))
        and np.any(den != 0)
        and np.any(np.isfinite(values))
    )


def _nominal(fixed: dict, intervals: dict, nominal: Mapping[str, float] | None) -> dict:
    nom = {n: lo for n, (lo, _) in intervals.items()}
    if nominal:
        for n, v in nominal.items():
            if n in fixed:
                if float(v) != fixed[n]:
                    raise InputError(
                        f"nominal {n} = {v} differs from its fixed value", key=f"nominal.{n}"
                    )
                continue
            if n not in intervals:
                raise InputError(f"{n!r} is not an interval parameter", key=f"nominal.{n}")
            if finite_number(v) is None:
                raise InputError("must be a finite number", key=f"nominal.{n}")
            lo, hi = intervals[n]
            if not lo <= v <= hi:
                raise InputError(
                    f"nominal {v:g} outside the interval [{lo:g}, {hi:g}]", key=f"nominal.{n}"
                )
            nom[n] = float(v)
    return nom


def _as_member(m) -> RationalModel:
    """One member of a model list: an expression without parameters or an LTI object."""
    if isinstance(m, (str, Expression)):
        e = m if isinstance(m, Expression) else parse_expression(m)
        if e.parameters:
            raise InputError(f"model has free parameters {', '.join(e.parameters)}")
        return _expression_model(e, {})
    return _lti_to_rational(m)[0]


def _as_model(m, key: str):
    if isinstance(m, (str, Expression)):
        e = m if isinstance(m, Expression) else parse_expression(m)
        if e.parameters:
            raise InputError(f"has free parameters {', '.join(e.parameters)}", key=key)
        return RationalModel(*e.rational())
    if isinstance(m, RationalModel):
        return m
    return _lti_to_rational(m)[0]


def _model_response(m: RationalModel, w: np.ndarray) -> np.ndarray:
    return _ss_or_tf_response(m, w)


def _ss_or_tf_response(m: RationalModel, w: np.ndarray) -> np.ndarray:
    if m.ss is not None:
        import control

        resp = control.frequency_response(m.ss, w)
        out = np.asarray(resp.complex).reshape(-1)
        return out * np.exp(-1j * w * m.delay) if m.delay else out
    return m.frequency_response(w)

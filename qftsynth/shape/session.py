"""The workbench's state and computations, independent of HTTP.

A :class:`Workbench` holds one problem, its Nichols bounds (computed once, by
:func:`qftsynth.viz.report.design_bounds`), and answers the page's requests: the nominal loop
of a controller (:func:`qftsynth.viz.report.nominal_loop`), the prefilter view
(:func:`qftsynth.check.loop_response` over the design sample), the magnitude view of the specs
without a Nichols bound (the same closed-loop maps the checker bounds,
:meth:`qftsynth.check.LoopResponse.quantity`), the dense check
(:func:`qftsynth.check.check_design`, with its progress), the comparison of the page's design
with a synthesised or opened one (:func:`qftsynth.compare.run_compare`, the ``compare``
table), a synthesis warm-started from the current design
(:func:`qftsynth.synth.driver.run_synthesis`) and saving the design
(:func:`qftsynth.design.save_design`).  Every request payload is validated here: bad input is
an :class:`~qftsynth.errors.InputError` and changes nothing.

Sampled-data problems (``[controller] dt``) are shaped as the synthesis designs them: the
controller (and prefilter) on the page is the w-plane ``C_w``, the design is its Tustin map
``C(z) = C_w((2/Ts)(z − 1)/(z + 1))`` (:func:`qftsynth.synth.sampled.to_discrete`), and the
chart is the sampled loop ``P0_d(e^{jωTs})·C(e^{jωTs})`` against the bounds of the ZOH-sampled
templates.  ESO problems are shaped on the outer loop ``L0 = P0·C_total``, with b0, ω0 and the
feed-forward F_o edited beside C_o; the ESO maps have no bound on that loop and are shown in
the magnitude view.
"""

from __future__ import annotations

import math
import re
import threading
import time
import traceback
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, overload

import numpy as np

from .._validate import finite_number
from ..bounds import NicholsBound, merge_forbidden
from ..design import Design, EsoDesign, RationalFunction, design_from_dict, save_design
from ..errors import InputError, QftsynthError
from ..problem import Problem
from ..structures import Structure, gain_parameter
from .elements import (
    ELEMENT_FIELDS,
    RHP_TYPES,
    check_elements,
    elements_from_rational,
    elements_rational,
)

__all__ = ["Workbench", "Job", "SynthJob", "Progress"]

_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,100}\.json$")


def _r(x: np.ndarray, digits: int = 3) -> list:
    """Rounded floats for JSON (NaN/inf become None): the page draws at screen resolution."""
    a = np.round(np.asarray(x, dtype=float), digits)
    return [None if not math.isfinite(v) else v for v in a.tolist()]


def _structure_json(st: Structure, values: Mapping[str, float]) -> dict:
    """A structure's parameters for the page: name, range, log scale, value."""
    return {
        "expression": st.describe(),
        "gain": gain_parameter(st, st.free_parameters),
        "params": [
            {
                "name": n,
                "lo": st.ranges[n][0],
                "hi": st.ranges[n][1],
                "log": st.is_log_scaled(n),
                "value": float(values[n]),
            }
            for n in st.ranges
        ],
    }  # the order of the file's params table


def _structure_values(st: Structure, values: object, key: str) -> dict[str, float]:
    """Validated parameter values of a structure: every parameter, finite, within its range."""
    if not isinstance(values, Mapping):
        raise InputError("must be an object of parameter values", key=key)
    for n in values:
        if n not in st.ranges:
            raise InputError(
                f"{n!r} is not a parameter of the structure ({', '.join(st.parameter_names)})",
                key=f"{key}.{n}",
            )
    return {
        n: _in_range(values.get(n), lo, hi, f"{key}.{n}", "the structure's range")
        for n, (lo, hi) in st.ranges.items()
    }


def _in_range(raw: object, lo: float, hi: float, key: str, where: str) -> float:
    """``raw`` as a finite number inside ``[lo, hi]``, or the InputError that says why not."""
    v = finite_number(raw)
    if v is None:
        raise InputError("must be a finite number", key=key)
    if not lo <= v <= hi:
        raise InputError(f"{v:g} outside {where} [{lo:g}, {hi:g}]", key=key)
    return float(v)


class _Polled:
    """A piece of work the page polls: when it started and ended, and its error if any."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        self.ended: float | None = None
        self.error: str | None = None

    @property
    def running(self) -> bool:
        return self.ended is None

    def _status(self, digits: int) -> dict[str, Any]:
        end = self.ended if self.ended is not None else time.monotonic()
        out: dict[str, Any] = {
            "state": "running" if self.running else ("error" if self.error else "done"),
            "elapsed": round(end - self.started, digits),
        }
        if self.error:
            out["error"] = self.error
        return out


class Progress(_Polled):
    """Progress of one check or comparison, told by the checker and read by the page's poll.

    The work itself runs in the request's thread (``POST /api/check`` answers with the
    certificate, as before); ``GET /api/check`` reads this object meanwhile.
    """

    def __init__(self) -> None:
        super().__init__()
        self.fraction = 0.0
        self.stage = "starting"

    def report(self, fraction: float, stage: str) -> None:
        """The checker's callback (``check_design(progress=...)``)."""
        # never backwards: a bar that jumps back reads as a restart
        self.fraction = max(self.fraction, min(1.0, float(fraction)))
        self.stage = stage

    def finish(self, error: str | None = None) -> None:
        self.ended = time.monotonic()
        self.error = error
        if error is None:
            self.fraction, self.stage = 1.0, "done"

    def status(self) -> dict:
        return {**self._status(2), "fraction": round(self.fraction, 3), "stage": self.stage}


def _nudged(st: Structure, values: Mapping) -> dict[str, float] | None:
    """Every parameter of ``st`` from ``values``, moved onto a range end it misses by rounding
    only (1e-6 relative: a synthesis at its bound writes ``p = 100.00000000x``); None when a
    value is missing or further out — the design is then not of the structure's ranges."""
    out = {}
    for n, (lo, hi) in st.ranges.items():
        v = finite_number(values.get(n))
        if v is None:
            return None
        for end in (lo, hi):
            if abs(v - end) <= 1e-6 * max(abs(end), 1e-12):
                v = end if not lo <= v <= hi else v
        if not lo <= v <= hi:
            return None
        out[n] = float(v)
    return out


class Job(_Polled):
    """One synthesis running in a thread; the page polls :meth:`status`."""

    def __init__(self, target, name: str = "synth") -> None:
        super().__init__()
        self.result: dict | None = None
        self._thread = threading.Thread(
            target=self._run, args=(target,), daemon=True, name=f"qftsynth-shape-{name}"
        )
        self._thread.start()

    def _run(self, target) -> None:
        try:
            self.result = target()
        except QftsynthError as err:
            # infeasible (with a proof), not found, solver failure: the engine's own words
            self.error = f"{type(err).__name__}: {err}"
        except Exception as err:  # noqa: BLE001 - reported on the page, the server stays up
            self.error = f"internal error: {type(err).__name__}: {err}"
            traceback.print_exc()
        finally:
            self.ended = time.monotonic()

    def status(self) -> dict:
        out = self._status(1)
        if self.result is not None:
            out["result"] = self.result
        return out


#: the former name of :class:`Job`
SynthJob = Job


class BusyError(InputError):
    """A check or comparison is already running (HTTP 409): the machine's cores are shared."""


#: the sampled loop is drawn up to this fraction of the Nyquist frequency (at π/Ts, z = −1, the
#: w-plane frequency is infinite; the synthesis' w-plane grid ends there too)
NYQUIST_END = 0.999
#: the field of each element type that is its corner frequency (the marker's ω on the chart)
ELEMENT_FREQ = {
    "real_zero": "w",
    "real_pole": "w",
    "complex_zero": "wn",
    "complex_pole": "wn",
    "lead_lag": "w",
    "notch": "w",
}
#: prefixes of flat structure values in the design files of ESO syntheses (``Co.k``, ``Fo.wn``)
_PREFIX = {"controller": "Co", "prefilter": "F", "feedforward": "Fo"}


def _range_value(lo: float, hi: float) -> float:
    """The middle of a range (geometric for positive ranges), as Structure.representative."""
    return float(math.sqrt(lo * hi)) if lo > 0 else 0.5 * (lo + hi)


def _inverse_tustin(rf: RationalFunction) -> RationalFunction:
    """``G_w(w) = G(z)`` at ``z = (1 + w·Ts/2)/(1 − w·Ts/2)``: the w-plane function whose Tustin
    map is the discrete ``rf`` (the inverse of :func:`qftsynth.sampling.tustin`)."""
    dt = float(rf.dt or 0.0)
    num, den = np.asarray(rf.num, float), np.asarray(rf.den, float)
    n = max(num.size, den.size) - 1
    # p(z)·(1 − w·Ts/2)^n = Σ c_k (1 + w·Ts/2)^(n−k) (1 − w·Ts/2)^k; the common factor cancels
    plus, minus = np.array([dt / 2, 1.0]), np.array([-dt / 2, 1.0])

    def mapped(p: np.ndarray) -> np.ndarray:
        p = np.concatenate([np.zeros(n + 1 - p.size), p])
        out = np.zeros(1)
        for k, c in enumerate(p):
            term = np.array([c])
            for _ in range(n - k):
                term = np.polymul(term, plus)
            for _ in range(k):
                term = np.polymul(term, minus)
            out = np.polyadd(out, term)
        return out

    return RationalFunction.from_arrays(mapped(num), mapped(den))


class Workbench:
    """The problem, its bounds and the page's operations.

    Parameters
    ----------
    problem : Problem
        A single-loop QFT problem: continuous-time or sampled-data (``[controller] dt``),
        with or without an ``[eso]``.
    design : Design, optional
        The design the page opens with (also what Compare compares against until a synthesis
        or another opened file replaces it); default the structure's representative point
        (``initial`` values, else the middle of the ranges), or a unit gain.
    save_to : path, optional
        Where Save writes (default ``design.json`` in the working directory).

    Raises
    ------
    InputError
        A design made for another problem or of another kind (a discrete design on a
        continuous-time problem, an ESO design on a problem without ``[eso]``, another
        sample time).
    """

    def __init__(
        self, problem: Problem, design: Design | None = None, *, save_to: str | Path = "design.json"
    ) -> None:
        if problem.sampling is None and problem.plant.sampling is not None:
            raise InputError(
                "a sampled plant needs the problem's sample time: set [controller] dt",
                key="controller.dt",
            )
        self.problem = problem
        self.save_to = Path(save_to)
        self.dt: float | None = problem.sampling.dt if problem.sampling is not None else None
        self._lock = threading.Lock()
        self._busy = threading.Lock()
        self.job: Job | None = None
        self.check_progress: Progress | None = None
        self.compare_progress: Progress | None = None
        #: the design Compare sets beside the page's: the last synthesis or opened design file
        self.reference: Design | None = None
        self.reference_label = ""
        from ..viz import loop_frequencies

        w = loop_frequencies(problem, 500)
        if self.dt is not None:
            # the sampled loop repeats beyond the Nyquist frequency
            w = w[w < NYQUIST_END * math.pi / self.dt]
        self.omega = w
        if self.dt is not None:
            # imported now, not on the page's first edit: the synthesis package takes a second
            # or two to import, which belongs before the address is printed
            from ..synth import sampled as _  # noqa: F401
        self.marks = np.array(
            [int(np.argmin(np.abs(np.log(self.omega / w)))) for w in problem.design_frequencies]
        )
        self.initial = self.state_of(design) if design is not None else self._default_state()
        if design is not None:
            self._set_reference(design, design.name or "opened design")
        self._bounds_json: dict | None = None
        self._bounds: dict[str, list[NicholsBound]] | None = None
        self._family: tuple[np.ndarray, np.ndarray | None] | None = None
        self._nominal: tuple[np.ndarray, np.ndarray | None] | None = None

    # -- controller state <-> design -----------------------------------------------------

    def _default_state(self) -> dict:
        p = self.problem
        state: dict[str, Any] = {}
        if p.controller is not None:
            state["controller"] = {"mode": "structure", "values": p.controller.representative()}
        else:
            state["controller"] = {"mode": "elements", "elements": [{"type": "gain", "k": 1.0}]}
        if p.prefilter is not None:
            state["prefilter"] = {"mode": "structure", "values": p.prefilter.representative()}
        if p.eso is not None:
            state["eso"] = {
                "b0": _range_value(*p.eso.b0),
                "omega0": _range_value(*p.eso.omega0),
                "feedforward": {"mode": "structure", "values": p.eso.feedforward.representative()},
            }
        return state

    @overload
    def _w_plane(self, rf: RationalFunction, key: str) -> RationalFunction: ...
    @overload
    def _w_plane(self, rf: RationalFunction | None, key: str) -> RationalFunction | None: ...
    def _w_plane(self, rf: RationalFunction | None, key: str) -> RationalFunction | None:
        """The w-plane function on the page of a design's (discrete) function: a continuous
        one is read as the w-plane function already (Tustin maps it, as `compare` does)."""
        if rf is None or not rf.is_discrete:
            return rf
        assert self.dt is not None
        if abs(float(rf.dt or 0.0) - self.dt) > 1e-9 * self.dt:
            raise InputError(
                f"sampled at Ts = {rf.dt:g} s, the problem at Ts = {self.dt:g} s", key=f"{key}.dt"
            )
        return _inverse_tustin(rf)

    def state_of(self, design: Design) -> dict:
        """The page's state of a design: structure values where the design's parameters give
        them (or its function fits the structure exactly), else the element list.

        Raises
        ------
        InputError
            A design of another problem, or of another kind (see the class).
        """
        p = self.problem
        if design.problem and design.problem != p.name:
            raise InputError(
                f"the design was made for problem {design.problem!r}, not {p.name!r}", key="problem"
            )
        if design.eso is not None and p.eso is None:
            raise InputError("the design has an ESO and the problem no [eso]", key="eso")
        if self.dt is None and any(
            f is not None and f.is_discrete
            for f in (
                design.controller,
                design.prefilter,
                design.eso.feedforward if design.eso else None,
            )
        ):
            raise InputError(
                "a discrete design on a continuous-time problem: its loop is the "
                "sampled one; shape it on the problem with [controller] dt",
                key="controller.dt",
            )
        state: dict[str, Any] = {}
        for part, st, rf0 in (
            ("controller", p.controller, design.controller),
            ("prefilter", p.prefilter, design.prefilter),
        ):
            rf = self._w_plane(rf0, part)
            if rf is None:
                continue
            state[part] = self._part_state(
                st, rf, design.parameters, part, exact=rf0 is not None and rf0.is_discrete
            )
        if "prefilter" not in state and p.prefilter is not None:
            state["prefilter"] = {"mode": "structure", "values": p.prefilter.representative()}
        if design.eso is not None and p.eso is not None:
            e = design.eso
            ff = self._w_plane(e.feedforward, "eso.feedforward")
            assert ff is not None
            exact = e.feedforward.is_discrete
            if e.order != p.eso.order:
                raise InputError(
                    f"an ESO of order {e.order}; the problem's is of order {p.eso.order}",
                    key="eso.order",
                )
            state["eso"] = {
                "b0": float(e.b0),
                "omega0": float(e.omega0),
                "feedforward": self._part_state(
                    p.eso.feedforward, ff, design.parameters, "feedforward", exact=exact
                ),
            }
            # the values are checked against the problem's ranges like the page's edits
            self._eso_of(state)
        elif p.eso is not None:
            state["eso"] = self._default_state()["eso"]
        return state

    def _part_state(
        self,
        st: Structure | None,
        rf: RationalFunction,
        params: Mapping,
        part: str,
        exact: bool = False,
    ) -> dict:
        values = self._fit(st, rf, params, part, exact=exact) if st is not None else None
        return (
            {"mode": "structure", "values": values}
            if values is not None
            else {"mode": "elements", "elements": elements_from_rational(rf)}
        )

    @staticmethod
    def _fit(
        st: Structure, rf: RationalFunction, params: Mapping, part: str, *, exact: bool = False
    ) -> dict[str, float] | None:
        """Structure values reproducing ``rf``: from the design's parameters (synthesised
        designs keep them per part, ESO syntheses as ``Co.k``…; hand designs often list the
        controller's flat), else by the structure's own coefficient fit; None when ``rf`` is
        not of the structure.

        The parameters are taken when they give ``rf``'s coefficients to 1e-3 (hand designs
        list rounded values), or to 1e-7 with ``exact`` — the w-plane function of a discrete
        design, whose values may belong to another discretisation (matched pole-zero): the
        page would then save and check another C(z) than the file's.
        """
        rtol = 1e-7 if exact else 1e-3
        candidates = []
        if isinstance(params.get(part), Mapping):
            candidates.append(params[part])
        prefix = _PREFIX.get(part)
        if prefix and any(str(k).startswith(prefix + ".") for k in params):
            candidates.append({n: params.get(f"{prefix}.{n}") for n in st.parameter_names})
        if part == "controller":
            candidates.append(params)
        for c in candidates:
            values = _nudged(st, c)
            if values is None:
                continue
            num, den = st.rational(values)
            got = RationalFunction.from_arrays(num, den)
            # a coefficient that is 0 in the structure (an integrator) comes back from the
            # inverse Tustin map of a discrete design as rounding noise: an absolute tolerance
            # at the coefficients' scale lets it match
            scale = max(float(np.max(np.abs(rf.num + rf.den))), 1e-300)
            if (
                len(got.num) == len(rf.num)
                and len(got.den) == len(rf.den)
                and np.allclose(got.num + got.den, rf.num + rf.den, rtol=rtol, atol=1e-9 * scale)
            ):
                return values
        try:
            num, den = st.coefficients(st.representative())
            if num.size == len(rf.num) and den.size == len(rf.den):
                values, resid = st.fit_coefficients(
                    np.asarray(rf.num), np.asarray(rf.den), st.representative()
                )
                if resid < 1e-6:
                    return _nudged(st, values)
        except (InputError, ValueError, np.linalg.LinAlgError):
            pass
        return None

    def _rational(
        self, v: object, st: Structure | None, key: str
    ) -> tuple[RationalFunction, dict | None]:
        """The rational function of one part of a page state, and its structure values."""
        if not isinstance(v, Mapping):
            raise InputError("must be an object with a mode", key=key)
        mode = v.get("mode")
        if mode == "structure":
            if st is None:
                raise InputError(f"the problem has no {key} structure", key=f"{key}.mode")
            values = _structure_values(st, v.get("values"), f"{key}.values")
            try:
                num, den = st.rational(values)
                return RationalFunction.from_arrays(num, den), values
            except InputError as err:
                raise err.located(key_prefix=key) from None
        if mode == "elements":
            try:
                rf = elements_rational(check_elements(v.get("elements")))
            except InputError as err:
                raise err.located(key_prefix=key) from None
            if rf.relative_degree < 0:
                raise InputError("improper: more zeros than poles", key=f"{key}.elements")
            return rf, None
        raise InputError(f"mode must be 'structure' or 'elements', got {mode!r}", key=f"{key}.mode")

    def _part(self, state: Mapping, part: str) -> tuple[RationalFunction | None, dict | None]:
        v = state.get(part)
        if v is None:
            if part == "controller":
                raise InputError("missing", key="controller")
            return None, None
        return self._rational(v, getattr(self.problem, part), part)

    def _eso_of(self, state: Mapping) -> tuple[EsoDesign | None, dict]:
        """The ESO of a page state (b0, ω0 within the problem's ranges, F_o) and its values."""
        e = self.problem.eso
        v = state.get("eso")
        if v is None:
            return None, {}
        if e is None:
            raise InputError("the problem has no [eso]", key="eso")
        if not isinstance(v, Mapping):
            raise InputError("must be an object with b0, omega0 and feedforward", key="eso")
        for name in v:
            if name not in ("b0", "omega0", "feedforward"):
                raise InputError(
                    "unknown field (expected b0, omega0, feedforward)", key=f"eso.{name}"
                )
        vals: dict[str, Any] = {}
        for name, (lo, hi) in (("b0", e.b0), ("omega0", e.omega0)):
            vals[name] = _in_range(v.get(name), lo, hi, f"eso.{name}", "the problem's range")
        ff, fv = self._rational(v.get("feedforward"), e.feedforward, "eso.feedforward")
        if fv is not None:
            vals["feedforward"] = fv
        return EsoDesign(e.order, vals["b0"], vals["omega0"], ff), vals

    def _continuous_design(self, state: object, name: str = "") -> Design:
        """The design of a page state as edited: continuous, the w-plane functions on a
        sampled-data problem."""
        if not isinstance(state, Mapping):
            raise InputError("the request body must be a JSON object")
        for k in state:
            if k not in ("controller", "prefilter", "eso"):
                raise InputError("unknown part (expected controller, prefilter, eso)", key=k)
        c, cv = self._part(state, "controller")
        f, fv = self._part(state, "prefilter")
        eso, ev = self._eso_of(state)
        params: dict[str, Any] = {}
        if cv is not None:
            params["controller"] = cv
        if fv is not None:
            params["prefilter"] = fv
        if ev:
            params["eso"] = ev
        assert c is not None
        return Design(
            problem=self.problem.name,
            controller=c,
            prefilter=f,
            eso=eso,
            parameters=params,
            name=name or f"{self.problem.name}_shaped",
        )

    def design_of(self, state: object, name: str = "") -> Design:
        """The :class:`Design` of a page state (validated): on a sampled-data problem the
        Tustin map of the page's w-plane functions, as the synthesis returns its designs."""
        design = self._continuous_design(state, name)
        if self.dt is None:
            return design
        from ..synth.sampled import to_discrete

        return to_discrete(design, self.dt)

    def as_elements(self, state: object) -> dict:
        """The state with its controller (and prefilter) as free element lists: the same
        transfer functions, now editable pole by pole beyond the structure."""
        design = self._continuous_design(state)
        out: dict[str, Any] = {
            "controller": {
                "mode": "elements",
                "elements": elements_from_rational(design.controller),
            }
        }
        if design.prefilter is not None:
            out["prefilter"] = {
                "mode": "elements",
                "elements": elements_from_rational(design.prefilter),
            }
        if isinstance(state, Mapping) and "eso" in state:
            out["eso"] = state["eso"]
        return out

    def open_design(self, design: Design) -> dict:
        """The state of a design file opened on the page; it becomes what Compare compares
        the page's design with."""
        state = self.state_of(design)
        self._set_reference(design, design.name or "opened design")
        return state

    def _set_reference(self, design: Design, label: str) -> None:
        # the name heads the design's column of the compare table
        self.reference = replace(design, problem=self.problem.name, name=label)
        self.reference_label = label

    # -- problem and bounds ---------------------------------------------------------------

    def problem_json(self) -> dict:
        """Problem facts for the page: specs (which have a Nichols bound, which a magnitude
        plot), structures, state, the sampling and the ESO."""
        p = self.problem
        bounds = self.bounds()
        gms = [20 * math.log10(float(s.value or 1.0)) for s in p.specs if s.kind == "gain_margin"]
        pms = [float(s.value or 0.0) for s in p.specs if s.kind == "phase_margin"]
        magnitude = {label for label, _ in self.magnitude_specs()}
        specs = []
        for i, s in enumerate(p.all_specs):
            label = self._label(i)
            entry: dict[str, Any] = {
                "name": label,
                "kind": s.kind,
                "nichols": label in bounds,
                "magnitude": label in magnitude,
            }
            if label not in bounds:
                entry["note"] = self._no_bound_reason(s)
            specs.append(entry)
        out: dict[str, Any] = {
            "name": p.name,
            "description": p.description,
            "design_frequencies": list(p.design_frequencies),
            "specs": specs,
            "state": self.initial,
            "tracking": [self._label(i) for i, s in enumerate(p.specs) if s.kind == "tracking"],
            "save_to": str(self.save_to),
            # the cross around the critical point that the margin specs exclude (as drawn by
            # qftsynth.viz.plot.nichols_chart): gain margin in dB, phase margin in degrees
            "margins": {
                "gain_db": max(gms) if gms else None,
                "phase_deg": max(pms) if pms else None,
            },
            "loop": self._loop_text(),
            "sampling": None
            if p.sampling is None
            else {
                "dt": p.sampling.dt,
                "nyquist": p.sampling.nyquist,
                "text": p.sampling.describe(),
            },
            "compare_with": self.reference_label or None,
            # the ranges check_elements enforces: the page refuses a value outside them at the
            # box, before anything is sent (the server refuses it again, whatever is sent)
            "element_fields": {
                k: {f: list(r) for f, r in v.items()} for k, v in ELEMENT_FIELDS.items()
            },
            "rhp_types": list(RHP_TYPES),
            "objective": p.objective,
        }
        for part in ("controller", "prefilter"):
            st = getattr(p, part)
            if st is not None:
                v = self.initial.get(part, {})
                values = v.get("values") if v.get("mode") == "structure" else None
                out[part] = _structure_json(st, values or st.representative())
        if p.eso is not None:
            ev = self.initial.get("eso", {}).get("feedforward", {})
            values = ev.get("values") if ev.get("mode") == "structure" else None
            out["eso"] = {
                "order": p.eso.order,
                "b0": list(p.eso.b0),
                "omega0": list(p.eso.omega0),
                "feedforward": _structure_json(
                    p.eso.feedforward, values or p.eso.feedforward.representative()
                ),
            }
        return out

    def _loop_text(self) -> str:
        """What the chart's loop is, in words (shown on the page)."""
        p = self.problem
        h = "·H" if p.sensor is not None else ""
        if p.eso is not None:
            text = (
                f"L0 = P0·C_total{h}, C_total = H1'·(F_o·C_o + H2) of the order-"
                f"{p.eso.order} ESO: C_o, b0, ω0 and F_o are edited; the ESO maps have no "
                "bound on L0 (magnitude view)"
            )
        else:
            text = f"L0 = P0·C{h}"
        if p.sampling is not None:
            text += (
                f"; sampled loop at Ts = {p.sampling.dt:g} s: C(z) is the Tustin map of "
                "the w-plane C_w edited here (corner frequencies in the w-plane, ν = "
                "(2/Ts)·tan(ωTs/2)), the bounds those of the ZOH-sampled templates, drawn "
                f"up to {NYQUIST_END:g}× Nyquist"
            )
        return text

    def _label(self, i: int) -> str:
        """The checker's label of spec ``i`` of ``problem.all_specs``."""
        s = self.problem.all_specs[i]
        return s.name or f"{s.kind}[{i}]"

    def _no_bound_reason(self, spec) -> str:
        if spec.is_margin:
            return "margin spec: drawn as the excluded cross around the critical point"
        if spec.is_time_domain:
            return "time-domain spec: no Nichols bound; verified by Check"
        if spec.is_eso:
            return (
                "ESO map: no bound on the outer loop L0; its magnitude over the family is "
                "in the magnitude view"
            )
        if spec.kind == "tracking":
            if self.problem.eso is not None:
                return (
                    "tracking of an ESO loop: r→y is not a function of L0; see the prefilter view"
                )
            return "tracking: needs both bounds for a Nichols bound; see the prefilter view"
        if spec.info.map is None:
            return f"{spec.kind}: no single closed-loop map to draw; verified by Check"
        return (
            f"{spec.kind}: no Nichols bound in this form; its magnitude over the family is "
            "in the magnitude view"
        )

    def magnitude_specs(self) -> list[tuple[str, Any]]:
        """The specs drawn in the magnitude view: a closed-loop map with a magnitude bound and
        no Nichols bound (general maps, the ESO maps, the effort of an ESO loop).  Tracking
        has the prefilter view."""
        bounds = self.bounds()
        out = []
        for i, s in enumerate(self.problem.all_specs):
            label = self._label(i)
            if (
                label in bounds
                or s.info.map is None  # a margin, a time response, an RMS, the RP sum
                or s.kind == "tracking"
            ):
                continue
            out.append((label, s))
        return out

    def bounds(self) -> dict[str, list[NicholsBound]]:
        """The problem's Nichols bounds, computed once (they do not depend on C)."""
        with self._lock:
            if self._bounds is None:
                # a unit controller: the bounds of a plain loop depend on the problem only
                # (reference_effort's would depend on F; the design's own prefilter is not
                # known yet, so they are drawn for F = 1); an ESO problem's are those of its
                # outer loop, which design_bounds gives for a design with an ESO (any: the
                # ESO decides which specs have a bound on L0, not where)
                eso = None
                e = self.problem.eso
                if e is not None:
                    eso = EsoDesign(
                        e.order,
                        _range_value(*e.b0),
                        _range_value(*e.omega0),
                        RationalFunction((1.0,), (1.0,)),
                    )
                unit = Design(
                    problem=self.problem.name, controller=RationalFunction((1.0,), (1.0,)), eso=eso
                )
                from ..viz.report import design_bounds

                self._bounds = design_bounds(self.problem, unit)
            return self._bounds

    def bounds_json(self) -> dict:
        """Outlines of every bound and of the combined bound per design frequency, and the
        constant-|T| grid of the chart."""
        if self._bounds_json is not None:
            return self._bounds_json
        from ..viz.plot import bound_outlines

        t0 = time.perf_counter()
        bounds = self.bounds()
        freqs = []
        for w in self.problem.design_frequencies:
            at = [b for bl in bounds.values() for b in bl if math.isclose(b.omega, w, rel_tol=1e-9)]
            specs = [
                {
                    "label": b.label,
                    "lines": [
                        {"phase": _r(ln[:, 0], 2), "mag": _r(ln[:, 1], 2)}
                        for ln in bound_outlines(b)
                    ],
                }
                for b in at
            ]
            combined: list = []
            if at:
                iv = np.concatenate([b.forbidden for b in at], axis=1)
                comb = NicholsBound("combined", w, at[0].phase_deg, merge_forbidden(iv))
                combined = [
                    {"phase": _r(ln[:, 0], 2), "mag": _r(ln[:, 1], 2)}
                    for ln in bound_outlines(comb)
                ]
            freqs.append({"omega": w, "specs": specs, "combined": combined})
        self._bounds_json = {
            "labels": list(bounds),
            "frequencies": freqs,
            "grid": _m_contours(),
            "ms": round(1e3 * (time.perf_counter() - t0), 1),
        }
        return self._bounds_json

    # -- loop, prefilter view, magnitude view, check --------------------------------------

    def loop(self, state: object) -> dict:
        """L0 = P0·C·H on the drawing grid, its design-frequency points (with which bounds
        they violate), C's coefficients and, where the problem has them, the prefilter view
        and the magnitude view."""
        from ..viz.plot import wrap_phase

        t0 = time.perf_counter()
        design = self.design_of(state)
        L0 = self._nominal_loop(design)
        ph = wrap_phase(np.degrees(np.unwrap(np.angle(L0))))
        with np.errstate(divide="ignore"):
            mag = 20 * np.log10(np.abs(L0))
        bounds = self.bounds()
        marks = []
        for k, w in zip(self.marks, self.problem.design_frequencies, strict=True):
            violated = [
                b.label
                for bl in bounds.values()
                for b in bl
                if math.isclose(b.omega, w, rel_tol=1e-9)
                and not bool(b.allows(np.array(ph[k]), np.array(mag[k])))
            ]
            marks.append(
                {
                    "omega": w,
                    "phase": round(float(ph[k]), 3),
                    "mag": round(float(mag[k]), 3),
                    "violated": violated,
                }
            )
        out: dict[str, Any] = {
            "omega": _r(self.omega, 6),
            "phase": _r(ph),
            "mag": _r(mag),
            "marks": marks,
            "controller": design.controller.to_json(),
            "prefilter": (design.prefilter.to_json() if design.prefilter is not None else None),
        }
        cs = state.get("controller") if isinstance(state, Mapping) else None
        if (
            isinstance(cs, Mapping)
            and cs.get("mode") == "structure"
            and design.parameters.get("controller") is not None
        ):
            out["structure_markers"] = self.structure_markers(design.parameters["controller"])
        mspecs = self.magnitude_specs()
        if any(s.kind == "tracking" for s in self.problem.specs) or mspecs:
            lr = self._family_response(design)
            if any(s.kind == "tracking" for s in self.problem.specs):
                out["tracking"] = self._tracking_view(lr)
            if mspecs:
                out["magnitudes"] = self._magnitude_view(lr, mspecs)
        out["ms"] = round(1e3 * (time.perf_counter() - t0), 2)
        return out

    def structure_markers(self, values: Mapping[str, float]) -> list[dict]:
        """The poles and zeros of the structure's controller at ``values``, each with the
        parameter that is its corner frequency where one is.

        A parameter drives a pole or zero when scaling it by 1 % moves that one alone, by a
        power ``exponent`` of the factor (1 for ``z`` in ``s/z + 1``; ½ for a ``wn²``
        written as one parameter); dragging the marker then changes the parameter, within its
        range, and the page stays on the structure.  Found numerically, so any structure
        expression works; the gain parameter is left to the L0 drag.
        """
        st = self.problem.controller
        assert st is not None
        gain = gain_parameter(st, st.free_parameters)

        def corners(vals: Mapping[str, float]) -> list[dict]:
            num, den = st.rational(vals)
            return [
                e
                for e in elements_from_rational(RationalFunction.from_arrays(num, den))
                if e["type"] in ELEMENT_FREQ
            ]

        base = corners(values)
        found: dict[int, list[tuple[str, float]]] = {}
        for n, (lo, hi) in st.ranges.items():
            if n == gain or lo <= 0 or lo == hi:
                continue
            v = float(values[n])
            step = 1.01 if v * 1.01 <= hi else 1 / 1.01
            try:
                moved = corners({**values, n: v * step})
            except (InputError, ValueError, ZeroDivisionError):
                continue
            if [e["type"] for e in moved] != [e["type"] for e in base] and sorted(
                e["type"] for e in moved
            ) != sorted(e["type"] for e in base):
                continue
            ratios = []
            for e in base:
                f = ELEMENT_FREQ[str(e["type"])]
                # np.roots need not keep the order: the nearest of the same type is the same one
                same = [m for m in moved if m["type"] == e["type"]]
                m = min(same, key=lambda m: abs(math.log(abs(float(m[f])) / abs(float(e[f])))))
                ratios.append(math.log(abs(float(m[f])) / abs(float(e[f]))) / math.log(step))
            hit = [i for i, r in enumerate(ratios) if abs(r) > 1e-3]
            if len(hit) == 1 and 0.2 <= abs(ratios[hit[0]]) <= 5:
                found.setdefault(hit[0], []).append((n, ratios[hit[0]]))
        # of several parameters moving one corner (b0 and b2 of b2·s² + b1·s + b0), the one
        # closest to the corner itself: exponent nearest +1
        drivers = {i: min(c, key=lambda nr: abs(nr[1] - 1)) for i, c in found.items()}
        out = []
        for i, e in enumerate(base):
            f = ELEMENT_FREQ[str(e["type"])]
            entry: dict[str, Any] = {"type": e["type"], "w": float(e[f]), "param": None}
            if i in drivers:
                entry["param"], entry["exponent"] = drivers[i][0], round(drivers[i][1], 6)
            out.append(entry)
        return out

    def _nominal_loop(self, design: Design) -> np.ndarray:
        """:func:`qftsynth.viz.report.nominal_loop` on the drawing grid, with the nominal
        plant's response computed once (a sampled plant's costs tens of ms per call)."""
        from ..check import loop_response

        if self._nominal is None:
            self._nominal = (
                self.problem.plant.nominal_response(self.omega),
                self.problem.sensor_response(self.omega),
            )
        P0, H = self._nominal
        L0 = (
            loop_response(
                design, P0[None, :], self.omega, sampled=self.problem.plant.sampling is not None
            ).C_total[0]
            * P0
        )
        return L0 if H is None else L0 * H

    def _family_response(self, design: Design):
        """The closed-loop functions of the design sample on the drawing grid (the plant
        responses, which do not depend on C, are computed once)."""
        from ..check import loop_response

        if self._family is None:
            self._family = (
                self.problem.plant.response(self.omega),
                self.problem.sensor_response(self.omega),
            )
        P, H = self._family
        return loop_response(design, P, self.omega, H, sampled=self.dt is not None)

    def _tracking_view(self, lr) -> dict:
        """|F·T| of the design sample against the tracking bounds, in dB over ω."""
        p = self.problem
        w = self.omega
        with np.errstate(divide="ignore"):
            ft = 20 * np.log10(np.abs(lr.tracking))
        specs = []
        for i, s in enumerate(p.specs):
            if s.kind != "tracking":
                continue
            specs.append(
                {
                    "label": self._label(i),
                    "form": s.form,
                    "upper": _weight_db(s.upper, w, s.in_band(w)),
                    "lower": _weight_db(s.lower, w, s.in_band(w)),
                }
            )
        return {
            "max": _r(np.max(ft, axis=0)),
            "min": _r(np.min(ft, axis=0)),
            "nominal": _r(ft[p.plant.nominal_index]) if ft.shape[0] > 1 else _r(ft[0]),
            "specs": specs,
            "plants": int(ft.shape[0]),
        }

    def _magnitude_view(self, lr, mspecs) -> list[dict]:
        """Per spec without a Nichols bound: the magnitude of its closed-loop map over the
        design sample (largest, smallest, nominal) against its bound, in dB over ω — the
        quantity the checker bounds (:meth:`LoopResponse.quantity`).  A bound that differs
        between members is drawn as the excess ``|q|/W`` against 0 dB instead."""
        w = self.omega
        p = self.problem
        out = []
        for label, spec in mspecs:
            q = lr.quantity(spec)
            entry: dict[str, Any] = {"label": label, "kind": spec.kind, "map": spec.formula()}
            if q is None:
                entry["note"] = "not applicable to this design (no ESO)"
                out.append(entry)
                continue
            band = spec.in_band(w)
            with np.errstate(all="ignore"):
                db = 20 * np.log10(np.abs(np.asarray(q)))
            bound = spec.bound
            if bound is not None and getattr(bound, "per_member", False):
                with np.errstate(all="ignore"):
                    db = db - 20 * np.log10(bound.magnitude_for(w, p.plant.member_keys))
                entry["normalised"] = True
                zero = np.where(band, 0.0, np.nan)
                entry["upper"], entry["lower"] = _r(zero), None
            else:
                entry["normalised"] = False
                entry["upper"] = _weight_db(bound if bound is not None else spec.upper, w, band)
                entry["lower"] = _weight_db(spec.lower, w, band)
            db = np.where(np.isnan(db), np.inf, db)
            entry["max"] = _r(np.max(db, axis=0))
            entry["min"] = _r(np.min(db, axis=0))
            entry["nominal"] = _r(db[p.plant.nominal_index] if db.shape[0] > 1 else db[0])
            entry["plants"] = int(db.shape[0])
            out.append(entry)
        return out

    def _begin(self, kind: str) -> Progress:
        """A new progress record for a check or a comparison; refused while one runs."""
        with self._busy:
            for other in (self.check_progress, self.compare_progress):
                if other is not None and other.running:
                    raise BusyError(
                        "a check or comparison is already running; wait for it", key=kind
                    )
            prog = Progress()
            setattr(self, f"{kind}_progress", prog)
            return prog

    def check(self, state: object) -> dict:
        """The project's dense check of the state's design: the same certificate as
        ``qftsynth check`` on the saved design (same defaults, seed and sample).  Its
        progress is :meth:`check_status` meanwhile."""
        from ..check import check_design

        design = self.design_of(state)
        prog = self._begin("check")
        t0 = time.perf_counter()
        try:
            cert = check_design(self.problem, design, progress=prog.report)
        except BaseException as err:
            prog.finish(f"{type(err).__name__}: {err}")
            raise
        prog.finish()
        return {
            "status": cert.status,
            "verdict": cert.verdict,
            "passed": cert.passed,
            "stable": cert.stable,
            "unstable_plants": cert.unstable_plants,
            "plants_checked": cert.plants_checked,
            "frequencies_checked": cert.frequencies_checked,
            "specs": [
                {
                    "name": r.name,
                    "kind": r.kind,
                    "applicable": r.applicable,
                    "worst_excess_db": (
                        r.worst_excess_db if math.isfinite(r.worst_excess_db) else None
                    ),
                    "at_omega": r.at_omega if math.isfinite(r.at_omega) else None,
                    "at_plant": r.at_plant,
                    "met": r.met,
                    "note": r.note,
                }
                for r in cert.specs
            ],
            "notes": list(cert.notes),
            "seconds": round(time.perf_counter() - t0, 2),
        }

    def check_status(self) -> dict:
        """Progress of the running (or last) check: fraction, stage, elapsed seconds."""
        return {"state": "idle"} if self.check_progress is None else self.check_progress.status()

    # -- compare --------------------------------------------------------------------------

    def compare(self, state: object) -> dict:
        """The page's design beside the synthesised (or opened) one: ``qftsynth compare``'s
        machinery (:func:`qftsynth.compare.run_compare`, same checker run for both, its
        add-ons), its table (:func:`qftsynth.compare.excess_rows`) and its JSON.

        Raises
        ------
        InputError
            Key ``compare``: nothing to compare with yet (no synthesis in this session, no
            design opened); a bad state.
        """
        from ..compare import compare_json, excess_rows, run_compare

        if self.reference is None:
            raise InputError(
                "nothing to compare with: run Synthesise from here, or open a design file, first",
                key="compare",
            )
        hand = replace(self.design_of(state), name="hand (this page)")
        ref, label = self.reference, self.reference_label
        prog = self._begin("compare")
        t0 = time.perf_counter()
        try:
            res = run_compare(self.problem, [hand, ref], progress=prog.report)
        except BaseException as err:
            prog.finish(f"{type(err).__name__}: {err}")
            raise
        prog.finish()
        header, rows = excess_rows(res)
        extras = []
        for x in res.extras:
            h, r = x.table_rows()
            extras.append({"title": x.title, "summary": x.summary(), "header": h, "rows": r})
        return {
            "header": header,
            "rows": rows,
            "extras": extras,
            "names": list(res.names),
            "against": label,
            "json": compare_json(res),
            "objective_rows": self._objective_rows([hand, ref], list(header[1:-1])),
            "seconds": round(time.perf_counter() - t0, 2),
        }

    #: the objectives of qftsynth.synth.objectives, as rows of the Compare view
    _OBJECTIVE_ROWS = {
        "min_hf_gain": ("high-frequency gain of C (dB)", "hf_gain_db", "lower"),
        "max_lf_gain": ("low-frequency gain of C (dB)", "lf_gain_db", "higher"),
        "min_crossover": ("crossover frequency of L0 (rad/s)", "crossover", "lower"),
    }

    def _objective_rows(self, designs: list[Design], names: list[str]) -> list[list[str]]:
        """The objectives of the designs (:func:`qftsynth.synth.objectives.objective_values`,
        the synthesis' own, on C — ``C_o`` of an ESO design, the w-plane ``C_w`` of a
        sampled-data one), as rows ``[name, value per design…, which is better]``: the
        high-frequency gain always, and the problem's objective if it is another."""
        from ..synth.objectives import crossover_frequency, objective_values

        p = self.problem
        vals = []
        for d in designs:
            c = self._w_plane(d.controller, "controller") if self.dt is not None else d.controller
            ov = objective_values(
                c.num,
                c.den,
                p.plant.nominal_response,
                min(p.design_frequencies),
                (p.check.omega_min, p.check.omega_max),
            )
            if self.dt is not None or p.eso is not None or p.sensor is not None:
                # the loop on the chart (sampled, C_total, with H): its own crossover
                ov = replace(ov, crossover=crossover_frequency(self._nominal_loop(d), self.omega))
            vals.append(ov)
        kinds = ["min_hf_gain"] + (
            [p.objective]
            if p.objective in self._OBJECTIVE_ROWS and p.objective != "min_hf_gain"
            else []
        )
        rows = []
        for kind in kinds:
            name, attr, better = self._OBJECTIVE_ROWS[kind]
            xs = [float(getattr(v, attr)) for v in vals]
            cells = [f"{x:.2f}" if math.isfinite(x) else "–" for x in xs]
            fin = [(x, i) for i, x in enumerate(xs) if math.isfinite(x)]
            win = ""
            if len(fin) == len(xs) and len(set(cells)) > 1:
                pick = min(fin) if better == "lower" else max(fin)
                win = names[pick[1]] if pick[1] < len(names) else f"design {pick[1] + 1}"
            elif len(fin) == len(xs):
                win = "tie"
            label = name + (" — the objective" if kind == p.objective else "")
            rows.append([label, *cells, win])
        return rows

    def compare_status(self) -> dict:
        """Progress of the running (or last) comparison, and what it compares with."""
        out = {"state": "idle"} if self.compare_progress is None else self.compare_progress.status()
        out["against"] = self.reference_label or None
        return out

    # -- synthesis ------------------------------------------------------------------------

    def start_synthesis(self, state: object, time_limit: object = None) -> dict:
        """Start :func:`~qftsynth.synth.driver.run_synthesis` in a thread, warm-started from
        the state's controller: its structure values become the structure's ``initial``
        point, which the engine certifies as given and starts its first attempt from.  The
        certified design becomes what Compare compares the page's design with.

        Raises
        ------
        InputError
            No controller structure, a synthesis already running, a bad time limit.
        """
        p = self.problem
        if p.controller is None and p.order_search is None:
            raise InputError("synthesis needs a [controller] structure", key="controller")
        if self.job is not None and self.job.running:
            raise InputError("a synthesis is already running", key="synthesise")
        limit = None
        if time_limit is not None:
            limit = finite_number(time_limit)
            if limit is None or not 1 <= limit <= 3600:
                raise InputError("must be a number of seconds from 1 to 3600", key="time_limit")
        # the structures are the w-plane's on a sampled-data problem: fit the page's C_w
        design = self._continuous_design(state)
        values = (
            self._fit(p.controller, design.controller, design.parameters, "controller")
            if p.controller is not None
            else None
        )
        problem = p
        note = (
            "cold start: the current controller is not of the problem's structure"
            if p.controller is not None
            else "cold start: the problem searches the controller order (structure = auto)"
        )
        if values is not None and p.controller is not None:
            problem = replace(p, controller=replace(p.controller, initial=dict(values)))
            note = "warm start from the current controller's structure values"
        if design.prefilter is not None and p.prefilter is not None:
            fv = self._fit(p.prefilter, design.prefilter, design.parameters, "prefilter")
            if fv is not None:
                problem = replace(problem, prefilter=replace(p.prefilter, initial=dict(fv)))

        def run() -> dict:
            from ..synth.driver import run_synthesis

            result = run_synthesis(problem, time_limit=limit)
            d = replace(result.design, problem=p.name)
            cert = d.certificate or {}
            self._set_reference(d, "synthesised")
            return {
                "state": self.state_of(d),
                "status": d.status,
                "note": note,
                "certificate": {
                    "status": cert.get("status"),
                    "specs": [
                        {k: s.get(k) for k in ("name", "worst_excess_db", "at_omega", "met")}
                        for s in cert.get("specs", [])
                    ],
                },
                "hf_gain_db": 20 * math.log10(d.controller.hf_gain()),
            }

        self.job = Job(run)
        return {"started": True, "note": note}

    def synthesis_status(self) -> dict:
        return {"state": "idle"} if self.job is None else self.job.status()

    # -- save -------------------------------------------------------------------------------

    def save(self, body: object) -> dict:
        """Write the state's design in the project's format.

        The body is ``{"state": ..., "name": "file.json" (optional, in the save folder),
        "overwrite": false}``.  An existing file is kept unless ``overwrite`` is true.

        Raises
        ------
        InputError
            Bad state, a file name with a directory part, an existing file.
        """
        if not isinstance(body, Mapping):
            raise InputError("the request body must be a JSON object")
        target = self.save_to
        name = body.get("name")
        if name not in (None, ""):
            if not isinstance(name, str) or not _NAME.match(name) or name.startswith("."):
                raise InputError(
                    "must be a plain file name ending in .json (no folders)", key="name"
                )
            target = self.save_to.parent / name
        overwrite = body.get("overwrite", False)
        if not isinstance(overwrite, bool):
            raise InputError("must be true or false", key="overwrite")
        design = self.design_of(body.get("state"), name=target.stem)
        # the design must read back as a valid design file before anything is written
        design_from_dict(design.to_json())
        if target.exists() and not overwrite:
            raise InputError(f"{target} exists; tick 'overwrite' to replace it", key="name")
        save_design(design, target)
        return {"path": str(target), "design": design.to_json()}


def _weight_db(bound, w: np.ndarray, band: np.ndarray) -> list | None:
    """A bound's magnitude in dB over ``w``, NaN (None) outside its band and table."""
    if bound is None:
        return None
    keep = band.copy()
    rng = getattr(bound, "table_range", None)
    if rng is not None:
        # a tabulated weight is known on its table's range only
        keep &= (w >= rng[0]) & (w <= rng[1])
    db = np.full(w.size, np.nan)
    if keep.any():
        db[keep] = 20 * np.log10(bound.magnitude(w[keep]))
    return _r(db)


def _m_contours() -> list[dict]:
    """Constant-|T| contours (the Nichols chart's M-circles) as polylines, with their level."""
    import contourpy

    ph = np.linspace(-360, 0, 361)
    mag = np.linspace(-40, 40, 321)
    PH, MG = np.meshgrid(ph, mag)
    L = 10 ** (MG / 20) * np.exp(1j * np.radians(PH))
    with np.errstate(all="ignore"):
        T = 20 * np.log10(np.abs(L / (1 + L)))
    T = np.where(np.isfinite(T), T, 60.0)
    gen = contourpy.contour_generator(x=ph, y=mag, z=T, line_type=contourpy.LineType.Separate)
    out = []
    for level in (-12, -6, -3, -1, 0, 1, 2.28, 3, 6, 12):
        for line in gen.lines(level):
            ln = np.asarray(line, dtype=float)
            if len(ln) > 1:
                out.append({"level": level, "phase": _r(ln[:, 0], 1), "mag": _r(ln[:, 1], 2)})
    return out

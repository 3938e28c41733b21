"""The workbench's state and computations, independent of HTTP.

A :class:`Workbench` holds one problem, its Nichols bounds (computed once, by
:func:`qftsynth.viz.report.design_bounds`), and answers the page's requests: the nominal loop
of a controller (:func:`qftsynth.viz.report.nominal_loop`), the prefilter view
(:func:`qftsynth.check.loop_response` over the design sample), the dense check
(:func:`qftsynth.check.check_design`), a synthesis warm-started from the current design
(:func:`qftsynth.synth.driver.run_synthesis`) and saving the design
(:func:`qftsynth.design.save_design`).  Every request payload is validated here: bad input is
an :class:`~qftsynth.errors.InputError` and changes nothing.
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
from typing import Any

import numpy as np

from .._validate import finite_number
from ..bounds import NicholsBound, merge_forbidden
from ..design import Design, RationalFunction, design_from_dict, save_design
from ..errors import InputError, QftsynthError
from ..problem import Problem
from ..structures import Structure, gain_parameter
from .elements import check_elements, elements_from_rational, elements_rational

__all__ = ["Workbench", "SynthJob"]

_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,100}\.json$")


def _r(x: np.ndarray, digits: int = 3) -> list:
    """Rounded floats for JSON (NaN/inf become None): the page draws at screen resolution."""
    a = np.round(np.asarray(x, dtype=float), digits)
    return [None if not math.isfinite(v) else v for v in a.tolist()]


def _structure_json(st: Structure, values: Mapping[str, float]) -> dict:
    """A structure's parameters for the page: name, range, log scale, value."""
    return {"expression": st.describe(),
            "gain": gain_parameter(st, st.free_parameters),
            "params": [{"name": n, "lo": st.ranges[n][0], "hi": st.ranges[n][1],
                        "log": st.is_log_scaled(n), "value": float(values[n])}
                       for n in st.ranges]}  # the order of the file's params table


def _structure_values(st: Structure, values: object, key: str) -> dict[str, float]:
    """Validated parameter values of a structure: every parameter, finite, within its range."""
    if not isinstance(values, Mapping):
        raise InputError("must be an object of parameter values", key=key)
    for n in values:
        if n not in st.ranges:
            raise InputError(f"{n!r} is not a parameter of the structure "
                             f"({', '.join(st.parameter_names)})", key=f"{key}.{n}")
    out = {}
    for n, (lo, hi) in st.ranges.items():
        v = finite_number(values.get(n))
        if v is None:
            raise InputError("must be a finite number", key=f"{key}.{n}")
        if not lo <= v <= hi:
            raise InputError(f"{v:g} outside the structure's range [{lo:g}, {hi:g}]",
                             key=f"{key}.{n}")
        out[n] = v
    return out


class SynthJob:
    """One synthesis running in a thread; the page polls :meth:`status`."""

    def __init__(self, target) -> None:
        self.started = time.monotonic()
        self.ended: float | None = None
        self.result: dict | None = None
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, args=(target,), daemon=True,
                                        name="qftsynth-shape-synth")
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

    @property
    def running(self) -> bool:
        return self.ended is None

    def status(self) -> dict:
        end = self.ended if self.ended is not None else time.monotonic()
        out: dict[str, Any] = {"state": "running" if self.running else
                               ("error" if self.error else "done"),
                               "elapsed": round(end - self.started, 1)}
        if self.error:
            out["error"] = self.error
        if self.result is not None:
            out["result"] = self.result
        return out


class Workbench:
    """The problem, its bounds and the page's operations.

    Parameters
    ----------
    problem : Problem
        A plain (continuous-time, non-ESO) QFT problem.
    design : Design, optional
        The design the page opens with; default the structure's representative point
        (``initial`` values, else the middle of the ranges), or a unit gain.
    save_to : path, optional
        Where Save writes (default ``design.json`` in the working directory).

    Raises
    ------
    InputError
        A problem kind the workbench cannot shape yet (ESO, sampled-data), or a design made
        for another problem or of another kind.
    """

    def __init__(self, problem: Problem, design: Design | None = None, *,
                 save_to: str | Path = "design.json") -> None:
        if problem.eso is not None:
            raise InputError("the workbench shapes plain loops; ESO problems are not supported "
                             "yet (use `qftsynth check` and its report)", key="eso")
        if problem.sampling is not None or problem.plant.sampling is not None:
            raise InputError("the workbench shapes continuous-time loops; sampled-data "
                             "problems are not supported yet", key="controller.dt")
        self.problem = problem
        self.save_to = Path(save_to)
        self._lock = threading.Lock()
        self.job: SynthJob | None = None
        from ..viz import loop_frequencies

        self.omega = loop_frequencies(problem, 500)
        self.marks = np.array([int(np.argmin(np.abs(np.log(self.omega / w))))
                               for w in problem.design_frequencies])
        self.initial = self.state_of(design) if design is not None else self._default_state()
        self._bounds_json: dict | None = None
        self._bounds: dict[str, list[NicholsBound]] | None = None

    # -- controller state <-> design -----------------------------------------------------

    def _default_state(self) -> dict:
        p = self.problem
        state: dict[str, Any] = {}
        if p.controller is not None:
            state["controller"] = {"mode": "structure",
                                   "values": p.controller.representative()}
        else:
            state["controller"] = {"mode": "elements", "elements": [{"type": "gain", "k": 1.0}]}
        if p.prefilter is not None:
            state["prefilter"] = {"mode": "structure", "values": p.prefilter.representative()}
        return state

    def state_of(self, design: Design) -> dict:
        """The page's state of a design: structure values where the design's parameters give
        them (or its C fits the structure exactly), else the element list of C.

        Raises
        ------
        InputError
            A design of another problem, or one the workbench cannot shape (ESO, discrete).
        """
        p = self.problem
        if design.problem and design.problem != p.name:
            raise InputError(f"the design was made for problem {design.problem!r}, not "
                             f"{p.name!r}", key="problem")
        if design.eso is not None or design.controller.is_discrete:
            raise InputError("ESO and discrete designs cannot be shaped here yet",
                             key="controller")
        state: dict[str, Any] = {}
        for part, st, rf in (("controller", p.controller, design.controller),
                             ("prefilter", p.prefilter, design.prefilter)):
            if rf is None:
                continue
            values = self._fit(st, rf, design.parameters, part) if st is not None else None
            state[part] = ({"mode": "structure", "values": values} if values is not None else
                           {"mode": "elements", "elements": elements_from_rational(rf)})
        if "prefilter" not in state and p.prefilter is not None:
            state["prefilter"] = {"mode": "structure", "values": p.prefilter.representative()}
        return state

    @staticmethod
    def _fit(st: Structure, rf: RationalFunction, params: Mapping, part: str
             ) -> dict[str, float] | None:
        """Structure values reproducing ``rf``: from the design's parameters (synthesised
        designs keep them per part; hand designs often list the controller's flat), else by
        the structure's own coefficient fit; None when ``rf`` is not of the structure."""
        candidates = []
        if isinstance(params.get(part), Mapping):
            candidates.append(params[part])
        if part == "controller":
            candidates.append(params)
        for c in candidates:
            try:
                values = _structure_values(st, {n: c.get(n) for n in st.parameter_names}, part)
            except InputError:
                continue
            num, den = st.rational(values)
            got = RationalFunction.from_arrays(num, den)
            if len(got.num) == len(rf.num) and len(got.den) == len(rf.den) and np.allclose(
                    got.num + got.den, rf.num + rf.den, rtol=1e-3, atol=0):
                return values
        try:
            num, den = st.coefficients(st.representative())
            if num.size == len(rf.num) and den.size == len(rf.den):
                values, resid = st.fit_coefficients(np.asarray(rf.num), np.asarray(rf.den),
                                                    st.representative())
                if resid < 1e-6:
                    return values
        except (InputError, ValueError, np.linalg.LinAlgError):
            pass
        return None

    def _part(self, state: Mapping, part: str) -> tuple[RationalFunction | None, dict | None]:
        """The rational function of one part of a page state, and its structure values."""
        v = state.get(part)
        if v is None:
            if part == "controller":
                raise InputError("missing", key="controller")
            return None, None
        if not isinstance(v, Mapping):
            raise InputError("must be an object with a mode", key=part)
        mode = v.get("mode")
        if mode == "structure":
            st = getattr(self.problem, part)
            if st is None:
                raise InputError(f"the problem has no {part} structure", key=f"{part}.mode")
            values = _structure_values(st, v.get("values"), f"{part}.values")
            try:
                num, den = st.rational(values)
                return RationalFunction.from_arrays(num, den), values
            except InputError as err:
                raise err.located(key_prefix=part) from None
        if mode == "elements":
            try:
                rf = elements_rational(check_elements(v.get("elements")))
            except InputError as err:
                raise err.located(key_prefix=part) from None
            if rf.relative_degree < 0:
                raise InputError("improper: more zeros than poles", key=f"{part}.elements")
            return rf, None
        raise InputError(f"mode must be 'structure' or 'elements', got {mode!r}",
                         key=f"{part}.mode")

    def design_of(self, state: object, name: str = "") -> Design:
        """The :class:`Design` of a page state (validated)."""
        if not isinstance(state, Mapping):
            raise InputError("the request body must be a JSON object")
        c, cv = self._part(state, "controller")
        f, fv = self._part(state, "prefilter")
        params: dict[str, Any] = {}
        if cv is not None:
            params["controller"] = cv
        if fv is not None:
            params["prefilter"] = fv
        assert c is not None
        return Design(problem=self.problem.name, controller=c, prefilter=f, parameters=params,
                      name=name or f"{self.problem.name}_shaped")

    def as_elements(self, state: object) -> dict:
        """The state with its controller (and prefilter) as free element lists: the same
        transfer functions, now editable pole by pole beyond the structure."""
        design = self.design_of(state)
        out: dict[str, Any] = {"controller": {"mode": "elements", "elements":
                                              elements_from_rational(design.controller)}}
        if design.prefilter is not None:
            out["prefilter"] = {"mode": "elements",
                                "elements": elements_from_rational(design.prefilter)}
        return out

    # -- problem and bounds ---------------------------------------------------------------

    def problem_json(self) -> dict:
        """Problem facts for the page: specs (which have a Nichols bound), structures, state."""
        p = self.problem
        bounds = self.bounds()
        gms = [20 * math.log10(float(s.value or 1.0)) for s in p.specs
               if s.kind == "gain_margin"]
        pms = [float(s.value or 0.0) for s in p.specs if s.kind == "phase_margin"]
        specs = []
        for i, s in enumerate(p.specs):
            label = s.name or f"{s.kind}[{i}]"
            entry: dict[str, Any] = {"name": label, "kind": s.kind,
                                     "nichols": label in bounds}
            if label not in bounds:
                entry["note"] = self._no_bound_reason(s)
            specs.append(entry)
        out: dict[str, Any] = {
            "name": p.name, "description": p.description,
            "design_frequencies": list(p.design_frequencies), "specs": specs,
            "state": self.initial,
            "tracking": [self._label(i) for i, s in enumerate(p.specs)
                         if s.kind == "tracking"],
            "save_to": str(self.save_to),
            # the cross around the critical point that the margin specs exclude (as drawn by
            # qftsynth.viz.plot.nichols_chart): gain margin in dB, phase margin in degrees
            "margins": {"gain_db": max(gms) if gms else None,
                        "phase_deg": max(pms) if pms else None},
        }
        for part in ("controller", "prefilter"):
            st = getattr(p, part)
            if st is not None:
                v = self.initial.get(part, {})
                values = v.get("values") if v.get("mode") == "structure" else None
                out[part] = _structure_json(st, values or st.representative())
        return out

    def _label(self, i: int) -> str:
        s = self.problem.specs[i]
        return s.name or f"{s.kind}[{i}]"

    @staticmethod
    def _no_bound_reason(spec) -> str:
        if spec.is_margin:
            return "margin spec: drawn as the excluded cross around the critical point"
        if spec.is_time_domain:
            return "time-domain spec: no Nichols bound; verified by Check"
        if spec.kind == "tracking":
            return "tracking: needs both bounds for a Nichols bound; see the prefilter view"
        return f"{spec.kind}: no Nichols bound in this form; verified by Check"

    def bounds(self) -> dict[str, list[NicholsBound]]:
        """The problem's Nichols bounds, computed once (they do not depend on C)."""
        with self._lock:
            if self._bounds is None:
                # a unit controller: the bounds of a plain loop depend on the problem only
                # (reference_effort's would depend on F; the design's own prefilter is not
                # known yet, so they are drawn for F = 1)
                unit = Design(problem=self.problem.name,
                              controller=RationalFunction((1.0,), (1.0,)))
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
            at = [b for bl in bounds.values() for b in bl if math.isclose(b.omega, w,
                                                                          rel_tol=1e-9)]
            specs = [{"label": b.label,
                      "lines": [{"phase": _r(ln[:, 0], 2), "mag": _r(ln[:, 1], 2)}
                                for ln in bound_outlines(b)]} for b in at]
            combined: list = []
            if at:
                iv = np.concatenate([b.forbidden for b in at], axis=1)
                comb = NicholsBound("combined", w, at[0].phase_deg, merge_forbidden(iv))
                combined = [{"phase": _r(ln[:, 0], 2), "mag": _r(ln[:, 1], 2)}
                            for ln in bound_outlines(comb)]
            freqs.append({"omega": w, "specs": specs, "combined": combined})
        self._bounds_json = {"labels": list(bounds), "frequencies": freqs,
                             "grid": _m_contours(), "ms": round(1e3 * (time.perf_counter()
                                                                       - t0), 1)}
        return self._bounds_json

    # -- loop, prefilter view, check ------------------------------------------------------

    def loop(self, state: object) -> dict:
        """L0 = P0·C·H on the drawing grid, its design-frequency points (with which bounds
        they violate), C's coefficients and, for tracking specs, the prefilter view."""
        from ..viz.plot import wrap_phase
        from ..viz.report import nominal_loop

        t0 = time.perf_counter()
        design = self.design_of(state)
        L0 = nominal_loop(self.problem, design, self.omega)
        ph = wrap_phase(np.degrees(np.unwrap(np.angle(L0))))
        with np.errstate(divide="ignore"):
            mag = 20 * np.log10(np.abs(L0))
        bounds = self.bounds()
        marks = []
        for k, w in zip(self.marks, self.problem.design_frequencies):
            violated = [b.label for bl in bounds.values() for b in bl
                        if math.isclose(b.omega, w, rel_tol=1e-9)
                        and not bool(b.allows(np.array(ph[k]), np.array(mag[k])))]
            marks.append({"omega": w, "phase": round(float(ph[k]), 3),
                          "mag": round(float(mag[k]), 3), "violated": violated})
        out: dict[str, Any] = {"omega": _r(self.omega, 6), "phase": _r(ph), "mag": _r(mag),
                               "marks": marks, "controller": design.controller.to_json(),
                               "prefilter": (design.prefilter.to_json()
                                             if design.prefilter is not None else None)}
        if any(s.kind == "tracking" for s in self.problem.specs):
            out["tracking"] = self._tracking_view(design)
        out["ms"] = round(1e3 * (time.perf_counter() - t0), 2)
        return out

    def _tracking_view(self, design: Design) -> dict:
        """|F·T| of the design sample against the tracking bounds, in dB over ω."""
        from ..check import loop_response

        p = self.problem
        w = self.omega
        P = p.plant.response(w)
        lr = loop_response(design, P, w)
        with np.errstate(divide="ignore"):
            ft = 20 * np.log10(np.abs(lr.tracking))
        specs = []
        for i, s in enumerate(p.specs):
            if s.kind != "tracking":
                continue
            band = s.in_band(w)
            curves: dict[str, list | None] = {}
            for side in ("upper", "lower"):
                bound = getattr(s, side)
                curves[side] = None
                if bound is None:
                    continue
                keep = band.copy()
                rng = getattr(bound, "table_range", None)
                if rng is not None:
                    # a tabulated weight is known on its table's range only
                    keep &= (w >= rng[0]) & (w <= rng[1])
                db = np.full(w.size, np.nan)
                if keep.any():
                    db[keep] = 20 * np.log10(bound.magnitude(w[keep]))
                curves[side] = _r(db)
            specs.append({"label": self._label(i), "form": s.form, **curves})
        return {"max": _r(np.max(ft, axis=0)), "min": _r(np.min(ft, axis=0)),
                "nominal": _r(ft[p.plant.nominal_index]) if ft.shape[0] > 1 else _r(ft[0]),
                "specs": specs, "plants": int(ft.shape[0])}

    def check(self, state: object) -> dict:
        """The project's dense check of the state's design: the same certificate as
        ``qftsynth check`` on the saved design (same defaults, seed and sample)."""
        from ..check import check_design

        design = self.design_of(state)
        t0 = time.perf_counter()
        cert = check_design(self.problem, design)
        return {"status": cert.status, "verdict": cert.verdict, "passed": cert.passed,
                "stable": cert.stable, "unstable_plants": cert.unstable_plants,
                "plants_checked": cert.plants_checked,
                "frequencies_checked": cert.frequencies_checked,
                "specs": [{"name": r.name, "kind": r.kind, "applicable": r.applicable,
                           "worst_excess_db": (r.worst_excess_db
                                               if math.isfinite(r.worst_excess_db) else None),
                           "at_omega": r.at_omega if math.isfinite(r.at_omega) else None,
                           "at_plant": r.at_plant, "met": r.met, "note": r.note}
                          for r in cert.specs],
                "notes": list(cert.notes), "seconds": round(time.perf_counter() - t0, 2)}

    # -- synthesis ------------------------------------------------------------------------

    def start_synthesis(self, state: object, time_limit: object = None) -> dict:
        """Start :func:`~qftsynth.synth.driver.run_synthesis` in a thread, warm-started from
        the state's controller: its structure values become the structure's ``initial``
        point, which the engine certifies as given and starts its first attempt from.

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
        design = self.design_of(state)
        values = (self._fit(p.controller, design.controller, design.parameters, "controller")
                  if p.controller is not None else None)
        problem = p
        note = ("cold start: the current controller is not of the problem's structure"
                if p.controller is not None else
                "cold start: the problem searches the controller order (structure = auto)")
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
            d = result.design
            cert = d.certificate or {}
            return {"state": self.state_of(replace(d, problem=p.name)),
                    "status": d.status, "note": note,
                    "certificate": {"status": cert.get("status"),
                                    "specs": [{k: s.get(k) for k in ("name", "worst_excess_db",
                                                                     "at_omega", "met")}
                                              for s in cert.get("specs", [])]},
                    "hf_gain_db": 20 * math.log10(d.controller.hf_gain())}

        self.job = SynthJob(run)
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
                raise InputError("must be a plain file name ending in .json (no folders)",
                                 key="name")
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

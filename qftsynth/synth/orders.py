"""Controller order search: the lowest-order structure that gives a certified design.

``[controller] structure = "auto"`` asks for the simplest controller that works instead of a
structure chosen by hand.  Candidates go up in order (number of controller poles), the way a
loop shaper adds elements one at a time — gain; lead/lag and PI; PID with a derivative filter
and one zero over a real-or-complex pole pair; then a complex zero pair over three poles, with
and without an integrator — each synthesised and certified as usual
(:func:`qftsynth.synth.driver.run_synthesis`).  The search stops at the first order with a
certified design and returns the best design of that order together with the table of every
candidate tried (verdict, high-frequency gain, time).  A structure-free proof of
infeasibility (an empty bound set) ends the search at once: no order can help.
"""

from __future__ import annotations

import time
from dataclasses import replace

from ..errors import InfeasibleError, NotFoundError, NotFoundReport, SolverError
from ..structures import OrderSearch, Structure

__all__ = ["OrderSearch", "candidate_structures", "run_order_search"]

_PAIR = "((s/{w})^2 + 2*{z}*s/{w} + 1)"
_CANDIDATES: tuple[tuple[int, str, str], ...] = (
    (0, "gain", "k"),
    (1, "lead/lag", "k*(s/z + 1)/(s/p + 1)"),
    (1, "PI", "k*(s/z + 1)/s"),
    (2, "PID with filter", "k*(s/z1 + 1)*(s/z2 + 1)/(s*(s/p + 1))"),
    (2, "zero over a pole pair", "k*(s/z + 1)/" + _PAIR.format(w="wp", z="zp")),
    (
        3,
        "zero pair over three poles",
        "k*" + _PAIR.format(w="wz", z="zz") + "/((s/p + 1)*" + _PAIR.format(w="wp", z="zp") + ")",
    ),
    (
        3,
        "zero pair over an integrator and a pole pair",
        "k*" + _PAIR.format(w="wz", z="zz") + "/(s*" + _PAIR.format(w="wp", z="zp") + ")",
    ),
)
DAMPING = (0.05, 5.0)
"""Range of the damping of every pole or zero pair (≥ 1: two real roots)."""


def candidate_structures(search: OrderSearch) -> list[tuple[int, str, Structure]]:
    """(order, label, structure) of every candidate up to ``search.max_order``."""
    out = []
    for order, label, text in _CANDIDATES:
        if order > search.max_order:
            continue
        probe = Structure.parse(text, {n: [1.0, 2.0] for n in _names(text)})
        params = {}
        for n in probe.parameter_names:
            if n == "k":
                params[n] = list(search.gain)
            elif n in ("zp", "zz"):
                params[n] = list(DAMPING)
            else:
                params[n] = list(search.frequency)
        out.append((order, label, Structure.parse(text, params)))
    return out


def _names(text: str) -> list[str]:
    from ..expr import parse_expression

    return list(parse_expression(text).parameters)


def run_order_search(
    problem, synthesise, *, backend=None, seed=None, time_limit=None, executor=None, **kw
):
    """Synthesise with the candidates of ``problem.order_search`` in order of increasing
    order; see the module docstring.

    ``synthesise`` is the synthesis of one structure
    (:func:`qftsynth.synth.driver.run_synthesis`, passed in by it).  Returns the best
    certified design of the lowest certified order (a
    :class:`~qftsynth.synth.driver.SynthesisResult`) with the candidate table in
    ``design.parameters["synthesis"]["order_search"]``."""
    search = problem.order_search
    budget = problem.solver.time_limit if time_limit is None else float(time_limit)
    t0 = time.monotonic()
    cands = candidate_structures(search)
    table: list[dict] = []
    best = None
    best_order = None
    extra = {} if executor is None else {"executor": executor}
    for i, (order, label, st) in enumerate(cands):
        if best_order is not None and order > best_order:
            break
        left = budget - (time.monotonic() - t0)
        if left <= 1.0:
            break
        # later candidates keep a fair share of what is left
        share = max(left / (len(cands) - i), min(left, 5.0))
        sub = replace(problem, controller=st, order_search=None)
        t1 = time.monotonic()
        row = {"order": order, "structure": label, "expression": st.expression.text}
        try:
            res = synthesise(sub, backend=backend, seed=seed, time_limit=share, **extra, **kw)
        except InfeasibleError:
            raise  # structure-free: no order can help
        except NotFoundError as err:
            row.update(status="not_found", reason=err.reason)
        except SolverError as err:
            row.update(status="failed", reason=str(err))
        else:
            row.update(status="feasible", hf_gain_db=res.hf_gain_db)
            score = (
                res.starts.best if res.starts is not None and res.starts.best is not None else 0.0
            )
            if best is None or score < best[0]:
                best = (score, res)
            best_order = order
        row["time_s"] = round(time.monotonic() - t1, 3)
        table.append(row)
    if best is None:
        raise NotFoundError(
            f"no candidate up to order {search.max_order} gave a certified design",
            reason="no certified design of any order tried",
            tried=[f"order {r['order']} {r['structure']}: {r['status']}" for r in table],
            report=NotFoundReport(
                stopped_by="the time limit" if time.monotonic() - t0 >= budget else "max_order",
                elapsed_s=round(time.monotonic() - t0, 3),
                attempts=len(table),
                rounds=0,
                checks=0,
                extra={"order_search": table},
            ),
        )
    res = best[1]
    d = res.design
    params = dict(d.parameters)
    params["synthesis"] = {**params["synthesis"], "order_search": table}
    design = replace(d, parameters=params)
    return replace(res, design=design, elapsed=time.monotonic() - t0, order_search=tuple(table))

"""The joint MIMO polish (qftsynth.mimo.polish) and the MIMO synthesis entry point.

Defining properties: the closed forms the nonlinear program is built from are the MIMO
closed-loop maps (checked against python-control's MIMO interconnections); the program's rows
are the dense evaluation's excess at the design points; the polish returns as passed only
what the MIMO checker passes; the checker's deadline never lets an incomplete check pass.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _planted():
    spec = importlib.util.spec_from_file_location(
        "planted_mimo", ROOT / "benchmarks" / "planted_mimo.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("planted_mimo", mod)
    spec.loader.exec_module(mod)
    return mod


def _ss_channels(rng, n):
    import control

    chans = []
    for _ in range(n):
        k, z, p = rng.uniform(0.5, 3), rng.uniform(0.2, 2), rng.uniform(5, 20)
        chans.append(control.tf([k / z, k], [1 / p, 1, 0]))
    return chans


@pytest.mark.parametrize("n,seed", [(2, 0), (2, 1), (3, 2), (3, 3)])
def test_closed_forms_equal_python_control_mimo_responses(n, seed):
    """S, T, S·P and C·S from the cofactor closed forms (numpy and casadi) equal the
    frequency responses of python-control's MIMO feedback interconnections."""
    import casadi as ca
    import control

    from qftsynth.mimo.polish import ComplexPair, closed_form_maps

    rng = np.random.default_rng(seed)
    plant = control.rss(3 * n, n, n, strictly_proper=True)  # random, may be unstable
    chans = _ss_channels(rng, n)
    C = control.append(*[control.tf2ss(c) for c in chans])
    eye = control.ss([], [], [], np.eye(n))
    ref = {
        "S": control.feedback(eye, plant * C),
        "T": control.feedback(plant * C, eye),
        "SP": control.feedback(plant, C),
        "CS": control.feedback(C, plant),
    }
    w = np.geomspace(0.05, 50, 9)
    Pw = np.moveaxis(np.asarray(plant(1j * w)).reshape(n, n, w.size), -1, 0)
    x = [np.polyval(c.num[0][0], 1j * w) for c in chans]
    y = [np.polyval(c.den[0][0], 1j * w) for c in chans]
    wanted = {(m, i, j) for m in ref for i in range(n) for j in range(n)}
    P = [[Pw[:, a, b] for b in range(n)] for a in range(n)]
    det, nums = closed_form_maps(P, x, y, wanted)
    # the same closed forms on casadi pairs (the program's), evaluated numerically
    dummy = ca.SX.sym("d")
    xs = [ComplexPair(ca.DM(v.real) + 0 * dummy, ca.DM(v.imag)) for v in x]
    ys = [ComplexPair(ca.DM(v.real), ca.DM(v.imag) + 0 * dummy) for v in y]
    det_c, nums_c = closed_form_maps(P, xs, ys, wanted)
    keys = sorted(wanted)
    f = ca.Function(
        "f",
        [dummy],
        [det_c.re, det_c.im] + [nums_c[k].re for k in keys] + [nums_c[k].im for k in keys],
    )
    out = [np.array(v).ravel() for v in f(0.0)]
    det_cv = out[0] + 1j * out[1]
    for m, sys_ in ref.items():
        R = np.moveaxis(np.asarray(sys_(1j * w)).reshape(n, n, w.size), -1, 0)
        for i in range(n):
            for j in range(n):
                got = nums[(m, i, j)] / det
                q = keys.index((m, i, j))
                got_c = (out[2 + q] + 1j * out[2 + len(keys) + q]) / det_cv
                scale = np.maximum(np.abs(R[:, i, j]), 1e-9)
                assert np.max(np.abs(got - R[:, i, j]) / scale) < 1e-8, (m, i, j)
                assert np.max(np.abs(got_c - R[:, i, j]) / scale) < 1e-8, (m, i, j)


@pytest.fixture(scope="module")
def planted2(tmp_path_factory):
    folder = tmp_path_factory.mktemp("planted")
    return _planted().planted_mimo_problem(0, folder)


def test_program_rows_are_the_dense_excess(planted2):
    """Each row of the program at a parameter point is 2·ln(10)/20 times the dense
    evaluation's excess (dB) of its element at its plant and frequency: the two are one
    formula, so what the exchange adds is what the program then constrains."""
    import casadi as ca

    from qftsynth.mimo import polish as pm
    from qftsynth.mimo.sequential import design_members

    problem, planted, _ = planted2
    structures = pm.channel_structures(problem)
    names = pm._free_names(structures)
    ranges = pm._ranges(structures, names)
    members = design_members(problem)[:3]
    points = pm._Points(list(members))
    w = np.geomspace(0.01, 100, 7)
    for m in range(len(members)):
        for x in w:
            points.add(m, float(x))
    prog = pm._Program(problem, structures, names, ranges, points)
    values = {p: math.sqrt(lo * hi) for p, (lo, hi) in ranges.items()}
    z = pm._to_z(values, names, ranges)
    g = np.array(ca.Function("g", [prog.z], [prog.g])(z)).ravel()
    ex = pm._excess(problem, structures, values, members, w, {})
    dense = []
    for s_idx, s in enumerate(problem.specs):
        W = pm._bound_of(s, w)
        keep = np.flatnonzero(np.isfinite(W) & (W > 0))
        for ij in s.elements:
            e = dict(ex)[(s_idx, ij)]
            dense.append(e[:, keep].ravel())  # plants (in order), then frequency
    dense = np.concatenate(dense)
    db = math.log(10.0) / 10.0
    assert g.size == dense.size
    assert np.allclose(g / db, dense, atol=1e-8)


def test_polish_returns_as_passed_only_what_the_checker_passes(planted2, monkeypatch):
    from qftsynth.mimo import check as mimo_check
    from qftsynth.mimo import polish as pm

    problem, planted, _ = planted2
    calls = []

    def failing(problem, design, **kw):
        cert = mimo_check.check_mimo(problem, design, **kw)
        calls.append(cert)
        worse = dataclasses.replace(cert.specs[0], worst_excess_db=1.0)
        return dataclasses.replace(cert, specs=(worse, *cert.specs[1:]))

    monkeypatch.setattr(pm, "check_mimo", failing)
    start = [dict(planted.parameters)] * problem.size
    res = pm.polish_design(problem, start, deadline=time.monotonic() + 60)
    assert not res.passed
    assert calls, "the polish never asked the checker"
    assert res.reason


@pytest.mark.slow
def test_polished_planted_design_passes_the_checker(planted2):
    """From the decentralised start, the joint method certifies planted problem 0 (2×2);
    the design passes the checker on its own, and on another plant sample."""
    from qftsynth.mimo import check_mimo, synthesize_joint

    problem, _, _ = planted2
    res = synthesize_joint(problem, time_limit=150)
    assert res.method == "joint" and res.certificate.passed
    assert check_mimo(problem, res.design).passed
    assert check_mimo(problem, res.design, random=60, seed=777).passed
    assert len(res.hf_gains_db) == 2 and all(math.isfinite(g) for g in res.hf_gains_db)


def test_check_stopped_at_its_deadline_never_passes(root):
    from qftsynth.mimo import check_mimo, load_mimo, load_mimo_design

    problem = load_mimo(root / "problems/literature/mimo/tbx-ex15-mimo-2x2.toml")
    design = load_mimo_design(
        root / "problems/literature/mimo/designs/tbx-ex15-mimo-2x2_published.json"
    )
    cert = check_mimo(problem, design, random=3, deadline=time.monotonic() - 1.0)
    assert not cert.complete and not cert.passed and cert.status == "fail"
    assert any("stopped at the time limit" in n for n in cert.notes)
    assert cert.to_json()["complete"] is False
    # stability checked on no plant, or on only part of the sample, is not "stable"
    assert cert.stability.plants_checked < cert.plants_checked
    assert cert.stability.stable is False and cert.to_json()["stable"] is False
    full = check_mimo(problem, design, random=3, deadline=time.monotonic() + 600)
    assert full.stability.stable and full.to_json()["stable"] is True
    assert full.complete and full.passed


def test_loop_orders_are_not_enumerated_for_larger_n():
    """The orders tried after the first are its single transpositions (what the old n!
    enumeration sorted first); a 9×9 order list is immediate."""
    from itertools import permutations

    from qftsynth.mimo import sequential as sq

    first = (2, 0, 1)
    old = sorted(
        (p for p in permutations(first) if p != first),
        key=lambda p: (sum(a != b for a, b in zip(p, first, strict=True)), p),
    )
    assert sq._candidate_orders(first) == [first] + old[: sq.MAX_ORDERS - 1]
    t = time.monotonic()
    big = sq._candidate_orders(tuple(range(9)))
    assert time.monotonic() - t < 0.5
    assert len(big) == sq.MAX_ORDERS and len(set(big)) == len(big)
    assert all(sum(a != b for a, b in zip(p, big[0], strict=True)) == 2 for p in big[1:])


def test_unknown_method_is_bad_input(planted2):
    from qftsynth.errors import InputError
    from qftsynth.mimo import synthesize_mimo

    with pytest.raises(InputError, match="method"):
        synthesize_mimo(planted2[0], method="simplex")

"""A plant that appears twice in the design set gives its rows once.

toolbox_ex2's nominal (k = 1, a = 1) is also a corner of its parameter grid: before rows were
built on distinct plants only, every row of that plant — the extreme plant of the template at
most frequencies — entered each cone step twice (about 23 % of the rows of a step).
"""

import numpy as np

from qftsynth.problem import load_problem
from qftsynth.synth.designset import distinct_plants
from qftsynth.synth.exchange import Exchange
from qftsynth.synth.formulation import excess_db
from qftsynth.synth.rows import make_row_builder


def _row_keys(rows):
    return np.stack(
        [
            rows.freq,
            rows.nx.real,
            rows.nx.imag,
            rows.ny.real,
            rows.ny.imag,
            rows.dx.real,
            rows.dx.imag,
            rows.dy.real,
            rows.dy.imag,
            rows.bound,
            rows.lower,
            rows.spec,
        ],
        axis=1,
    )


def test_distinct_plants_marks_the_first_of_equal_responses():
    P = np.array([[1 + 1j, 2], [1 + 1j, 2], [1 + 1j, 3], [1 + 1j, 2]])
    assert distinct_plants(P).tolist() == [True, False, True, False]
    # equal responses of different members (a per-member bound may tell them apart) stay
    assert distinct_plants(P, np.array(["a", "b", "c", "a"])).tolist() == [True, True, True, False]
    assert distinct_plants(P[:1]).tolist() == [True]


def test_rows_of_a_repeated_plant_enter_once_and_no_constraint_is_lost(monkeypatch):
    import qftsynth.synth.rows as rowmod

    problem = load_problem("problems/toolbox_ex2.toml")
    run = Exchange.begin(problem, backend="auto", budget=60.0)
    ds = run.ds
    P = ds.P
    assert np.array_equal(P[0], P[1])  # the nominal, and the grid's corner
    rows_fn = make_row_builder(problem, ds, margin_db=0.03)
    with monkeypatch.context() as m:
        m.setattr(rowmod, "plant_representatives", lambda P, members=None: np.arange(len(P)))
        every_fn = make_row_builder(problem, ds, margin_db=0.03)
    rng = np.random.default_rng(3)
    for _ in range(3):
        # any controller responses: the spread pairs are chosen at the iterate
        X = rng.normal(size=ds.omega.size) + 1j * rng.normal(size=ds.omega.size)
        Y = rng.normal(size=ds.omega.size) + 1j * rng.normal(size=ds.omega.size)
        rows = rows_fn(X, Y)
        assert 1 not in set(rows.plant.tolist())
        assert 0 in set(rows.plant.tolist())
        keys = _row_keys(rows)
        assert np.unique(keys, axis=0).shape[0] == keys.shape[0]
        # every constraint of the rows on all plants is still there (the copies were of
        # plant 0's rows; the spread may pick another extreme in the copy's place)
        every = _row_keys(every_fn(X, Y))
        assert every.shape[0] > keys.shape[0]
        assert {tuple(k) for k in every} <= {tuple(k) for k in keys}
        assert np.max(excess_db(every_fn(X, Y), X, Y)) <= np.max(excess_db(rows, X, Y))


def test_a_copy_on_the_outline_keeps_the_rows_of_its_first_copy(monkeypatch):
    # the first copy (the one whose rows are formed) off the outline, the other copy on it
    # (as a checker member the exchange added always is): the plant's rows must stay
    import qftsynth.synth.rows as rowmod

    problem = load_problem("problems/toolbox_ex2.toml")
    ds = Exchange.begin(problem, backend="auto", budget=60.0).ds
    assert np.array_equal(ds.P[0], ds.P[1])
    keep = np.ones(ds.P.shape, dtype=bool)
    keep[0, :] = False
    monkeypatch.setattr(rowmod, "design_outline", lambda problem, ds: keep)
    rows = make_row_builder(problem, ds, margin_db=0.03)(
        np.ones(ds.omega.size, complex), np.ones(ds.omega.size, complex)
    )
    stability = rows.select(rows.spec == 0)  # |T| <= 1.2: a row per plant and frequency
    assert set(stability.freq[stability.plant == 0].tolist()) == set(range(ds.omega.size))
    assert 1 not in set(stability.plant.tolist())

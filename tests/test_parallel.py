"""Scale-out: parallel and cluster runs give results identical to the serial run."""

import json
from pathlib import Path

import numpy as np
import pytest

from qftsynth.check import check_design, worst_excess
from qftsynth.design import Design, RationalFunction, load_design
from qftsynth.expr import parse_expression
from qftsynth.parallel import Executor, parallel_imap, parallel_map
from qftsynth.plants import PlantSet
from qftsynth.problem import load_problem
from qftsynth.specs import Spec, Weight


def _square(x):
    return x * x


def test_parallel_map_keeps_order():
    assert parallel_map(_square, range(20), Executor(workers=2)) == [x * x for x in range(20)]


def test_spread_is_combined_across_blocks():
    # more plants than one evaluation block: the spread must still be over all of them
    ps = PlantSet.from_expression(
        "k*a/(s*(s+a))", {"k": [1, 10], "a": [1, 10]}, samples=2, random=1500, seed=5
    )
    spec = Spec(
        "tracking",
        lower=Weight(parse_expression("120/(s^3+17*s^2+82*s+120)")),
        upper=Weight(parse_expression("0.6584*(s+30)/(s^2+4*s+19.752)")),
        form="spread",
    )
    d = Design(problem="t", controller=RationalFunction.from_arrays([50.0, 100.0], [0.01, 1]))
    w = np.logspace(-1, 1, 7)
    worst, _ = worst_excess([spec], d, ps, w)
    P = ps.response(w)
    T = np.abs(
        P * 50 * (1j * w + 2) / (0.01j * w + 1) / (1 + P * 50 * (1j * w + 2) / (0.01j * w + 1))
    )
    ref = 20 * np.log10(T.max(0) / T.min(0)) - 20 * np.log10(
        spec.upper.magnitude(w) / spec.lower.magnitude(w)
    )
    np.testing.assert_allclose(worst[0], ref, rtol=1e-9)


@pytest.mark.slow
@pytest.mark.serial  # two worker processes of its own: not beside another xdist worker
def test_check_with_workers_is_identical(problems, monkeypatch):
    import qftsynth.check._scan as scan

    # every scan on the workers, however small (by default small ones stay in-process)
    monkeypatch.setattr(scan, "PARALLEL_WORK", 0)
    p = load_problem(problems / "toolbox_ex1.toml")
    d = load_design(problems / "designs" / "toolbox_ex1_manual.json")
    serial = check_design(p, d, plants=600)
    par = check_design(p, d, plants=600, executor=Executor(workers=2))
    assert json.dumps(serial.to_json(), sort_keys=True) == json.dumps(par.to_json(), sort_keys=True)


@pytest.mark.slow
@pytest.mark.serial  # two worker processes of its own: not beside another xdist worker
def test_check_on_local_dask_cluster_is_identical(problems):
    import dask.distributed as distributed

    p = load_problem(problems / "toolbox_ex1.toml")
    d = load_design(problems / "designs" / "toolbox_ex1_manual.json")
    serial = check_design(p, d, plants=300, points=400)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        par = check_design(
            p, d, plants=300, points=400, executor=Executor(scheduler=cluster.scheduler_address)
        )
    assert json.dumps(serial.to_json(), sort_keys=True) == json.dumps(par.to_json(), sort_keys=True)


def test_bad_executor_settings():
    from qftsynth.errors import InputError

    with pytest.raises(InputError):
        Executor(workers=0)
    with pytest.raises(InputError):
        Executor(scheduler="http://nowhere")


def _batch_folder(tmp_path, problems):
    import shutil

    from qftsynth.starter import starter_text

    folder = tmp_path / "batch"
    folder.mkdir()
    shutil.copy(problems / "toolbox_ex1.toml", folder / "a_ex1.toml")
    (folder / "b_starter.toml").write_text(starter_text("qft"))
    shutil.copy(problems / "subreflector_esc.toml", folder / "c_esc.toml")  # skipped: not QFT
    return folder


@pytest.mark.slow
@pytest.mark.serial  # two worker processes of its own: not beside another xdist worker
def test_batch_serial_workers_and_dask_give_identical_designs(tmp_path, problems):
    import dask.distributed as distributed

    from qftsynth.cli import main

    folder = _batch_folder(tmp_path, problems)
    runs = {"serial": [], "workers": ["--workers", "2"]}
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        runs["dask"] = ["--scheduler", cluster.scheduler_address]
        for name, extra in runs.items():
            assert (
                main(["batch", str(folder), "--out", str(tmp_path / name), "--json", *extra]) == 0
            )
    ref = tmp_path / "serial"
    names = sorted(p.parent.name for p in ref.glob("*/design.json"))
    assert len(names) == 2
    for name in ("workers", "dask"):
        for n in names:
            assert (tmp_path / name / n / "design.json").read_bytes() == (
                ref / n / "design.json"
            ).read_bytes()
        assert (tmp_path / name / "summary.json").read_bytes() == (
            ref / "summary.json"
        ).read_bytes()


@pytest.mark.slow
@pytest.mark.serial  # two worker processes of its own: not beside another xdist worker
def test_synthesis_with_workers_gives_the_serial_design():
    # a product-form lead-lag: its poles and zeros are the convex stage's outer grid, which
    # (with its race finalists) runs on the workers; and its attempts come in waves, whose
    # attempts run side by side on the workers and on copies of the exchange when serial
    from qftsynth.problem import problem_from_dict
    from qftsynth.randomproblems import planted_tracking_problem
    from qftsynth.synth.driver import run_synthesis

    data, _ = planted_tracking_problem(22)
    p = problem_from_dict(data)
    assert p.controller.affine_split() is not None and p.controller.affine_split()[1]
    serial = run_synthesis(p, seed=0)
    par = run_synthesis(p, seed=0, executor=Executor(workers=2))

    def numbers(x):
        # every number of the design file, in order (the synthesis statistics left out)
        if isinstance(x, dict):
            return [v for k in sorted(x) if k != "synthesis" for v in numbers(x[k])]
        if isinstance(x, list):
            return [v for e in x for v in numbers(e)]
        return [x] if isinstance(x, (int, float)) and not isinstance(x, bool) else []

    # the same runs: the same path through the search, step for step ...
    assert serial.iterations == par.iterations and serial.solves == par.solves
    assert (serial.rounds, serial.checks) == (par.rounds, par.checks)
    assert serial.starts.attempts == par.starts.attempts >= 2  # a wave of two ran
    assert serial.starts.certified_starts == par.starts.certified_starts
    # ... and the same design to round-off: in a long test session a worker's numerical
    # libraries have been seen to sum in another order (last bits of the prefilter, 1e-13)
    a, b = numbers(serial.design.to_json()), numbers(par.design.to_json())
    assert len(a) == len(b) and np.allclose(a, b, rtol=1e-9, atol=0.0)


def _wait_for(path_and_index):
    # the second task waits until the caller has seen the first result
    import time as _time

    path, index = path_and_index
    if index == 0:
        return "first"
    end = _time.monotonic() + 120
    while _time.monotonic() < end:
        if Path(path).exists():
            return "streamed"
        _time.sleep(0.05)
    return "not streamed"


@pytest.mark.serial  # two worker processes of its own: not beside another xdist worker
def test_parallel_imap_gives_the_first_result_while_the_others_run(tmp_path):
    # the caller acts on the first result (here: writes the file the second task waits for)
    # before the second is done; a map that gathered everything first would leave the
    # second task waiting for its whole timeout
    flag = tmp_path / "seen"
    out = []
    for r in parallel_imap(_wait_for, [(str(flag), 0), (str(flag), 1)], Executor(workers=2)):
        out.append(r)
        flag.touch()
    assert out == ["first", "streamed"]
    assert list(parallel_imap(_square, range(5), Executor(workers=2))) == [0, 1, 4, 9, 16]
    assert list(parallel_imap(_square, range(5))) == [0, 1, 4, 9, 16]

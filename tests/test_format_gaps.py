"""Problem-format extensions: open bands, tabulated weights, per-member bounds, disks around
model lists and families, reference effort, sensor dynamics and general closed-loop maps.

Each test checks a defining property against a direct evaluation, on small problems (seconds).
"""

import copy

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.problem import problem_from_dict

BASE = {
    "format": "qftsynth-problem/1", "name": "fg",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [{"kind": "stability", "bound": 1.2}],
    "check": {"plants": 20},
}

LEAD = Design(problem="fg", controller=RationalFunction.from_arrays([10.0 / 2, 10.0],
                                                                    [1.0 / 50, 1.0]))


def _problem(**changes):
    d = copy.deepcopy(BASE)
    for k, v in changes.items():
        d[k] = v
    return problem_from_dict(d)


# -- open bands ------------------------------------------------------------------------------


@pytest.mark.parametrize("end", [float("inf"), "inf"])
def test_open_band_is_checked_to_the_grid_end_and_says_so(end):
    p = _problem(spec=[{"kind": "stability", "bound": 1.2},
                       {"kind": "stability", "bound": 0.5, "band": [20, end], "name": "hf"}])
    assert p.specs[1].open_band and p.specs[1].band == (20.0, np.inf)
    cert = check_design(p, LEAD)
    r = cert.specs[1]
    assert np.isfinite(r.worst_excess_db) and r.at_omega >= 20
    assert "checked up to the grid end" in r.note
    assert any("open band" in n for n in cert.notes)
    # the worst excess is the maximum of |T|/0.5 over ω >= 20 on the checker's grid
    w = np.logspace(np.log10(20), np.log10(cert.omega_range[1]), 4000)
    sample = p.plant.resample(random=20, seed=1)
    L = sample.response(w) * LEAD.controller.frequency_response(w)[None, :]
    direct = 20 * np.log10(np.max(np.abs(L / (1 + L))) / 0.5)
    assert r.worst_excess_db == pytest.approx(direct, abs=0.01)
    assert p.specs[1].to_json()["band"] == [20.0, "inf"]
    assert "ω ≥ 20" in p.specs[1].formula()


def test_open_band_above_the_default_grid_still_gets_a_decade():
    p = _problem(spec=[{"kind": "stability", "bound": 1.2, "band": [500, "inf"]}])
    cert = check_design(p, LEAD)
    assert cert.omega_range[1] >= 5000 * (1 - 1e-9)
    assert cert.specs[0].at_omega >= 500


@pytest.mark.parametrize("band", [[10, "infinity"], ["inf", "inf"], [10, float("nan")],
                                  [float("inf"), 20], [10, -np.inf], [5, True]])
def test_malformed_open_bands_name_the_key(band):
    with pytest.raises(InputError) as err:
        _problem(spec=[{"kind": "stability", "bound": 1.2, "band": band}])
    assert err.value.key == "spec[0].band"

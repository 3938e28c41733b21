"""Structures whose parameter ranges start at 0 (``kp = [0, 100]``, as a new user writes a PID):
no log scale tells the search which size to try, so heuristic starts spread such parameters over
decades and scan the gain group (kp, ki, kd) together."""

from __future__ import annotations

from pathlib import Path

from qftsynth.check import check_design
from qftsynth.problem import load_problem
from qftsynth.structures import Structure, gain_group, gain_parameter
from qftsynth.synth.driver import run_synthesis

PI_FROM_ZERO = """\
format = "qftsynth-problem/1"
name = "pi-from-zero"
[plant]
expr = "k/(s*(s+a))"
params = { k = [1, 5], a = [0.5, 2] }
[frequencies]
design = [0.01, 0.05, 0.2, 0.5, 1, 2, 5, 20]
[[spec]]
kind = "stability"
bound = 1.3
[[spec]]
kind = "output_disturbance"
bound = "s/(s + 0.02)"
band = [0, 0.05]
[controller]
structure = "(kp*s + ki)/s"
params = { kp = [0, 100], ki = [0, 100] }
"""


def test_gain_group_is_the_numerator_only_parameters() -> None:
    pid = Structure.parse(
        "(kd*s^2 + kp*s + ki)/(s*(s/N + 1))",
        {"kp": [0, 100], "ki": [0, 100], "kd": [0, 50], "N": [5, 200]},
    )
    assert gain_parameter(pid, pid.free_parameters) is None
    assert set(gain_group(pid, pid.free_parameters)) == {"kp", "ki", "kd"}
    lead = Structure.parse("k*(s/z + 1)/(s/p + 1)", {"k": [0.1, 10], "z": [0.1, 10], "p": [1, 100]})
    # a single gain parameter is no group; z and p also move the denominator or the shape
    assert gain_group(lead, lead.free_parameters) == ()
    pole = Structure.parse("(b1*s + b0)/(s + a)", {"b1": [0, 10], "b0": [0, 10], "a": [0, 10]})
    assert set(gain_group(pole, pole.free_parameters)) == {"b1", "b0"}


def test_pi_with_ranges_from_zero_is_certified(tmp_path: Path) -> None:
    # before the decade spread and the group scan every start had kp and ki near 50, and 64
    # attempts ended not found; a certified PI has kp ~ 0.04 and ki far below it
    path = tmp_path / "pi.toml"
    path.write_text(PI_FROM_ZERO)
    problem = load_problem(path)
    result = run_synthesis(problem, seed=0, time_limit=120)
    assert result.certificate.status == "pass"  # run_synthesis returns certified designs only
    # an independent check with another seed (fresh random members) agrees
    cert = check_design(problem, result.design, seed=11)
    assert cert.status == "pass"
    assert all(r.worst_excess_db <= 0 for r in cert.specs if r.applicable)

"""A time limit that is not a positive, finite number of seconds is bad input (exit 2).

``nan`` compared false with every deadline: synthesis stopped at once and reported a reason of
its own ("no controller found that stabilises all 126 design plants") that was not the truth;
a negative limit ran one round and said so."""

from __future__ import annotations

from pathlib import Path

import pytest

import qftsynth
from qftsynth.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "command",
    [
        ["synth", "problems/toolbox_ex1.toml"],
        ["batch", "problems/battery"],
        ["mimo", "synth", "problems/mimo/three-loop-pi.toml"],
    ],
)
@pytest.mark.parametrize("value", ["nan", "-5", "0", "inf", "abc"])
def test_the_cli_refuses_a_time_limit_that_is_not_positive_seconds(
    command, value, tmp_path, capsys
):
    args = [
        *command[:-1],
        str(ROOT / command[-1]),
        "--time-limit",
        value,
        "--out",
        str(tmp_path / "out"),
    ]
    with pytest.raises(SystemExit) as stop:  # argparse's own exit
        main(args)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "argument --time-limit" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


# the API takes any number (a budget at or below 0 is one used up: callers that share a budget
# pass what is left), but not nan or a non-number
@pytest.mark.parametrize("value", [float("nan"), "60", True])
def test_the_api_refuses_it_naming_the_key(value):
    problem = qftsynth.load_problem(ROOT / "problems" / "toolbox_ex1.toml")
    with pytest.raises(qftsynth.InputError, match="time_limit"):
        qftsynth.synthesize(problem, time_limit=value)

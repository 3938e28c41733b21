"""qftsynth: automatic synthesis and certification of QFT controllers.

The curated public API::

    import qftsynth
    problem = qftsynth.load_problem("problems/toolbox_ex2.toml")
    design = qftsynth.synthesize(problem)          # certified by the independent checker
    cert = qftsynth.check_design(problem, design)  # re-check on demand
    qftsynth.save_design(design, "design.json")

Submodules: :mod:`qftsynth.expr` (safe expressions), :mod:`qftsynth.plants` (plant sets),
:mod:`qftsynth.specs`, :mod:`qftsynth.structures`, :mod:`qftsynth.bounds` (Nichols bounds),
:mod:`qftsynth.check` (checker), :mod:`qftsynth.synth` (synthesis), :mod:`qftsynth.eso`,
:mod:`qftsynth.esc`, :mod:`qftsynth.modeling`, :mod:`qftsynth.gbt`, :mod:`qftsynth.sim`,
:mod:`qftsynth.interop` (problems from python-control objects: ``qftsynth.make_problem``).
Heavy submodules are imported on first use.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from .check import Certificate, SpecResult, check_design
from .design import Design, EsoDesign, RationalFunction, load_design, save_design
from .errors import (ExpressionError, InfeasibleError, InputError, InputTypeError,
                     NotFoundError, QftsynthError, SolverError)
from .expr import Expression, parse_expression
from .plants import PlantSet
from .problem import Problem, load_problem
from .specs import Spec, Weight
from .structures import Structure

__version__ = "0.1.0"

__all__ = [
    "__version__",
    # problems and designs
    "load_problem", "Problem", "PlantSet", "Spec", "Weight", "Structure", "Expression",
    "parse_expression", "Design", "EsoDesign", "RationalFunction", "load_design",
    "save_design",
    "make_problem",
    # synthesis and certification
    "synthesize", "check_design", "Certificate", "SpecResult",
    # ESO
    "ExtendedStateObserver",
    # errors
    "QftsynthError", "InputError", "InputTypeError", "ExpressionError", "InfeasibleError",
    "SolverError", "NotFoundError",
]

_LAZY = {"synthesize": ("qftsynth.synth", "synthesize"),
         "make_problem": ("qftsynth.interop", "make_problem"),
         "ExtendedStateObserver": ("qftsynth.eso", "ExtendedStateObserver")}


def __getattr__(name: str) -> Any:
    # synthesis pulls in casadi, interop python-control: import them only when asked for
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'qftsynth' has no attribute {name!r}")

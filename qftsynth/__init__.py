"""qftsynth: automatic synthesis and certification of QFT controllers.

The curated public API::

    import qftsynth
    problem = qftsynth.load_problem("problems/toolbox_ex2.toml")
    design = qftsynth.synthesize(problem)          # certified by the independent checker
    cert = qftsynth.check_design(problem, design)  # re-check on demand
    qftsynth.save_design(design, "design.json")

The general QFT library: :mod:`qftsynth.expr` (safe expressions), :mod:`qftsynth.plants`
(plant sets), :mod:`qftsynth.specs`, :mod:`qftsynth.structures`, :mod:`qftsynth.problem`,
:mod:`qftsynth.design`, :mod:`qftsynth.bounds` (Nichols bounds), :mod:`qftsynth.check` (the
independent checker), :mod:`qftsynth.synth` (synthesis), :mod:`qftsynth.cascade` (two-loop
design), :mod:`qftsynth.eso` (the extended state
observer), :mod:`qftsynth.compare` (designs side by side), :mod:`qftsynth.modeling`,
:mod:`qftsynth.interop` (problems from python-control objects: ``qftsynth.make_problem``),
:mod:`qftsynth.viz` (figures and reports) and :mod:`qftsynth.cli` (the ``qftsynth`` command).
The telescope application: :mod:`qftsynth.gbt` (surrogate model, simulations, thesis
reproductions) and :mod:`qftsynth.gbt.esc` (extremum seeking control of the subreflector).
Heavy submodules are imported on first use.

References
----------
- Horowitz, I. M. (1993). *Quantitative Feedback Design Theory (QFT)*, vol. 1. QFT
  Publications, Boulder, Colorado.
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Borghesani, C., Chait, Y. and Yaniv, O. (2003). *The QFT Frequency Domain Control Design
  Toolbox for use with MATLAB, User's Guide*. Terasoft.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University.
"""

from __future__ import annotations

import logging
import sys
from importlib import import_module
from typing import Any

from .check import Certificate, SpecResult, check_design
from .design import Design, EsoDesign, RationalFunction, load_design, save_design
from .errors import (
    ExpressionError,
    InfeasibleError,
    InputError,
    InputTypeError,
    NotFoundError,
    QftsynthError,
    SolverError,
)
from .expr import Expression, parse_expression
from .plants import PlantSet
from .problem import Problem, load_problem
from .specs import Spec
from .status import (
    FAIL,
    FAILED,
    FEASIBLE,
    INFEASIBLE,
    NOT_FOUND,
    PASS,
    UNCHECKED,
    CheckStatus,
    Status,
)
from .structures import Structure
from .weights import Weight

__version__ = "0.1.0"

# a library logs and leaves the output to the application (the qftsynth command sets a handler)
logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    # problems and designs
    "load_problem",
    "Problem",
    "PlantSet",
    "Spec",
    "Weight",
    "Structure",
    "Expression",
    "parse_expression",
    "Design",
    "EsoDesign",
    "RationalFunction",
    "load_design",
    "save_design",
    "make_problem",
    # synthesis and certification
    "synthesize",
    "check_design",
    "Certificate",
    "SpecResult",
    # statuses
    "Status",
    "CheckStatus",
    "FEASIBLE",
    "INFEASIBLE",
    "NOT_FOUND",
    "FAILED",
    "UNCHECKED",
    "PASS",
    "FAIL",
    # ESO
    "ExtendedStateObserver",
    # errors
    "QftsynthError",
    "InputError",
    "InputTypeError",
    "ExpressionError",
    "InfeasibleError",
    "SolverError",
    "NotFoundError",
]

_LAZY = {
    "synthesize": ("qftsynth.synth", "synthesize"),
    "make_problem": ("qftsynth.interop", "make_problem"),
    "ExtendedStateObserver": ("qftsynth.eso", "ExtendedStateObserver"),
}


_SUBPACKAGES = (
    "synth",
    "interop",
    "eso",
    "gbt",
    "compare",
    "modeling",
    "viz",
    "cli",
    "bounds",
    "sampling",
    "timespecs",
    "randomproblems",
    "cascade",
)


def __getattr__(name: str) -> Any:
    # synthesis pulls in casadi, interop python-control: import them only when asked for
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(import_module(module), attr)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        # ``qftsynth.interop.make_problem`` works after ``import qftsynth`` alone
        return import_module(f"qftsynth.{name}")
    raise AttributeError(f"module 'qftsynth' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_SUBPACKAGES))


def load_ipython_extension(shell: Any) -> None:
    """``%load_ext qftsynth``: show designs and certificates as figures in this shell."""
    from .viz.notebook import register

    register(shell)


def _show_figures_in_ipython() -> None:
    # in a notebook a Design or a Certificate shows as its figure; the formatters are installed
    # here, at the top of the package, because the objects' own modules never import viz
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    if shell is not None and hasattr(shell, "display_formatter"):
        load_ipython_extension(shell)


_show_figures_in_ipython()

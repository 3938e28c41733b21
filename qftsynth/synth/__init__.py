"""Automatic QFT synthesis: specifications become cone programs and NLPs, certified by the checker.

Public API: :func:`synthesize` (the certified design) and :func:`run_synthesis` (the same
search, returning a :class:`SynthesisResult` with the certificate and the run statistics as
fields).  See docs/synthesis.md for the theory (equation tags (S1)–(S10)).

References
----------
- Horowitz, I. M. (1993). *Quantitative Feedback Design Theory (QFT)*, vol. 1. QFT
  Publications, Boulder, Colorado.
- Chait, Y. and Yaniv, O. (1993). Multi-input/single-output computer-aided control design
  using the quantitative feedback theory. *Int. J. Robust Nonlinear Control* 3(1), 47-54.
- Boyd, S. and Vandenberghe, L. (2004). *Convex Optimization*. Cambridge University Press.
- Hast, M., Åström, K. J., Bernhardsson, B. and Boyd, S. (2013). PID design by
  convex-concave optimization. *Proc. European Control Conference*, 4460-4465.
- Lipp, T. and Boyd, S. (2016). Variations and extension of the convex-concave procedure.
  *Optimization and Engineering* 17(2), 263-287.
- Goulart, P. J. and Chen, Y. (2024). Clarabel: an interior-point solver for conic programs
  with quadratic objectives. arXiv:2405.12762.
- Wächter, A. and Biegler, L. T. (2006). On the implementation of an interior-point filter
  line-search algorithm for large-scale nonlinear programming. *Mathematical Programming*
  106(1), 25-57.
- Andersson, J. A. E., Gillis, J., Horn, G., Rawlings, J. B. and Diehl, M. (2019). CasADi: a
  software framework for nonlinear optimization and optimal control. *Mathematical
  Programming Computation* 11(1), 1-36.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, chapter 3 (the three-stage ESO design).
"""

from .driver import StartsSummary, SynthesisResult, run_synthesis, synthesize

__all__ = ["synthesize", "run_synthesis", "SynthesisResult", "StartsSummary"]

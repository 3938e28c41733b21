"""MIMO QFT problems: an n×n uncertain plant, a diagonal controller, per-element specs.

:func:`load_mimo` reads a ``qftsynth-mimo/1`` problem file, :func:`load_mimo_design` a
``qftsynth-mimo-design/1`` design (one transfer function per channel), and :func:`check_mimo`
certifies the design: every bounded element of S, T, S·P or C·S on a dense grid for every
sampled plant, and the stability of the full MIMO loop (state-space poles; generalised Nyquist
for plants with delays or measured data).
:func:`synthesize_sequential` designs an n×n diagonal controller loop by loop (Horowitz's
method 2, the loop order chosen by bandwidth or given) with the SISO engine and returns it
only when :func:`check_mimo` passes it; :func:`synthesize_joint` designs the channels
together (decentralised loops polished on the full MIMO maps by a nonlinear program), and
:func:`synthesize_mimo` runs one or both.  See docs/mimo.md.

References
----------
- Horowitz, I. (1979). Quantitative synthesis of uncertain multiple input-output feedback
  systems. *Int. J. Control* 30(1), 81-106.
- Yaniv, O. and Horowitz, I. (1986). A quantitative design method for MIMO linear feedback
  systems having uncertain plants. *Int. J. Control* 43(2), 401-421.
- Houpis, C. H., Rasmussen, S. J. and Garcia-Sanz, M. (2006). *Quantitative Feedback Theory:
  Fundamentals and Applications*, 2nd ed. CRC Press.
"""

from .check import MimoCertificate, MimoSpecResult, MimoStability, check_mimo
from .design import MIMO_DESIGN_FORMAT, Channel, MimoDesign, load_mimo_design
from .problem import MAPS, MIMO_FORMAT, MimoProblem, MimoSpec, is_mimo_file, load_mimo
from .sequential import SequentialResult, synthesize_sequential
from .synthesis import synthesize_joint, synthesize_mimo

__all__ = [
    "MIMO_FORMAT",
    "MIMO_DESIGN_FORMAT",
    "MAPS",
    "MimoProblem",
    "MimoSpec",
    "MimoDesign",
    "Channel",
    "MimoCertificate",
    "MimoSpecResult",
    "MimoStability",
    "load_mimo",
    "load_mimo_design",
    "is_mimo_file",
    "check_mimo",
    "SequentialResult",
    "synthesize_sequential",
    "synthesize_joint",
    "synthesize_mimo",
]

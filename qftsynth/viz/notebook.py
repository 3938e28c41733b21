"""Figures of designs and certificates in IPython and Jupyter.

The core objects (:class:`~qftsynth.design.Design`, :class:`~qftsynth.check.Certificate`) do not
draw themselves: the checker and the design file never import presentation code (the layer rule
of ``tests/repo/test_import_graph.py``). Instead :func:`register` installs PNG formatters for them
in a running IPython shell; ``import qftsynth`` calls it when it runs inside one, and
``%load_ext qftsynth`` does it by hand (an IPython started after the import).
"""

from __future__ import annotations

import io
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..check import Certificate
    from ..design import Design

__all__ = ["design_png", "certificate_png", "register"]


def design_png(design: Design) -> bytes:
    """The Bode plot of a design's controller C (and of its prefilter F), without the problem.

    Parameters
    ----------
    design : Design
        The design drawn; a discrete controller is drawn up to its Nyquist frequency.

    Returns
    -------
    bytes
        A PNG image (80 dpi).
    """
    from .plot import bode_family

    w = np.logspace(-3, 4, 400)
    if design.controller.dt:
        w = w[w < np.pi / design.controller.dt]
    curves = {"C (controller)": design.controller.frequency_response(w)}
    if design.prefilter is not None:
        curves["F (prefilter)"] = design.prefilter.frequency_response(w)
    # no plant set: the design alone, each curve under its own name
    empty = np.empty((0, w.size), dtype=complex)
    fig = bode_family(w, empty, extra=curves, title=design.name or "design")
    return _png(fig)


def certificate_png(cert: Certificate) -> bytes | None:
    """The worst excess per spec against frequency of a certificate.

    Parameters
    ----------
    cert : Certificate
        A checker's certificate; one read back from JSON carries no curves.

    Returns
    -------
    bytes or None
        A PNG image, or None when the certificate has no curves (IPython then shows its text).
    """
    if not cert.curves:
        return None
    from .plot import spec_curves

    return _png(spec_curves(cert.curves))


def register(shell: Any) -> None:
    """Install the PNG formatters of designs and certificates in an IPython shell.

    Parameters
    ----------
    shell : IPython.core.interactiveshell.InteractiveShell
        The running shell (``get_ipython()``); its ``image/png`` formatter gets one function
        per type.
    """
    from ..check import Certificate
    from ..design import Design

    formatter = shell.display_formatter.formatters["image/png"]
    formatter.for_type(Design, design_png)
    formatter.for_type(Certificate, certificate_png)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    return buf.getvalue()

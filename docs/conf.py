"""Sphinx configuration of the qftsynth documentation.

Build (warnings are errors, as in CI)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Pages are Markdown (MyST); the API reference comes from numpy-style docstrings (autodoc +
napoleon); formulas render with MathJax, whose script is only referenced by the HTML, so the
build itself needs no network.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# the docs document the working tree, installed editable or not
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS))

import _gen_reference  # noqa: E402

import qftsynth  # noqa: E402

# regenerated at every build so the reference cannot drift from the validator's schema
_gen_reference.write()

project = "qftsynth"
author = "the qftsynth developers"
copyright = "2026, the qftsynth developers"
release = qftsynth.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**/.ipynb_checkpoints"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# pages link to repository files (problems/, examples/) that are not documents
myst_url_schemes = ["http", "https", "mailto"]

napoleon_google_docstring = False
napoleon_numpy_docstring = True
# dataclass fields documented under "Attributes" must not be described twice
napoleon_use_ivar = True
napoleon_use_rtype = False

autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
# pages by several authors show pseudo-JSON shapes ("[re, im], ...") in json fences; a failed
# highlight only drops colours, so it must not fail the build
suppress_warnings = ["misc.highlighting_failure"]

_CODE = re.compile(r"(``.*?``|:[a-z:]+:`[^`]*`|`[^`]*`)")


def _escape_bars(app, what, name, obj, options, lines):
    """Escape ``|`` outside code and roles in docstrings.

    Control docstrings write magnitudes as ``|T|``, which reStructuredText reads as a
    substitution reference and rejects; qftsynth uses no substitutions, so every bare bar is
    literal text.  Bars inside literals and roles (``:math:`|S|```) are left alone.
    """
    for i, line in enumerate(lines):
        if "|" not in line:
            continue
        parts = _CODE.split(line)
        lines[i] = "".join(p if k % 2 else p.replace("|", "\\|") for k, p in enumerate(parts))


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)


html_theme = "alabaster"
html_title = f"qftsynth {release}"
html_static_path: list[str] = []
html_theme_options = {
    "description": "Automatic QFT synthesis with certificates",
    "fixed_sidebar": False,
}

"""Numpydoc coverage of the public API: ``python benchmarks/docstrings.py [--list] [--methods]``.

The public API is every function and class named in the ``__all__`` of :mod:`qftsynth` and of
its public modules (:data:`MODULES`), each object counted once (a name re-exported by a
package is the same object).  For each one it asks:

* **Parameters** — a callable with parameters (other than ``self``/``cls``; a class by its
  constructor, protocols and enumerations excepted) has a ``Parameters`` section (for a
  dataclass an ``Attributes`` section, which documents its fields, counts too);
* **Returns** — a function that returns a value (its return annotation is not ``None``, or,
  without one, a ``return <value>`` in its body) has a ``Returns`` (or ``Yields``) section.

Sections are found with a regex on the docstring (a title line over a line of dashes, as
numpydoc writes them), so the script needs no numpydoc.  ``--methods`` also counts the public
methods defined in the public classes; ``--list`` prints what lacks a section, with its file.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import enum
import importlib
import inspect
import re
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the public modules whose ``__all__`` make the API (the list of :mod:`qftsynth`'s docstring)
MODULES = (
    "qftsynth",
    "qftsynth.expr",
    "qftsynth.plants",
    "qftsynth.specs",
    "qftsynth.structures",
    "qftsynth.problem",
    "qftsynth.design",
    "qftsynth.bounds",
    "qftsynth.check",
    "qftsynth.synth",
    "qftsynth.cascade",
    "qftsynth.mimo",
    "qftsynth.eso",
    "qftsynth.compare",
    "qftsynth.modeling",
    "qftsynth.interop",
    "qftsynth.sampling",
    "qftsynth.timespecs",
    "qftsynth.randomproblems",
    "qftsynth.viz",
    "qftsynth.cli",
    "qftsynth.gbt",
    "qftsynth.gbt.esc",
)

_SECTION = r"^\s*{}\s*\n\s*-{{3,}}\s*$"


def has_section(doc: str | None, *titles: str) -> bool:
    """Whether the docstring has a numpydoc section with one of ``titles``."""
    if not doc:
        return False
    doc = inspect.cleandoc(doc)
    return any(re.search(_SECTION.format(re.escape(t)), doc, re.MULTILINE) for t in titles)


def _parameters(obj) -> list[str]:
    if inspect.isclass(obj) and (getattr(obj, "_is_protocol", False) or issubclass(obj, enum.Enum)):
        # an interface or an enumeration: not called by the user with arguments to document
        return []
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [n for n in sig.parameters if n not in ("self", "cls")]


def returns_value(func) -> bool:
    """Whether ``func`` returns a value: by its return annotation, else by its body."""
    func = inspect.unwrap(func)
    ann = getattr(func, "__annotations__", {}).get("return", inspect.Signature.empty)
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None", type(None), "NoReturn", "Never")
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except (OSError, TypeError, SyntaxError):
        return False
    node = tree.body[0]
    for sub in ast.walk(node):
        if sub is not node and isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        if isinstance(sub, (ast.Yield, ast.YieldFrom)):
            return True
        if (
            isinstance(sub, ast.Return)
            and sub.value is not None
            and not (isinstance(sub.value, ast.Constant) and sub.value.value is None)
        ):
            return True
    return False


def _source_file(obj) -> str:
    try:
        return str(Path(inspect.getsourcefile(obj)).relative_to(ROOT))
    except (TypeError, ValueError):
        return "?"


def public_objects(methods: bool = False) -> list[tuple[str, object]]:
    """``(qualified name, object)`` of the public functions and classes (and methods)."""
    seen: dict[int, tuple[str, object]] = {}
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name, None)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not (getattr(obj, "__module__", "") or "").startswith("qftsynth"):
                continue
            seen.setdefault(id(obj), (f"{modname}.{name}", obj))
            if methods and inspect.isclass(obj):
                for mname, m in vars(obj).items():
                    if mname.startswith("_"):
                        continue
                    if isinstance(m, (staticmethod, classmethod)):
                        m = m.__func__
                    if inspect.isfunction(m):
                        seen.setdefault(id(m), (f"{modname}.{name}.{mname}", m))
    return sorted(seen.values(), key=lambda t: t[0])


def coverage(methods: bool = False) -> dict:
    """Counts and lists of the objects lacking a ``Parameters`` / ``Returns`` section."""
    rows = []
    for qual, obj in public_objects(methods):
        is_class = inspect.isclass(obj)
        params = _parameters(obj)
        needs_ret = not is_class and returns_value(obj)
        rows.append(
            {
                "name": qual,
                "file": _source_file(obj),
                "needs_parameters": bool(params),
                # a dataclass's fields are its constructor's parameters: an Attributes
                # section documents both
                "has_parameters": has_section(obj.__doc__, "Parameters")
                or (dataclasses.is_dataclass(obj) and has_section(obj.__doc__, "Attributes")),
                "needs_returns": needs_ret,
                "has_returns": has_section(obj.__doc__, "Returns", "Yields"),
            }
        )
    return {"rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--list", action="store_true", help="list what lacks a section")
    ap.add_argument("--methods", action="store_true", help="count public methods too")
    ap.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="FILE",
        help="leave out objects defined in FILE (repeatable), e.g. qftsynth/plants.py",
    )
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    rows = [r for r in coverage(args.methods)["rows"] if r["file"] not in args.exclude]
    need_p = [r for r in rows if r["needs_parameters"]]
    need_r = [r for r in rows if r["needs_returns"]]
    have_p = sum(r["has_parameters"] for r in need_p)
    have_r = sum(r["has_returns"] for r in need_r)
    print(f"public callables: {len(rows)}")
    print(f"Parameters: {have_p}/{len(need_p)} ({100 * have_p / max(len(need_p), 1):.0f} %)")
    print(f"Returns:    {have_r}/{len(need_r)} ({100 * have_r / max(len(need_r), 1):.0f} %)")
    if args.list:
        for r in rows:
            missing = [
                s
                for s, need, has in (
                    ("Parameters", r["needs_parameters"], r["has_parameters"]),
                    ("Returns", r["needs_returns"], r["has_returns"]),
                )
                if need and not has
            ]
            if missing:
                print(f"  {r['name']:<60} {r['file']:<40} {', '.join(missing)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

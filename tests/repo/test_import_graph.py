"""The package's import graph has no cycles.

Every ``import``/``from … import`` statement of ``qftsynth/**/*.py`` is read with :mod:`ast`,
at module level *and* inside functions (a function-level import hides a cycle from Python's
import machinery but not from a reader: the two modules still depend on each other).  Imports
under ``if TYPE_CHECKING:`` are left out, they never run.  An edge goes to the most specific
module named (``from qftsynth.gbt import model`` → ``qftsynth.gbt.model``); the implicit import
of a parent package's ``__init__`` is not an edge, otherwise every re-exporting ``__init__``
would close a cycle with its own submodules.  A string constant that names a module of the
package (``import_module("qftsynth.synth")`` in a lazy ``__getattr__``) is an edge too.

On the same graph, the layer rules (issue 26): the core never imports the telescope application
``qftsynth.gbt``; the checker ``qftsynth.check`` never imports ``synth``, ``viz`` or ``interop``
(its evaluation stays independent of the engine and of presentation); the engine
``qftsynth.synth`` never imports ``viz``, ``compare`` or ``cli``.  "Imports" is transitive: a
layer also breaks its rule through a module outside it (``check`` → ``design`` → ``viz``).  The
violations of today are listed with their reasons in ``*_DEBT`` and each is an
``xfail(strict=True)`` case: a new violation fails, and so does a listed one that is mended,
until its line is deleted.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "qftsynth"

# No cycle is tolerated, inside synth/ either.  The list stays (empty) so that a cycle that is
# ever accepted has to be named here with its reason.
ALLOWED_SYNTH_CYCLES: list[frozenset[str]] = []


def module_name(path: Path) -> str:
    """Dotted module name of a file of the package."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST):
    """Import nodes of a module, skipping ``if TYPE_CHECKING:`` bodies."""
    stack = [tree]
    while stack:
        node = stack.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                stack.extend(child.orelse)
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            stack.append(child)


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """``{module: {imported qftsynth modules}}`` over every ``.py`` file of ``package``."""
    files = {module_name(p): p for p in sorted(package.rglob("*.py"))}
    modules = set(files)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in files.items():
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in _imports(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    prefix = ".".join(base + ([node.module] if node.module else []))
                else:
                    prefix = node.module or ""
                # ``from pkg import sub`` imports the submodule ``pkg.sub`` if there is one
                targets = [
                    f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in modules else prefix
                    for a in node.names
                ]
            for t in targets:
                _add_edge(graph, modules, mod, t)
        # dynamic imports by name: a string constant (not a docstring) naming a module
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and node.value in modules
                and node.value not in docs
            ):
                _add_edge(graph, modules, mod, node.value)
    return graph


def _docstrings(tree: ast.AST) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc is not None:
                out.add(doc)
    return out


def _add_edge(graph: dict[str, set[str]], modules: set[str], mod: str, target: str) -> None:
    """``mod → target``, the target shortened to the most specific module of the package."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    if target and target != mod:
        graph[mod].add(target)


def strongly_connected(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def elementary_cycles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """Every elementary cycle, each listed once from its smallest module (small graphs only)."""
    cycles = []

    def walk(v: str, start: str, path: list[str]) -> None:
        for w in sorted(graph[v]):
            if w == start:
                cycles.append(tuple(path))
            elif w > start and w not in path:
                path.append(w)
                walk(w, start, path)
                path.pop()

    for start in sorted(graph):
        walk(start, start, [start])
    return cycles


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    """The package's graph, read once for the tests of this file (none changes it)."""
    return import_graph()


def test_graph_sees_function_level_and_dynamic_imports(graph):
    # function-level: compare reads the add-on registry and the report writer only when run
    assert "qftsynth._plugins" in graph["qftsynth.compare"]
    assert "qftsynth.viz.report" in graph["qftsynth.compare"]
    # by name: the lazy attributes of the top level
    assert "qftsynth.synth" in graph["qftsynth"]
    # relative ``from . import x`` of a submodule
    assert "qftsynth.gbt.model" in graph["qftsynth.gbt.cli"]
    # the cascade command's engine, imported inside the command
    assert "qftsynth.cascade.synth" in graph["qftsynth.cli.cascade"]


def test_esc_lives_in_the_telescope_application(graph):
    assert "qftsynth.gbt.esc" in graph and not any(m.startswith("qftsynth.esc") for m in graph)
    # the general library does not depend on the ESC: its command is an entry point of the
    # distribution (test_applications_plug_in_by_registry), no core module names it
    users = {m for m, deps in graph.items() if any(d.startswith("qftsynth.gbt.esc") for d in deps)}
    assert users and all(m.startswith("qftsynth.gbt.") for m in users), sorted(users)


def test_no_display_backend_is_chosen_on_import():
    """No module calls ``matplotlib.use`` or imports pyplot at module level (the backend is the
    caller's choice, e.g. ``MPLBACKEND=Agg`` in CI)."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "use"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "matplotlib"
            ):
                bad.append(f"{module_name(path)}:{node.lineno} matplotlib.use")
        for node in tree.body:
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [f"{node.module}.{a.name}" for a in node.names]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            if any(n.startswith("matplotlib.pyplot") for n in names):
                bad.append(f"{module_name(path)}:{node.lineno} module-level pyplot import")
    assert not bad, bad


def test_cycle_finder_on_a_toy_graph():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert strongly_connected(g) == [frozenset("abc")]
    assert elementary_cycles(g) == [("a", "b", "c")]


def _allowed(component: frozenset[str]) -> bool:
    # a subset of an allowed component: removing some of the synth cycles never fails the test
    return any(component <= allowed for allowed in ALLOWED_SYNTH_CYCLES)


def test_no_import_cycles_outside_synth(graph):
    bad = [sorted(c) for c in strongly_connected(graph) if not _allowed(c)]
    assert not bad, f"import cycles: {bad}"


def test_allowed_cycles_stay_inside_synth():
    for comp in ALLOWED_SYNTH_CYCLES:
        assert all(m.startswith("qftsynth.synth.") for m in comp), sorted(comp)


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


@dataclass(frozen=True)
class LayerRule:
    """The modules of a layer (``members``) never import, directly or through other modules,
    a module of the ``forbidden`` packages.  ``debt``: today's violations, ``{(importer,
    imported): reason}``, each the edge where a path from the layer enters a forbidden
    package."""

    name: str
    members: Callable[[str], bool]
    forbidden: tuple[str, ...]
    debt: dict[tuple[str, str], str] = field(default_factory=dict)

    def is_forbidden(self, module: str) -> bool:
        return any(_in(module, f) for f in self.forbidden)


def layer_crossings(
    graph: dict[str, set[str]], rule: LayerRule
) -> dict[tuple[str, str], tuple[str, ...]]:
    """``{(a, b): path}``: the edges ``a → b`` into a forbidden module ``b`` from a module ``a``
    that the layer reaches without passing through a forbidden module; ``path`` is one chain
    of imports from a member of the layer to ``a`` (``(a,)`` when ``a`` is a member)."""
    start = sorted(m for m in graph if rule.members(m) and not rule.is_forbidden(m))
    came_from: dict[str, str | None] = dict.fromkeys(start)
    queue = list(start)
    while queue:  # breadth first: the shortest chain is the one reported
        v = queue.pop(0)
        for w in sorted(graph[v]):
            if w not in came_from and not rule.is_forbidden(w):
                came_from[w] = v
                queue.append(w)
    out = {}
    for a in sorted(came_from):
        for b in sorted(graph[a]):
            if rule.is_forbidden(b):
                path = [a]
                while came_from[path[-1]] is not None:
                    path.append(came_from[path[-1]])
                out[(a, b)] = tuple(reversed(path))
    return out


CORE_DEBT: dict[tuple[str, str], str] = {}
CHECK_DEBT: dict[tuple[str, str], str] = {}
SYNTH_DEBT: dict[tuple[str, str], str] = {}

LAYER_RULES = (
    LayerRule(
        "core-never-imports-gbt", lambda m: not _in(m, "qftsynth.gbt"), ("qftsynth.gbt",), CORE_DEBT
    ),
    LayerRule(
        "check-never-imports-synth-viz-interop",
        lambda m: _in(m, "qftsynth.check"),
        ("qftsynth.synth", "qftsynth.viz", "qftsynth.interop"),
        CHECK_DEBT,
    ),
    LayerRule(
        "synth-never-imports-viz-compare-cli",
        lambda m: _in(m, "qftsynth.synth"),
        ("qftsynth.viz", "qftsynth.compare", "qftsynth.cli"),
        SYNTH_DEBT,
    ),
)


def test_layer_crossings_on_a_toy_graph():
    # L.a imports F directly; L.b reaches F.x through the outside module m; F.x → L.a is not
    # followed (the path entered F already); n → F is not reached from the layer
    g = {
        "L.a": {"F"},
        "L.b": {"m"},
        "m": {"F.x", "o"},
        "o": set(),
        "F": set(),
        "F.x": {"L.a"},
        "n": {"F"},
    }
    rule = LayerRule("toy", lambda m: _in(m, "L"), ("F",))
    assert layer_crossings(g, rule) == {("L.a", "F"): ("L.a",), ("m", "F.x"): ("L.b", "m")}


def test_layer_rules_see_function_level_imports(graph):
    # viz.notebook.register imports the checker's Certificate inside the function only: a rule
    # that forbade viz → check would see it
    rule = LayerRule(
        "toy: viz never imports check", lambda m: _in(m, "qftsynth.viz"), ("qftsynth.check",)
    )
    assert ("qftsynth.viz.notebook", "qftsynth.check") in layer_crossings(graph, rule)


def test_applications_plug_in_by_registry():
    """The telescope's subcommands and compare add-on reach the core through the installed
    distribution's entry points (the core's import graph never names them)."""
    from qftsynth._plugins import COMMANDS, COMPARE_ADDONS, registered
    from qftsynth.cli.main import build_parser
    from qftsynth.compare import default_addons

    names = {m.__name__ for m in registered(COMMANDS)}
    assert {"qftsynth.gbt.cli", "qftsynth.gbt.esc.cli"} <= names
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    # the gbt module contributes ``qftsynth model gbt``
    assert {"model", "esc", "synth", "check", "compare"} <= set(sub.choices)
    assert any(type(a).__name__ == "GbtSimulations" for a in default_addons())
    assert registered(COMPARE_ADDONS)


@pytest.mark.parametrize("rule", LAYER_RULES, ids=lambda r: r.name)
def test_layer_rule_has_no_violation_beyond_the_listed_debt(graph, rule):
    found = layer_crossings(graph, rule)
    new = [
        f"{a} -> {b} (via {' -> '.join(path)})"
        for (a, b), path in found.items()
        if (a, b) not in rule.debt
    ]
    assert not new, f"{rule.name}: " + "; ".join(new)


@pytest.mark.parametrize(
    "rule, edge",
    [
        pytest.param(
            rule,
            edge,
            id=f"{rule.name}:{edge[0]}>{edge[1]}",
            marks=pytest.mark.xfail(strict=True, reason=reason),
        )
        for rule in LAYER_RULES
        for edge, reason in rule.debt.items()
    ],
)
def test_listed_layer_debt(graph, rule, edge):
    """One case per listed violation: xfail while it stands, a failure (XPASS, strict) once it
    is mended — then delete its line from the rule's debt."""
    assert edge not in layer_crossings(graph, rule)


if __name__ == "__main__":  # pragma: no cover - a report for humans
    g = import_graph()
    comps = strongly_connected(g)
    cyc = elementary_cycles(g)
    print(
        f"{len(g)} modules, {sum(map(len, g.values()))} edges, "
        f"{len(comps)} cyclic components, {len(cyc)} elementary cycles"
    )
    for c in comps:
        print("  component:", " ".join(sorted(c)))
    for c in cyc:
        print("  cycle:", " -> ".join(c + (c[0],)))
    for rule in LAYER_RULES:
        for (a, b), path in layer_crossings(g, rule).items():
            print(
                f"  {rule.name}: {a} -> {b}  (via {' -> '.join(path)})"
                + ("  [listed]" if (a, b) in rule.debt else "")
            )

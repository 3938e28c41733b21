"""The documentation: it builds with no warning, and its problem-file reference is the schema.

The build is the one command of the docs (``python -m sphinx -W --keep-going -b html docs
docs/_build/html``), run here into a temporary folder so a test run leaves no build behind.
"""

from __future__ import annotations

import copy
import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from qftsynth.errors import InputError
from qftsynth.parsing import check_schema
from qftsynth.problem import problem_from_dict
from qftsynth.schema import PROBLEM_SCHEMA, Table, iter_fields

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
STARTER = ROOT / "qftsynth" / "data" / "starters" / "qft.toml"


def _gen_module():
    spec = importlib.util.spec_from_file_location("_gen_reference", DOCS / "_gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _reference_keys(markdown: str) -> list[str]:
    """Dotted keys of the reference's table rows (first column, ``key[]`` for arrays)."""
    keys = re.findall(r"^\| `([^`]+)` \|", markdown, flags=re.MULTILINE)
    return [k.removesuffix("[]") for k in keys]


@pytest.mark.slow
def test_docs_build_without_warnings(tmp_path):
    import myst_parser  # noqa: F401 - both are in the test extra: a missing one fails
    import sphinx  # noqa: F401

    out = tmp_path / "html"
    cmd = [
        sys.executable,
        "-m",
        "sphinx",
        "-W",
        "--keep-going",
        "-b",
        "html",
        "-d",
        str(tmp_path / "doctrees"),
        str(DOCS),
        str(out),
    ]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"docs build failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    assert "WARNING" not in proc.stderr, proc.stderr[-6000:]
    for page in (
        "index",
        "getting-started/tutorial",
        "reference/problem-file",
        "reference/design-file",
        "reference/api",
        "theory/qft-bounds",
    ):
        assert (out / f"{page}.html").is_file(), page
    # the generated page on disk is the one rendered from the current schema
    generated = (DOCS / "reference" / "problem-file.md").read_text(encoding="utf-8")
    assert generated == _gen_module().render()
    # autodoc really imported the modules (a failed import is only a warning without -W)
    api = (out / "reference" / "api.html").read_text(encoding="utf-8")
    assert "qftsynth.check.check_design" in api and "qftsynth.synth.synthesize" in api


def test_reference_lists_exactly_the_schema_keys():
    keys = _reference_keys(_gen_module().render())
    schema_keys = [k for k, _ in iter_fields(PROBLEM_SCHEMA)]
    assert len(keys) == len(set(keys)), "a key is listed twice"
    assert set(keys) == set(schema_keys)


def test_reference_shows_type_required_default_and_meaning():
    text = _gen_module().render()
    rows = {
        m.group(1).removesuffix("[]"): [c.strip() for c in m.group(2).split(" | ")]
        for m in re.finditer(r"^\| `([^`]+)` \| (.*) \|$", text, flags=re.MULTILINE)
    }
    for key, item in iter_fields(PROBLEM_SCHEMA):
        types, required, default, meaning = rows[key][:4]
        assert types, key
        assert required == ("yes" if item.required else "no"), key
        assert meaning, key
        if not isinstance(item, Table) and item.default is not None:
            assert str(item.default).lower() in default.lower(), key
    # the example at the end is a valid problem file
    example = text.split("```toml\n", 1)[1].split("```", 1)[0]
    problem_from_dict(tomllib.loads(example))


def _tables(data: dict, table: Table, prefix: str = ""):
    """(path, mapping, Table) of every closed-key table present in a valid problem mapping."""
    yield prefix, data, table
    for name, item in table.fields.items():
        if isinstance(item, Table) and not item.open_keys and name in data:
            sub = data[name]
            key = f"{prefix}.{name}" if prefix else name
            for i, elem in enumerate(sub if item.array else [sub]):
                yield from _tables(elem, item, f"{key}[{i}]" if item.array else key)


def test_validator_rejects_every_key_absent_from_the_schema():
    base = tomllib.loads(STARTER.read_text(encoding="utf-8"))
    base.setdefault(
        "eso",
        {
            "order": 2,
            "b0": 1.0,
            "omega0": 10.0,
            "spec": [{"kind": "eso_sensitivity", "bound": 2.0}],
        },
    )
    check_schema(base, PROBLEM_SCHEMA, "")  # the starting point passes the generic pass
    seen = 0
    for path, _, _ in list(_tables(base, PROBLEM_SCHEMA)):
        data = copy.deepcopy(base)
        target = data
        for part in filter(None, re.split(r"\.", path)):
            name, _, index = part.partition("[")
            target = target[name]
            if index:
                target = target[int(index.rstrip("]"))]
        target["not_in_schema"] = 1
        with pytest.raises(InputError) as err:
            check_schema(data, PROBLEM_SCHEMA, "")
        assert err.value.key.endswith("not_in_schema"), (path, err.value.key)
        seen += 1
    assert seen >= 6  # top level, plant, frequencies, spec[i], controller, objective, solver...


def test_validator_accepts_every_top_level_key_of_the_schema():
    # each optional top-level table the schema documents is accepted by the generic pass
    base = tomllib.loads(STARTER.read_text(encoding="utf-8"))
    extra = {
        "prefilter": {"structure": "1/(s/w + 1)", "params": {"w": [1, 10]}},
        "check": {"plants": 10, "seed": 3, "refine": False},
        "description": "x",
    }
    for key, value in extra.items():
        data = copy.deepcopy(base)
        data[key] = value
        assert key in PROBLEM_SCHEMA.fields
        check_schema(data, PROBLEM_SCHEMA, "")

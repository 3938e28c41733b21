"""Generate ``docs/reference/problem-file.md`` from :data:`qftsynth.schema.PROBLEM_SCHEMA`.

Called by ``docs/conf.py`` at every build, so the reference is always the schema the validator
checks against; the generated page is not committed.  Run by hand with
``python docs/_gen_reference.py [OUT]`` to look at it.

Every key of the schema gets one row: dotted key, accepted TOML types, required or not, the
default, the meaning and an example.  The keys are written as ``` `dotted.key` ``` in the first
column of each table, a form ``tests/repo/test_docs.py`` parses back to compare with the schema.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "reference" / "problem-file.md"

_HEADER = """\
# Problem-file reference (`qftsynth-problem/1`)

```{{note}}
This page is generated at build time from `qftsynth.schema.PROBLEM_SCHEMA`, the object the
validator in `qftsynth.parsing` checks every file against, so it lists exactly the keys a
problem file may contain.  Do not edit it by hand: edit the schema.
```

A problem file is a [TOML](https://toml.io) document with `format = "qftsynth-problem/1"`.
Transfer functions are expressions in `s` (see {{doc}}`/howto/python-api` and
`qftsynth.expr`), frequencies are in rad/s, magnitudes are absolute (not dB) unless a key says
otherwise.  A key not listed here is rejected with exit code 2 and a one-line message naming the
file and the dotted key; so is a wrong type or a missing required key.

A cascade (two-loop) problem is a file with `format = "qftsynth-cascade/1"`, a `name`, an
optional `description` and two tables, `[inner]` and `[outer]`, each holding the keys below
(without `format` and `name`); see {{doc}}`/howto/cascade`.

Reading the tables: `key[]` marks an array of tables (`[[key]]` in TOML, repeatable); a key of
type *user names* is a table whose keys you choose (parameter names) with the value types shown.

{toc}

## A complete example

```toml
{example}
```
"""


def _fmt_default(value: object) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value}`"


def _cell(text: str) -> str:
    # a literal | would split the Markdown table cell
    return text.replace("|", "\\|").replace("\n", " ")


def _types(item) -> str:
    from qftsynth.schema import Table

    if isinstance(item, Table):
        if item.open_keys:
            return "table of user names → " + " or ".join(item.value_types)
        return " ".join(item.types)
    return " or ".join(item.types)


def _rows(table, prefix: str):
    """Rows of the table's own keys (not of its sub-tables), in schema order."""
    from qftsynth.schema import Table

    for name, item in table.fields.items():
        key = f"{prefix}.{name}" if prefix else name
        shown = key + ("[]" if isinstance(item, Table) and item.array else "")
        if isinstance(item, Table):
            example = ""
            default = "—"
        else:
            example = f"`{item.example}`" if item.example else ""
            default = _fmt_default(item.default)
        yield (
            f"`{shown}`",
            _types(item),
            "yes" if item.required else "no",
            default,
            _cell(item.doc),
            _cell(example),
        )


def _sections(table, prefix: str, title: str, depth: int):
    """Markdown sections: one per (sub-)table with fields, depth first."""
    from qftsynth.schema import Table

    lines: list[str] = []
    heading = "#" * min(depth, 4)
    lines.append(f"{heading} {title}")
    lines.append("")
    lines.append(_cell(table.doc))
    lines.append("")
    if table.open_keys:
        lines.append(f"Keys are names you choose; each value is {' or '.join(table.value_types)}.")
        lines.append("")
        return lines
    lines.append("| key | type | required | default | meaning | example |")
    lines.append("|---|---|---|---|---|---|")
    for row in _rows(table, prefix):
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    for name, item in table.fields.items():
        # open-key tables (parameter names) are fully described by their row above
        if isinstance(item, Table) and not item.open_keys:
            key = f"{prefix}.{name}" if prefix else name
            toml = f"[[{key}]]" if item.array else f"[{key}]"
            lines.extend(_sections(item, key, f"`{toml}`", depth + 1))
    return lines


def _example() -> str:
    """A real, valid file: the qft starter shipped with the package (comments stripped)."""
    from importlib import resources

    try:
        text = (resources.files("qftsynth") / "data" / "starters" / "qft.toml").read_text(
            encoding="utf-8"
        )
    except FileNotFoundError:  # starters not installed: fall back to a minimal file
        return 'format = "qftsynth-problem/1"\nname = "example"'
    body = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    return "\n".join(body)


def _blocks() -> list[str]:
    """The named blocks of structure expressions with their definitions, from the parser's own
    table (so the page cannot disagree with what is parsed)."""
    from qftsynth.expr import BLOCKS

    lines = [
        "",
        "## Named blocks",
        "",
        "Structure expressions (controller, prefilter, feed-forward) may call these; each "
        "call is replaced by its definition when the file is read.",
        "",
        "| block | definition |",
        "|---|---|",
    ]
    for name, (args, definition) in BLOCKS.items():
        lines.append(f"| {name}({', '.join(args)}) | `{definition}` |")
    return lines


def render() -> str:
    """Return the Markdown of the problem-file reference."""
    from qftsynth.schema import PROBLEM_SCHEMA

    body = _sections(PROBLEM_SCHEMA, "", "Top level", 2) + _blocks()
    return _HEADER.format(toc="\n".join(body).rstrip(), example=_example()) + "\n"


def write(out: Path = DEFAULT_OUT) -> Path:
    """Write the reference to ``out`` only if it changed (keeps Sphinx's incremental build)."""
    out = Path(out)
    text = render()
    if out.exists() and out.read_text(encoding="utf-8") == text:
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return out


if __name__ == "__main__":
    print(write(Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_OUT))

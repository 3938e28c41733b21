"""The generic pass: every key of a problem file against :data:`qftsynth.schema.PROBLEM_SCHEMA`
(known, of its TOML type, present when required), before any table is parsed."""

from __future__ import annotations

from .._validate import unknown_key
from ..errors import InputError
from ..schema import Table
from ..specs import spec_kind_keys
from ._values import type_name

__all__ = [
    "check_schema",
]


def _type_ok(value: object, types: tuple[str, ...]) -> bool:
    """Whether ``value`` is of one of the schema's ``types`` (their names in the schema)."""
    for t in types:
        if t == "string" and isinstance(value, str):
            return True
        if t == "number" and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if t == "integer" and isinstance(value, int) and not isinstance(value, bool):
            return True
        if t == "boolean" and isinstance(value, bool):
            return True
        if t == "table" and isinstance(value, dict):
            return True
        if t == "[lo, hi]" and isinstance(value, list) and len(value) == 2:
            return True
        if t == "array of numbers" and isinstance(value, list):
            return True
        if t == "array of strings" and isinstance(value, list):
            return True
        if t == "array" and isinstance(value, list):
            return True
    return False


def check_schema(data: object, table: Table, prefix: str) -> None:
    """The generic pass: ``data`` against the schema ``table``, recursively.

    Parameters
    ----------
    data : object
        The parsed TOML (or a table inside it).
    table : Table
        Its schema (:data:`qftsynth.schema.PROBLEM_SCHEMA` at the top).
    prefix : str
        The dotted key of ``data`` ('' at the top), for the messages.

    Raises
    ------
    InputError
        At the first unknown key (with a near name, and the keys of the spec's own kind inside
        a ``[[spec]]``), key of the wrong TOML type, or missing required key.
    """

    def key(k: str) -> str:
        return f"{prefix}.{k}" if prefix else k

    if not isinstance(data, dict):
        raise InputError(f"must be a table, got {type_name(data)}", key=prefix or None)
    if table.open_keys:
        for k, v in data.items():
            if not _type_ok(v, table.value_types):
                raise InputError(
                    f"must be {' or '.join(table.value_types)}, got {type_name(v)}", key=key(k)
                )
        return
    kind_keys = (
        spec_kind_keys(data["kind"])
        if prefix.startswith("spec[") and isinstance(data.get("kind"), str)
        else None
    )
    for k, v in data.items():
        if k not in table.fields:
            if kind_keys is not None:
                # a spec's own kind's keys, not the 28 of every kind
                raise InputError(
                    unknown_key(k, kind_keys, lead=f"unknown key for kind {data['kind']}"),
                    key=key(k),
                )
            raise InputError(unknown_key(k, table.fields), key=key(k))
        item = table.fields[k]
        if isinstance(item, Table):
            if item.array:
                if not isinstance(v, list):
                    raise InputError(
                        f"must be an array of tables ([[{key(k)}]]), got {type_name(v)}", key=key(k)
                    )
                for i, sub in enumerate(v):
                    check_schema(sub, item, f"{key(k)}[{i}]")
            else:
                check_schema(v, item, key(k))
        elif not _type_ok(v, item.types):
            raise InputError(f"must be {' or '.join(item.types)}, got {type_name(v)}", key=key(k))
    for k, item in table.fields.items():
        if item.required and k not in data:
            raise InputError("missing required key", key=key(k))

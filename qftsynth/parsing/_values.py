"""The value checks every table's parser uses: a finite number, an integer, how a message names
a TOML type, and the two ways an error of a parser gets its table's key (:func:`keyed`,
:func:`parsed`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from ..errors import InputError

__all__ = [
    "type_name",
    "keyed",
    "parsed",
    "checked_number",
    "is_integer",
]

_T = TypeVar("_T")


def type_name(v: object) -> str:
    """How a message names the TOML type of ``v`` ("a number", "a table", ...).

    Parameters
    ----------
    v : object

    Returns
    -------
    str
    """
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return type(v).__name__


def keyed(prefix: str, fn: Callable[..., _T], *args: Any, **kwargs: Any) -> _T:
    """``fn(*args, **kwargs)``, with ``prefix`` put before the key of an InputError it raises.

    Parameters
    ----------
    prefix : str
        The dotted key of the table that ``fn`` reads (``"plant"``, ``"spec[2]"``).
    fn : callable
        A parser or check that names keys relative to its table.
    *args, **kwargs
        Passed on to ``fn``.

    Returns
    -------
    object
        What ``fn`` returns.

    Raises
    ------
    InputError
        ``fn``'s, located at ``prefix.key``.
    """
    try:
        return fn(*args, **kwargs)
    except InputError as err:
        raise err.located(key_prefix=prefix) from None


def parsed(key: str, build: Callable[[], _T]) -> _T:
    """``build()``, with ``key`` given to an InputError of it that names no key.

    Unlike :func:`keyed`, an error that names its own key keeps it as it is (a builder such as
    :meth:`~qftsynth.plants.PlantSet.from_expression` already names ``params.k``, say).

    Parameters
    ----------
    key : str
        The key the built value comes from (``"expr"``).
    build : callable
        Takes no argument.

    Returns
    -------
    object
        What ``build`` returns.
    """
    try:
        return build()
    except InputError as err:
        if err.key is None:
            raise err.located(key_prefix=key) from None
        raise


def checked_number(v: object, key: str, *, positive: bool = False) -> float:
    """``v`` as a finite float (numpy scalars accepted, booleans not).

    Parameters
    ----------
    v : object
    key : str
        The key to name in the error.
    positive : bool, optional
        Also require ``v > 0``.

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a number, not finite, or not positive when ``positive``.
    """
    if isinstance(v, (np.integer, np.floating)):
        v = float(v)  # numpy scalars come with problems built in Python
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"must be a number, got {type_name(v)}", key=key)
    f = float(v)
    if not math.isfinite(f):
        raise InputError(f"{v} is not finite", key=key)
    if positive and f <= 0:
        raise InputError(f"must be positive, got {v}", key=key)
    return f


def is_integer(v: object) -> bool:
    """Whether ``v`` is an integer (Python or numpy), not a bool.

    Parameters
    ----------
    v : object

    Returns
    -------
    bool
    """
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

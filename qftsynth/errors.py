"""Error hierarchy shared by every qftsynth entry point.

The CLI maps these to exit codes: :class:`InputError` → 2, :class:`InfeasibleError` → 1,
:class:`SolverError` (and its :class:`NotFoundError`) → 3.  Input errors subclass
:class:`ValueError` (or :class:`TypeError`) so that callers of the Python API can catch them with
the built-in types.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = [
    "QftsynthError",
    "InputError",
    "InputTypeError",
    "ExpressionError",
    "InfeasibleError",
    "SolverError",
    "NotFoundError",
    "NotFoundReport",
    "ExchangeReport",
]


class QftsynthError(Exception):
    """Base class of every error qftsynth raises on purpose."""

    exit_code = 4


class InputError(QftsynthError, ValueError):
    """Bad input: a file, key or value that cannot be used.

    Parameters
    ----------
    reason : str
        What is wrong, in words a user can act on.
    file : str, optional
        The file the value came from.
    key : str, optional
        Dotted key path inside the file (``plant.params.k``, ``spec[2].bound``).
    """

    exit_code = 2

    def __init__(self, reason: str, *, file: str | None = None, key: str | None = None):
        self.reason = reason
        self.file = file
        self.key = key
        super().__init__(self._format())

    def _format(self) -> str:
        parts = [p for p in (self.file, self.key) if p]
        return ": ".join([*parts, self.reason])

    def located(self, *, file: str | None = None, key_prefix: str | None = None) -> InputError:
        """Return a copy of this error with the file and/or a key prefix filled in.

        Parameters
        ----------
        file : str, optional
            The file, when this error has none yet.
        key_prefix : str, optional
            Prepended to the key (``outer`` + ``spec[0]`` → ``outer.spec[0]``).

        Returns
        -------
        InputError
            A new error of the same class.
        """
        key = self.key
        if key_prefix:
            key = f"{key_prefix}.{key}" if key else key_prefix
        err = type(self).__new__(type(self))
        err.__dict__.update(self.__dict__)
        err.file = self.file or file
        err.key = key
        Exception.__init__(err, err._format())
        return err


class InputTypeError(InputError, TypeError):
    """Bad input whose problem is its type (a string where a number belongs, ...).

    Parameters
    ----------
    reason : str
        What is wrong, in words a user can act on.
    file : str, optional
        The file the value came from.
    key : str, optional
        Dotted key path inside the file.
    """


class ExpressionError(InputError):
    """An expression that cannot be parsed or evaluated.

    Parameters
    ----------
    reason : str
        What is wrong.
    text : str
        The whole expression.
    position : int
        0-based character offset of the offending token.
    """

    def __init__(
        self,
        reason: str,
        text: str = "",
        position: int | None = None,
        *,
        file: str | None = None,
        key: str | None = None,
    ):
        self.text = text
        self.position = position
        if position is not None and text:
            reason = f"{reason} at position {position} in {text!r}"
        elif text:
            reason = f"{reason} in {text!r}"
        super().__init__(reason, file=file, key=key)


class InfeasibleError(QftsynthError):
    """No design of the stated structure meets the specifications.

    Parameters
    ----------
    message : str
        The verdict in words (which spec, which frequency).
    diagnosis : object, optional
        The proof or diagnosis (e.g. an :class:`~qftsynth.synth.proof.InfeasibilityProof`).

    Attributes
    ----------
    diagnosis : object
        Which spec binds, at which frequency, and by how much (see ``qftsynth.synth``).
    """

    exit_code = 1

    def __init__(self, message: str, diagnosis: object | None = None):
        self.diagnosis = diagnosis
        super().__init__(message)


class SolverError(QftsynthError):
    """A numerical solver failed or ran out of time.

    Parameters
    ----------
    message : str
        What failed.
    tried : list of str, optional
        What was attempted.
    best : object, optional
        The best candidate reached.

    Attributes
    ----------
    tried : list[str]
        What was attempted, for the user.
    best : object
        The best candidate reached, if any (status ``failed``).
    """

    exit_code = 3

    def __init__(self, message: str, tried: list[str] | None = None, best: object | None = None):
        self.tried = list(tried or [])
        self.best = best
        super().__init__(message)


@dataclass(frozen=True)
class ExchangeReport:
    """What the exchange multi-start of a SISO synthesis adds to its :class:`NotFoundReport`
    (:func:`qftsynth.synth.run_synthesis`).

    Every field is written to the JSON, ``None`` as ``null``: the report says that there was
    no bound or no closest point, not nothing about them.

    Attributes
    ----------
    reasons : dict[str, int]
        How many attempts ended for each reason.
    two_dof : bool
        Whether the problem has a prefilter: the closest point's rows then treat tracking as
        the prefilter-free spread condition.
    lower_bound : dict or None
        The branch-and-bound lower bound (:meth:`~qftsynth.synth.lowerbound.LowerBound.
        to_json`), None when none was computed.
    closest : dict or None
        The closest point's diagnosis on the final design set (best parameters, the binding
        spec and each spec's excess in dB, :class:`~qftsynth.synth.diagnosis.Diagnosis`).
    budget_s : float or None
        The time limit of the search, in seconds.
    """

    reasons: dict[str, int] = field(default_factory=dict)
    two_dof: bool = False
    lower_bound: dict | None = None
    closest: dict | None = None
    budget_s: float | None = None

    def to_json(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class NotFoundReport:
    """What a search that found no certified design tried: the ``report`` of a
    :class:`NotFoundError`, written by the CLI (``--json``, ``not_found.json``).

    The fields every search kind shares are typed; a field left ``None`` is not in the JSON
    (a kind that has no exchange rounds, say, does not report a count of them).  What only
    one kind has is in ``exchange`` (the SISO multi-start) or ``extra`` (keys written as
    given: a cascade's ``loop`` and ``procedure``, an order search's ``order_search``, the
    MIMO methods' ``attempts`` list of loop orders, ``order_source``, ``polish``, ``joint``,
    ``sequential``).

    Attributes
    ----------
    reason : str or None
        The closest attempt's reason, when the report states it (the SISO multi-start).
    stopped_by : str or None
        What ended the search, in words ("the time limit", "the scan", ...).
    attempts : int or None
        The attempts made (exchange attempts, candidate orders, outer-loop syntheses).
    rounds, checks : int or None
        Exchange rounds and checker runs.
    elapsed_s : float or None
        Time used, in seconds.
    diagnosis : dict or None
        The closest point's diagnosis (e.g. an ESO stage's), as JSON.
    exchange : ExchangeReport or None
        The SISO multi-start's own part.
    extra : dict
        Kind-specific entries; none may have the key of a field that is set (the MIMO
        methods' ``attempts``, a list of loop-order attempts, leaves the count unset).
    """

    reason: str | None = None
    stopped_by: str | None = None
    attempts: int | None = None
    rounds: int | None = None
    checks: int | None = None
    elapsed_s: float | None = None
    diagnosis: dict | None = None
    exchange: ExchangeReport | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        # one JSON object: an entry of extra and a field that is written may not share a key
        written = {
            f.name
            for f in fields(self)
            if f.name not in ("exchange", "extra") and getattr(self, f.name) is not None
        }
        if self.exchange is not None:
            written |= {f.name for f in fields(self.exchange)}
        clash = written & set(self.extra)
        if clash:
            raise ValueError(f"extra entries {sorted(clash)} are fields the report writes")

    @property
    def time_limited(self) -> bool:
        """Whether the time limit ended the search."""
        return self.stopped_by == "the time limit"

    @property
    def lower_bound(self) -> dict | None:
        """The exchange's branch-and-bound lower bound (JSON), None without one."""
        return None if self.exchange is None else self.exchange.lower_bound

    @property
    def closest(self) -> dict | None:
        """The exchange's closest point (JSON), None without one."""
        return None if self.exchange is None else self.exchange.closest

    @property
    def two_dof(self) -> bool:
        """Whether the exchange's closest point treats tracking as the spread condition."""
        return self.exchange is not None and self.exchange.two_dof

    def with_extra(self, **entries: Any) -> NotFoundReport:
        """This report with ``entries`` added to (or replacing those of) ``extra``."""
        return replace(self, extra={**self.extra, **entries})

    def to_json(self) -> dict:
        """The report as the CLI writes it: the typed fields that are set, the exchange's
        fields, then ``extra``."""
        out = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name not in ("exchange", "extra") and getattr(self, f.name) is not None
        }
        if self.exchange is not None:
            out.update(self.exchange.to_json())
        out.update(self.extra)
        return out


class NotFoundError(SolverError):
    """No certified design was found, and infeasibility is not proved either.

    The honest third verdict (``not_found``, exit 3): the search ran, said what it tried and
    why it stopped, and keeps its best candidate (status ``failed``), but nothing it saw proves
    that no design exists.

    Parameters
    ----------
    message : str
        The error's text.
    reason : str
        The true reason (default: ``message``).
    tried : list of str, optional
        What was attempted.
    best : object, optional
        The best candidate reached (status ``failed``).
    report : dict, optional
        What was tried, JSON-ready; a ``diagnosis`` with ``to_json`` is added to it.
    diagnosis : object, optional
        The closest point's description.

    Attributes
    ----------
    reason : str
        The true reason, e.g. "no controller found that stabilises all 244 design plants".
    report : NotFoundReport
        What was tried: starts, rounds, time, why the search stopped, the closest point.
    diagnosis : object
        The closest point's description (e.g. an ESO stage diagnosis), if any; its JSON is
        the report's ``diagnosis`` unless the report has one.
    """

    def __init__(
        self,
        message: str,
        *,
        reason: str = "",
        tried: list[str] | None = None,
        best: object | None = None,
        report: NotFoundReport | None = None,
        diagnosis: object | None = None,
    ):
        self.reason = reason or message
        self.report = report if report is not None else NotFoundReport()
        self.diagnosis = diagnosis
        if (
            diagnosis is not None
            and hasattr(diagnosis, "to_json")
            and self.report.diagnosis is None
        ):
            self.report = replace(self.report, diagnosis=diagnosis.to_json())
        super().__init__(message, tried=tried, best=best)

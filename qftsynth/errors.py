"""Error hierarchy shared by every qftsynth entry point.

The CLI maps these to exit codes: :class:`InputError` → 2, :class:`InfeasibleError` → 1,
:class:`SolverError` (and its :class:`NotFoundError`) → 3.  Input errors subclass
:class:`ValueError` (or :class:`TypeError`) so that callers of the Python API can catch them with
the built-in types.
"""

from __future__ import annotations

__all__ = [
    "QftsynthError",
    "InputError",
    "InputTypeError",
    "ExpressionError",
    "InfeasibleError",
    "SolverError",
    "NotFoundError",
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
    report : dict
        What was tried: starts, rounds, time, why the search stopped, the closest point.
    diagnosis : object
        The closest point's description (e.g. an ESO stage diagnosis), if any.
    """

    def __init__(
        self,
        message: str,
        *,
        reason: str = "",
        tried: list[str] | None = None,
        best: object | None = None,
        report: dict | None = None,
        diagnosis: object | None = None,
    ):
        self.reason = reason or message
        self.report = dict(report or {})
        self.diagnosis = diagnosis
        if diagnosis is not None and hasattr(diagnosis, "to_json"):
            self.report.setdefault("diagnosis", diagnosis.to_json())
        super().__init__(message, tried=tried, best=best)

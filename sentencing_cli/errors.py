"""Exceptions raised by the library.

Every error a user can cause is a :class:`SentencingError`; the CLI turns each into one line on
standard error and a non-zero exit code (see :mod:`sentencing_cli.cli`). Anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations


class SentencingError(Exception):
    """Base class of every error the CLI reports as one clean line."""

    exit_code: int = 1


class ConfigError(SentencingError, ValueError):
    """An engine configuration that makes no sense (for example ``mu <= 0``)."""

    exit_code = 2


class DataError(SentencingError, ValueError):
    """A case table, feature spec or state file that cannot be used."""


class StateError(DataError):
    """A state file that is malformed, of an unknown version, or does not fit the data."""


class DivergenceError(SentencingError, ArithmeticError):
    """The recursion produced a non-finite prediction or parameter.

    Attributes:
        case_index: 0-based index, within the replayed stream, of the case whose prediction or
            update was not finite.
        last_state: the engine state just before that case (every value finite).
    """

    exit_code = 3

    def __init__(self, message: str, case_index: int, last_state: object) -> None:
        super().__init__(message)
        self.case_index = case_index
        self.last_state = last_state


class OutputExistsError(SentencingError, FileExistsError):
    """An output would overwrite an existing file and ``--force`` was not given."""


class OutputLockedError(SentencingError):
    """Another command is writing the same output (its lock file names its pid and host)."""


class TheoremWarning(UserWarning):
    """Hyper-parameters outside the conditions of Theorem 1 of Liu, Zheng, Liu and Guo.

    The run goes on; the paper's convergence guarantee simply does not cover it.
    """

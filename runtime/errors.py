"""Errors varimo raises for bad input (NumPy only).

Every error for a file names the file, the 1-based line where it applies, and what was expected.
The CLI prints these without a traceback.
"""

from __future__ import annotations

__all__ = ["FormatError", "NumericalError", "SkeletonMismatchError", "VarimoError"]


class VarimoError(Exception):
    """Base class of the errors varimo raises for user input or numerical failures."""


class FormatError(VarimoError, ValueError):
    """A file that does not follow its format.

    Args:
        path: the file.
        line: 1-based line number, or None when the problem is not on one line.
        message: what was found and what was expected.
    """

    def __init__(self, path: object, line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class SkeletonMismatchError(VarimoError, ValueError):
    """Takes that should share one skeleton or frame rate do not."""


class NumericalError(VarimoError, RuntimeError):
    """A numerical failure (a Cholesky that fails even with jitter, NaN in an optimiser)."""

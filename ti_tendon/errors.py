"""Input errors: one base class, caught once by the command line.

Every mistake a user can make — a bad model file, an unavailable backend, a
wrong option, a study that cannot run on the given input — raises a subclass
of `InputError`.  ``str(err)`` is one line that names what is wrong; the CLI
prints it on stderr and exits with status 2, before any work is done and with
no traceback.  This module imports nothing from the package, so every layer
(model, solver, studies, CLI) can use it without import cycles.
"""
from __future__ import annotations


class InputError(Exception):
    """Bad input from the user: reported as one line, exit status 2."""


class ModelError(InputError, ValueError):
    """An invalid model description.  ``str(err)`` is one line naming the entry."""

    def __init__(self, message: str, source: str | None = None):
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)


class BackendError(InputError, RuntimeError):
    """The requested Taichi backend or precision cannot be used here."""


class UsageError(InputError):
    """A command-line mistake (an option, an output path)."""


class StudyError(InputError):
    """A study or inference run that cannot start on the given input."""

"""The errors a model core raises; the roots of :mod:`auvcosim.errors`.

They live here, in the package copied into every FMU, so that the cores need nothing from
outside it. :mod:`auvcosim.errors` re-exports them beside the rest of the hierarchy.
"""

from __future__ import annotations

__all__ = ["AuvcosimError", "InputError", "ParameterError", "StepError"]


class AuvcosimError(Exception):
    """Root of every error auvcosim raises on purpose (catch this to catch them all)."""


class InputError(AuvcosimError, ValueError):
    """Bad input: a parameter, setting, file or system description that cannot be used. The
    message names the file, component or parameter; the CLI prints it on one line, exit 2."""


class ParameterError(InputError):
    """A parameter value that a model cannot use (the message names the parameter)."""


class StepError(AuvcosimError, RuntimeError):
    """A communication step that cannot be taken (bad step size, non-finite input or state)."""

"""Every error auvcosim raises on purpose, under one root.

::

    AuvcosimError
    +-- InputError (ValueError)         bad input; the CLI prints one line and exits 2
    |   +-- ParameterError              a model parameter (model cores, FMUs)
    |   +-- SettingError                --set, --step, --parameter-set, a campaign key
    |   +-- SystemDescriptionError      an SSD, SSV or .ssp archive
    |   |   +-- FmuError                an FMU that cannot be used as described
    |   |       +-- FmuNotFoundError    ... or is not where the SSD says
    |   +-- BuildError                  an FMU source that cannot be built
    |   +-- PackError                   an archive that cannot be written as asked
    |   +-- WeightError                 a Lyapunov weight Q that is not positive definite
    |   +-- MissingExtraError           a command needs an optional extra that is not installed
    +-- StepError (RuntimeError)        a core refuses a communication step
    +-- FmuCallError (RuntimeError)     an FMI call failed while running
    +-- RunFailure (RuntimeError)       a run failed midway; ``.result`` keeps what it computed
    |   +-- RunInterrupted              ... stopped by SIGINT or SIGTERM (``.signal``)
    +-- LibcosimError (RuntimeError)    libcosim could not load or run an archive
    +-- OutputWriteError (OSError)      a result file could not be written (a full disk)

The model's own errors are defined in :mod:`auvcosim.model.errors` (that package is copied into
every FMU and imports nothing from outside it) and re-exported here.
"""

from __future__ import annotations

import math
from typing import Any

from .model.errors import AuvcosimError, InputError, ParameterError, StepError

__all__ = [
    "AuvcosimError",
    "InputError",
    "ParameterError",
    "StepError",
    "SettingError",
    "SystemDescriptionError",
    "FmuError",
    "FmuNotFoundError",
    "BuildError",
    "PackError",
    "WeightError",
    "MissingExtraError",
    "FmuCallError",
    "RunFailure",
    "RunInterrupted",
    "LibcosimError",
    "OutputWriteError",
    "one_line",
]


class SettingError(InputError):
    """A ``--set``, ``--step``, parameter-set or campaign entry that does not fit the system."""


class SystemDescriptionError(InputError):
    """A system description that cannot be used (names the file and the element)."""


class FmuError(SystemDescriptionError):
    """An FMU that cannot be used: not FMI 2.0, not matching the system description or the
    settings (names the component and the FMU file)."""


class FmuNotFoundError(FmuError):
    """A component's FMU file does not exist where the system description says."""


class BuildError(InputError):
    """An FMU that cannot be built; the message names the file."""


class PackError(InputError):
    """An archive that cannot be written as asked (bad paths, unwritable output)."""


class WeightError(InputError):
    """A Lyapunov weight ``Q`` that is not a finite, symmetric, positive definite matrix."""


class MissingExtraError(InputError):
    """A command needs an optional part of the package (``pip install 'auvcosim[EXTRA]'``)
    whose modules are not installed; the message names the extra."""


class FmuCallError(AuvcosimError, RuntimeError):
    """An FMI call that failed while running (names the FMU, the call, its time and log)."""


class RunFailure(AuvcosimError, RuntimeError):
    """A unit failed mid-run; ``result`` (a :class:`~auvcosim.cosim.algorithm.CosimResult`)
    holds everything computed up to ``time``."""

    def __init__(self, message: str, unit: str, time: float, result: Any):
        super().__init__(message)
        self.unit = unit
        self.time = time
        self.result = result


class RunInterrupted(RunFailure):
    """A run stopped by SIGINT or SIGTERM (``signal``); ``result`` holds what it computed. Not a
    failure of any unit."""

    def __init__(self, message: str, signal: int, result: Any):
        super().__init__(message, "interrupted", math.nan, result)
        self.signal = signal


class LibcosimError(AuvcosimError, RuntimeError):
    """libcosim could not load or run an archive."""


class OutputWriteError(AuvcosimError, OSError):
    """A result file that could not be written while the run went on (a full disk, a file size
    limit); ``path`` is the target."""

    def __init__(self, path: Any, strerror: str):
        super().__init__(f"cannot write {path}: {strerror}")
        self.path = path
        self.reason = strerror


def one_line(text: str) -> str:
    """``text`` on one line: line breaks and other control characters escaped (every message
    auvcosim prints is one line, whatever a file or component name holds)."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in text)

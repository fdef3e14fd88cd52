"""Error types. Every bad input raises an :class:`InputError` whose message names the file,
component or parameter; the CLI turns it into a one-line message and exit code 2."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input: a parameter, setting, file or system description that cannot be used."""

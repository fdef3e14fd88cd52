"""``python -m auvcosim``: the command line."""

from .cli import console_main

console_main()

"""Which rows and columns of a run go into its result: ``--output-interval`` and
``--output-variables``, as fmpy's ``output_interval`` and ``output``.

:class:`OutputSelection` is a :class:`~auvcosim.cosim.sink.RowConsumer` in front of another
(a file writer, an in-memory recorder): it passes on ``time`` and the columns that match one
of the shell patterns (:func:`fnmatch.fnmatchcase` on ``component.variable``: ``plant.*``,
``supervisor.selected``, ``*.x_des``), and every ``every``-th row of the run, counted from its
first (``time = start + k * base_step``, ``k`` a multiple of ``every``). The run itself, and any
other consumer of its rows (the summary), sees every row and column.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from fnmatch import fnmatchcase
from typing import Any

import numpy as np

__all__ = ["OutputSelection", "matching", "unmatched"]


def matching(columns: Sequence[str], patterns: Iterable[str]) -> list[int]:
    """Indices of ``time`` (the first column) and of the columns matching any pattern (all of
    them when there is none), in the run's order."""
    pats = list(patterns)
    if not pats:
        return list(range(len(columns)))
    return [0] + [j for j, c in enumerate(columns)
                  if j > 0 and any(fnmatchcase(c, p) for p in pats)]


def unmatched(columns: Iterable[str], patterns: Iterable[str]) -> list[str]:
    """The patterns that match none of ``columns``."""
    cols = list(columns)
    return [p for p in patterns if not any(fnmatchcase(c, p) for c in cols)]


class OutputSelection:
    """Rows every ``every``-th point and the columns matching ``patterns``, to ``consumer``."""

    def __init__(self, consumer: Any, patterns: Iterable[str] = (), every: int = 1):
        if every < 1:
            raise ValueError(f"every {every}: expected a whole number >= 1")
        self.consumer, self.patterns, self.every = consumer, tuple(patterns), int(every)
        self._columns: list[int] = []
        self._k = 0  # the run's index of the next row

    def begin(self, columns: Sequence[str], n_rows: int) -> None:
        self._columns = matching(columns, self.patterns)
        self._k = 0
        self.consumer.begin([columns[j] for j in self._columns],
                            -(-n_rows // self.every) if n_rows > 0 else 0)

    def rows(self, block: np.ndarray) -> None:
        first = (-self._k) % self.every  # the block's first row whose index is a multiple
        self._k += len(block)
        picked = block[first::self.every]
        if len(picked):
            self.consumer.rows(picked[:, self._columns] if len(self._columns)
                               < block.shape[1] else picked)

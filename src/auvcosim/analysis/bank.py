"""Every candidate's cost and fictitious error over a run: what both reports plot and check.

:class:`BankRecorder` is a co-simulation observer (``observer(k, t, units)``) for the native
engine: at each point it reads the supervisor core's pending update
(:class:`~auvcosim.model.supervisor.PendingUpdate`), which holds the whole bank's costs.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["BankRecorder"]


class BankRecorder:
    """Co-simulation observer: every candidate's cost and fictitious error at each point.

    ``name`` is the supervisor's component. After the run, :meth:`arrays` gives ``J``, ``e2``,
    ``r2``, ``Ir`` (points x candidates), ``E_sel`` (the selected candidate's fictitious error,
    points x 4) and ``fresh`` (True at the supervisor's own communication points; between them
    the values are held).
    """

    def __init__(self, name: str):
        self.name = name
        self.rows: dict[str, list[np.ndarray]] = {k: [] for k in ("J", "E_sel", "e2", "r2", "Ir")}
        self.fresh: list[bool] = []
        self.core: Any = None

    def __call__(self, k: int, t: float, units: Mapping[str, Any]) -> None:
        core = units[self.name].core
        self.core = core
        p = core.pending
        self.fresh.append(p is not None)
        if p is None:  # supervisor between its communication points: values are held
            for v in self.rows.values():
                v.append(v[-1])
            return
        self.rows["J"].append(np.array(p.J, dtype=float))
        self.rows["E_sel"].append(np.array(p.E[p.selected], dtype=float))
        self.rows["e2"].append(np.array(p.e2, dtype=float))
        self.rows["r2"].append(np.array(p.r2, dtype=float))
        self.rows["Ir"].append(np.array(p.Ir, dtype=float))

    def arrays(self) -> dict[str, np.ndarray]:
        return {**{k: np.array(v) for k, v in self.rows.items()},
                "fresh": np.array(self.fresh, dtype=bool)}

"""Every candidate's cost and fictitious error over a run: what both reports plot and check.

:class:`BankRecorder` is a co-simulation observer (``observer(k, t, units)``) for the native
engine: at each point it reads the supervisor core's pending update
(:class:`~auvcosim.model.supervisor.PendingUpdate`), which holds the whole bank's costs.
:meth:`BankRecorder.history` gives them as a :class:`CostHistory` record,
:meth:`BankRecorder.arrays` as a dict of the same arrays.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["BankRecorder", "CostHistory"]


@dataclass(frozen=True)
class CostHistory:
    """The bank over a run, one row per recorded point (N points, n candidates).

    Attributes
    ----------
    J : ndarray, shape (N, n)
        Every candidate's cost ``J_i(t)`` of eq. 31 (the joint cost, whatever the selection).
    E_sel : ndarray, shape (N, 4)
        The fictitious error of the candidate in the loop (per DOF or continuous: of the
        parameters in the loop, not necessarily a bank row).
    e2, r2 : ndarray, shape (N, n)
        ``|e_i|^2`` and ``|r_i|^2`` at the point (the integrands of eq. 31).
    Ir : ndarray, shape (N, n)
        ``int |r_i|^2``.
    fresh : ndarray of bool, shape (N,)
        True at the supervisor's own communication points; between them the values are held.
    """

    J: np.ndarray
    E_sel: np.ndarray
    e2: np.ndarray
    r2: np.ndarray
    Ir: np.ndarray
    fresh: np.ndarray


class BankRecorder:
    """Co-simulation observer: every candidate's cost and fictitious error at each point.

    ``name`` is the supervisor's component. After the run, :meth:`arrays` gives ``J``, ``e2``,
    ``r2``, ``Ir`` (points x candidates), ``E_sel`` (the selected candidate's fictitious error,
    points x 4) and ``fresh`` (True at the supervisor's own communication points; between them
    the values are held).
    """

    def __init__(self, name: str) -> None:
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
        self.rows["E_sel"].append(np.array(p.E_loop, dtype=float))
        self.rows["e2"].append(np.array(p.e2, dtype=float))
        self.rows["r2"].append(np.array(p.r2, dtype=float))
        self.rows["Ir"].append(np.array(p.Ir, dtype=float))

    def arrays(self) -> dict[str, np.ndarray]:
        """``J``, ``E_sel``, ``e2``, ``r2``, ``Ir`` and ``fresh`` (see :class:`CostHistory`)."""
        return {**{k: np.array(v) for k, v in self.rows.items()},
                "fresh": np.array(self.fresh, dtype=bool)}

    def history(self) -> CostHistory:
        """The recorded arrays as a :class:`CostHistory` (new arrays on every call)."""
        return CostHistory(**self.arrays())

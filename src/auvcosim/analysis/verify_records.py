"""What ``auvcosim verify`` works on: the set-up, the simulated columns and the outcome.

:class:`Setup` holds what is known *before* simulating (the gains ``L1``, ``L2`` of eq. 19, the
true plant ``phi = (M11..D44)``, the disturbance ``T_E``, the Lyapunov weight ``Q`` and the
supervisor's settings); :class:`RunColumns` the simulated columns the sections of
:mod:`auvcosim.analysis.verify_sections` read (``t``, ``eta``, ``eta_d``, ``eta_dd``, the
reference ``eta_des`` and its derivatives, the force ``T``, the estimate ``phi_hat`` of the
candidate in the loop, the selected index and the bank's costs); :class:`Verification` what
:func:`auvcosim.analysis.verify.write_report` needs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.parameters import PARAMETER_ORDER
from ..model.variables import DOF
from .bank import BankRecorder, CostHistory

__all__ = [
    "EXIT_OK",
    "EXIT_FAILED",
    "Verification",
    "Components",
    "Setup",
    "RunColumns",
    "run_columns",
    "Simulation",
]

EXIT_OK = 0
EXIT_FAILED = 1


@dataclass
class Verification:
    """Everything :func:`write_report` needs: the JSON-ready report, arrays for the figures,
    the simulation result (``None`` if nothing was simulated) and the failures."""

    report: dict
    arrays: dict = field(default_factory=dict)
    result: object = None
    failures: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return EXIT_FAILED if self.failures else EXIT_OK


@dataclass(frozen=True)
class Components:
    """Names of the system's plant, supervisor and trajectory components."""

    plant: str
    supervisor: str
    trajectory: str


@dataclass(frozen=True)
class Setup:
    """The analysis' inputs, read from the system and the options before simulating.

    Attributes
    ----------
    components : Components
    overrides : mapping
        ``{component: {name: value}}`` as given (``--set``), passed on to the simulation.
    plant : dict
        The true plant ``M11..D44`` (``PARAMETER_ORDER``).
    t_e : ndarray, shape (4,)
        The constant disturbance ``T_E``.
    lambda1, lambda2 : float
        ``L1``, ``L2`` of eq. 19.
    Q : ndarray, shape (8, 8)
        The Lyapunov weight of eq. 27.
    supervisor : dict
        The supervisor's parameters (defaults with the settings applied).
    stop_time, tail_start : float or None
        As given (``None``: the SSD's stop time; the default tail rule).
    plant_inputs, trajectory, environment : dict
        The plant's parameters and unconnected inputs (``h_int``, ``vc_*``), the trajectory's
        and the Environment's parameters (``None``: no Environment).
    te_bound, current_bound : ndarray or None
        ``--te-bound`` (4,) and ``--current-bound`` (3,), as given.
    te_connected, current_connected : bool
        Whether the plant's ``TE*`` / ``vc_*`` inputs are driven by another component.
    """

    components: Components
    overrides: Mapping[str, Mapping[str, object]]
    plant: dict[str, float]
    t_e: np.ndarray
    lambda1: float
    lambda2: float
    Q: np.ndarray
    supervisor: dict[str, Any]
    stop_time: float | None = None
    tail_start: float | None = None
    plant_inputs: dict[str, Any] = field(default_factory=dict)
    trajectory: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] | None = None
    te_bound: np.ndarray | None = None
    current_bound: np.ndarray | None = None
    te_connected: bool = False
    current_connected: bool = False

    @property
    def phi(self) -> np.ndarray:
        """The true parameter vector ``phi`` (``PARAMETER_ORDER``)."""
        return np.array([self.plant[p] for p in PARAMETER_ORDER])

    def candidate_bounds(self) -> dict[str, list[Any]]:
        """``{parameter: [min, max]}``: the box the supervisor draws its candidates from."""
        sup = self.supervisor
        return {p: [sup[f"{p}_min"], sup[f"{p}_max"]] for p in PARAMETER_ORDER}

    def parameters_json(self) -> dict[str, Any]:
        """The report's ``parameters`` section."""
        return {
            "Lambda1": self.lambda1, "Lambda2": self.lambda2, "plant": self.plant,
            "T_E": self.t_e,
            "supervisor": {k: self.supervisor[k] for k in ("alpha", "rho", "hysteresis",
                                                           "n_candidates", "seed",
                                                           "bank_file")},
            "bounds": self.candidate_bounds(),
            "Q": self.Q,
        }


@dataclass(frozen=True)
class Simulation:
    """The closed-loop run: its result, the bank's recorder and why it failed (or ``None``)."""

    result: Any
    recorder: BankRecorder
    failure: str | None = None

    @property
    def failures(self) -> list[str]:
        return [] if self.failure is None else [f"the simulation failed: {self.failure}"]

    @property
    def analysable(self) -> bool:
        """At least 3 recorded points and a supervisor core seen by the recorder."""
        return len(self.result.data) >= 3 and self.recorder.core is not None

    def to_json(self) -> dict[str, Any]:
        """The report's ``simulation`` section."""
        r = self.result
        data = r.data
        return {
            "simulated": True, "engine": "native", "algorithm": r.algorithm,
            "steps": r.steps, "base_step": r.base_step, "complete": r.complete,
            "failure": self.failure,
            "final_time": float(data["time"][-1]) if len(data) else None,
            "wall_time_s": r.wall_time_s,
        }


@dataclass(frozen=True)
class RunColumns:
    """The simulated columns (N points) the data sections read.

    Attributes
    ----------
    t : ndarray, shape (N,)
    eta, eta_d, eta_dd : ndarray, shape (N, 4)
        Plant position, velocity and acceleration (the plant's output ``eta_dd``: the value
        with the force of the step before, ``eta_dd(t-)``).
    eta_des, eta_des_d, eta_des_dd : ndarray, shape (N, 4)
        The reference and its derivatives.
    T : ndarray, shape (N, 4)
        The force of the candidate in the loop.
    phi_hat : ndarray, shape (N, 8)
        Parameters of the candidate in the loop.
    selected : ndarray of int, shape (N,)
        The bank row in the loop (joint selection; -1 when no single row is).
    selected_dof : ndarray of int, shape (N, 4)
        Per DOF the bank row whose ``(M, D)`` is in the loop (-1: a continuous candidate).
    bank : ndarray, shape (n, 8)
        The candidates.
    costs : CostHistory
        Every candidate's cost (:class:`~auvcosim.analysis.bank.BankRecorder`).
    alpha, rho : float
        The supervisor's cost weights (eq. 31).
    """

    t: np.ndarray
    eta: np.ndarray
    eta_d: np.ndarray
    eta_dd: np.ndarray
    eta_des: np.ndarray
    eta_des_d: np.ndarray
    eta_des_dd: np.ndarray
    T: np.ndarray
    phi_hat: np.ndarray
    selected: np.ndarray
    selected_dof: np.ndarray
    bank: np.ndarray
    costs: CostHistory
    alpha: float
    rho: float

    @property
    def n_candidates(self) -> int:
        return len(self.bank)

    def switch_times(self) -> list[float]:
        """Times at which the candidate in the loop changes (its row in any DOF, or its
        parameters: a continuous candidate has no row)."""
        cols = np.column_stack([self.selected, self.selected_dof, self.phi_hat])
        return [float(self.t[k]) for k in np.nonzero(np.any(np.diff(cols, axis=0) != 0,
                                                            axis=1))[0] + 1]


def _cols(data: np.ndarray, comp: str, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([np.asarray(data[f"{comp}.{n}"], dtype=float) for n in names])


def run_columns(data: np.ndarray, components: Components, recorder: BankRecorder) -> RunColumns:
    """The :class:`RunColumns` of a result array and the recorder that watched the run."""
    pl, su, tr = components.plant, components.supervisor, components.trajectory
    core = recorder.core
    return RunColumns(
        t=np.asarray(data["time"], dtype=float),
        eta=_cols(data, pl, DOF),
        eta_d=_cols(data, pl, [f"{d}_dot" for d in DOF]),
        eta_dd=_cols(data, pl, [f"{d}_ddot" for d in DOF]),
        eta_des=_cols(data, tr, [f"{d}_des" for d in DOF]),
        eta_des_d=_cols(data, tr, [f"{d}_des_dot" for d in DOF]),
        eta_des_dd=_cols(data, tr, [f"{d}_des_ddot" for d in DOF]),
        T=_cols(data, su, [f"T{d}" for d in DOF]),
        phi_hat=_cols(data, su, [f"{p}_hat" for p in PARAMETER_ORDER]),
        selected=np.asarray(data[f"{su}.selected"]).astype(int),
        selected_dof=_cols(data, su, [f"selected_{d}" for d in DOF]).astype(int),
        bank=np.asarray(core.bank, dtype=float),
        costs=recorder.history(),
        alpha=float(core.alpha),
        rho=float(core.rho),
    )

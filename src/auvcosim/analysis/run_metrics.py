"""Metrics of one closed-loop run beyond the contract's summary, to compare controllers.

:func:`run_metrics` computes them from a result array, the components' FMU models and the
run's settings; a campaign computes them on its workers when its spec asks for
``analyses = ["study"]`` (:data:`ANALYSES`), and ``auvcosim study`` tables them. The
components are found by their models, never by their names. Per run:

* **Settle times** to 0.1 m, 1 cm and 1 mm: the first time after which the tracking error
  ``||eta_des - eta||`` (all four DOFs, psi in rad) stays below the threshold, to the end of
  the run (None: it does not). 1 mm is the criterion of "absolute convergence" of
  :func:`auvcosim.analysis.claims.convergence` (:data:`~auvcosim.analysis.claims.
  CONVERGENCE_THRESHOLD`), the same for every controller.
* **Control energy** ``int T_d^2 dt`` of the force the plant applied (``T*_applied``, clipped
  by the thruster limits), per DOF and summed over the four (``int |T|^2 dt``, the term that
  eq. 31 weighs by alpha; N^2 s and, for yaw, N^2 m^2 s). ``T*_applied`` at row k is the force
  the plant held over ``(t_{k-1}, t_k]``, so the integral of the piecewise-constant force is
  exactly ``sum_k T_k^2 (t_k - t_{k-1})``.
* **Peak applied force** per DOF, ``max |T*_applied|`` (the contract's ``peak_force`` is the
  commanded one).
* **Estimate error**: the distance of the controller's final estimates ``theta_hat`` to the
  plant's true parameters ``theta`` at the end of the run (after ``change_time``, the plant's
  ``*_after`` values, if the plant changed within the run), each difference divided by the
  width of the controller's bounds: ``||(theta_hat - theta) / (theta_max - theta_min)||``, over
  the eight parameters and over the four of x and y (``M11 D11 M22 D22``), the DOFs the
  paper's circle keeps excited after the transient (z and psi are held, so nothing identifies
  their parameters).
* **Error envelope**: the largest tracking error over each window of :data:`ENVELOPE_STEP`,
  a compact trace for figures (a log plot of the envelope shows the peaks a decimation would
  skip).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..model.parameters import PARAMETER_ORDER, finite_float
from ..model.variables import DOF, INTERFACES, PLANT
from ..results.summary import controller_component, settle_time, tracking_error
from .claims import CONVERGENCE_THRESHOLD

__all__ = ["SETTLE_THRESHOLDS", "ENVELOPE_STEP", "XY_PARAMETERS", "control_energy",
           "error_envelope", "true_parameters", "estimate_distance", "run_metrics", "ANALYSES"]

#: Thresholds of the settle times [m]: 0.1 m, 1 cm and absolute convergence (1 mm).
SETTLE_THRESHOLDS: dict[str, float] = {"0_1m": 0.1, "1cm": 0.01, "1mm": CONVERGENCE_THRESHOLD}
#: Window of the error envelope [s].
ENVELOPE_STEP = 0.01
#: The parameters of the DOFs that the circle keeps excited.
XY_PARAMETERS: tuple[str, ...] = ("M11", "D11", "M22", "D22")


def _component(models: Mapping[str, str], model: str) -> str:
    name = next((n for n, m in models.items() if m == model), None)
    if name is None:
        raise ValueError(f"the system has no {model} component")
    return name


def control_energy(data: np.ndarray, plant: str = "plant") -> dict[str, float]:
    """``int T_d^2 dt`` per DOF of the force ``plant`` applied (held over each step)."""
    dt = np.diff(np.asarray(data["time"], dtype=float))
    return {d: float(np.sum(np.asarray(data[f"{plant}.T{d}_applied"])[1:] ** 2 * dt))
            for d in DOF}


def error_envelope(t: np.ndarray, err_norm: np.ndarray, step: float = ENVELOPE_STEP
                   ) -> dict[str, Any]:
    """``{"step", "t", "max"}``: the largest ``err_norm`` over each window
    ``[t0 + j step, t0 + (j + 1) step)`` and the windows' start times."""
    t = np.asarray(t, dtype=float)
    window = np.floor((t - t[0]) / step + 1e-9).astype(int)
    starts = np.concatenate([[0], np.nonzero(np.diff(window))[0] + 1])
    return {"step": step, "t": (t[0] + window[starts] * step).tolist(),
            "max": np.maximum.reduceat(np.asarray(err_norm, dtype=float), starts).tolist()}


def true_parameters(plant_settings: Mapping[str, object], end_time: float) -> dict[str, float]:
    """The plant's ``M11 .. D44`` at ``end_time``: its parameters over the model's defaults,
    and those after ``change_time`` if the plant changed by then (``change_time`` < 0: never)."""
    values = {**PLANT.defaults(), **plant_settings}
    after = 0 <= finite_float(values["change_time"]) <= end_time
    return {p: finite_float(values[f"{p}_after" if after else p]) for p in PARAMETER_ORDER}


def estimate_distance(estimates: Mapping[str, float], truth: Mapping[str, float],
                      bounds: Mapping[str, tuple[float, float]],
                      parameters: tuple[str, ...] = PARAMETER_ORDER) -> float:
    """``||(theta_hat - theta) / (theta_max - theta_min)||_2`` over ``parameters``."""
    return float(np.sqrt(sum(((estimates[p] - truth[p]) / (bounds[p][1] - bounds[p][0])) ** 2
                             for p in parameters)))


def run_metrics(data: np.ndarray, models: Mapping[str, str],
                settings: Mapping[str, Mapping[str, object]]) -> dict[str, Any]:
    """The metrics of the module docstring for one completed run: ``models`` maps each
    component to its FMU model, ``settings`` each component to its parameters (the SSD's
    bindings and the run's settings, without the models' defaults)."""
    plant = _component(models, PLANT.model)
    ctrl = controller_component(models)
    t = np.asarray(data["time"], dtype=float)
    norm = np.linalg.norm(tracking_error(data), axis=1)
    energy = control_energy(data, plant)
    truth = true_parameters(settings.get(plant, {}), float(t[-1]))
    values = {**INTERFACES[models[ctrl]].defaults(), **settings.get(ctrl, {})}
    bounds = {p: (finite_float(values[f"{p}_min"]), finite_float(values[f"{p}_max"]))
              for p in PARAMETER_ORDER}
    estimates = {p: float(data[f"{ctrl}.{p}_hat"][-1]) for p in PARAMETER_ORDER}
    return {
        **{f"settle_time_{k}": settle_time(t, norm, v) for k, v in SETTLE_THRESHOLDS.items()},
        "control_energy": energy,
        "control_energy_total": float(sum(energy.values())),
        "peak_force_applied": {d: float(np.max(np.abs(data[f"{plant}.T{d}_applied"])))
                               for d in DOF},
        "true_parameters": truth,
        "estimates": estimates,
        "estimate_distance": estimate_distance(estimates, truth, bounds),
        "estimate_distance_xy": estimate_distance(estimates, truth, bounds, XY_PARAMETERS),
        "error_envelope": error_envelope(t, norm),
    }


#: Analyses a campaign can ask its workers for (``analyses = [...]`` in the spec): name ->
#: function of (result array, component -> model, component -> settings).
ANALYSES: dict[str, Callable[[np.ndarray, Mapping[str, str], Mapping[str, Mapping[str, object]]],
                             dict[str, Any]]] = {"study": run_metrics}

"""``auvcosim reproduce``, section "Beyond the paper": the supervisor's modes, measured.

Two studies, on the native engine (it agrees with the FMUs, see
tests/model/test_supervisor_modes.py):

* **The paper's scenario** (20 candidates, seed 1, 20 s, 1 ms): the paper's supervisor against
  each mode of :mod:`auvcosim.model.supervisor` (per-DOF selection, refinement, continuous
  minimisation, joint and per DOF) and against the *ideal*, the computed torque with the plant's
  true parameters at the same steps (a bank of one: the true plant). Per run: the candidate in
  the loop at the end, the switches, the settle time to 0.1 m, the steady rms error per DOF
  (last 5 s), the normalised distance of the estimates to the true plant
  (``||(phi_hat - phi) / (bound widths)||``, the paper's bounds) and the supervisor's cost per
  step (the supervisor core alone, driven by the run's own recorded inputs; best of 3, on a
  shared machine: noisy). Each mode runs at the working ``alpha`` (1e-14) and at ``alpha = 0``:
  the ``alpha int |T|^2`` term is the same for every candidate and, per DOF, almost all of the y
  cost (forces of 4e4 N), so under the relative hysteresis it hides the differences between y
  candidates; without it the Gram form's rounding floor keeps the switching finite.
* **A changing plant**: +30 % in M11, M22 and M33 at t = 10 s (a payload taken on), with the
  candidate bounds widened to contain it, continuous per-DOF selection with fading memory at
  several forgetting rates (and without), and the paper's supervisor on the same plant. Per
  run: the time after the change until the tracking error ``||eta_des - eta||`` is below 1 mm
  and stays there (None: never, to the end), the rms error before the change and over the last
  5 s, the largest error from 2 s after the change on, the final estimates.

:func:`beyond` runs both, writes ``beyond_modes.csv``, ``beyond_change.csv``, ``beyond.json``
and the figures (PNG), and returns the HTML section for the report.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..model.parameters import BOUNDS, PARAMETER_ORDER, SUPERVISOR_DEFAULTS
from ..model.supervisor import Supervisor, write_bank
from ..model.variables import DOF, PLANT, SUPERVISOR
from ..results.summary import summary, tracking_error, write_json, write_rows
from ..ssp.read import load_system
from . import report
from .roles import simulate_by_role

__all__ = ["Mode", "MODES", "FORGETTING_RATES", "PlantChange", "MASS_CHANGE", "modes_study",
           "change_study", "recovery_time", "supervisor_inputs", "beyond"]


@dataclass(frozen=True)
class Mode:
    """A supervisor configuration: ``key``, a label and its ``supervisor.NAME=VALUE`` settings."""

    key: str
    label: str
    settings: tuple[str, ...]


_GRAM = "supervisor.cost_form=1"
_PER_DOF = "supervisor.selection=1"
_CONTINUOUS = "supervisor.continuous=1"
#: Refinement as measured here: half the bank redrawn every 0.5 s.
_REFINE = ("supervisor.refine_period=0.5", "supervisor.refine_fraction=0.5")

MODES: tuple[Mode, ...] = (
    Mode("paper", "the paper's supervisor (joint, bank of 20)", ()),
    Mode("per_dof", "per-DOF selection", (_PER_DOF,)),
    Mode("refine", "refinement (joint)", (_GRAM, *_REFINE)),
    Mode("per_dof_refine", "per-DOF selection + refinement", (_GRAM, _PER_DOF, *_REFINE)),
    Mode("continuous", "continuous (joint)", (_GRAM, _CONTINUOUS)),
    Mode("per_dof_continuous", "continuous + per-DOF", (_GRAM, _CONTINUOUS, _PER_DOF)),
)
#: The alphas each mode runs at: the working one and none.
ALPHAS = (SUPERVISOR_DEFAULTS["alpha"], 0.0)

@dataclass(frozen=True)
class PlantChange:
    """A step of the plant's parameters at ``time`` by ``factor`` (parameter -> factor), with
    the candidate bounds' maxima widened to ``bounds_max`` to contain the new plant."""

    time: float
    factor: dict[str, float]
    bounds_max: dict[str, float]

    def after(self, plant: dict[str, float]) -> dict[str, float]:
        return {p: plant[p] * self.factor.get(p, 1.0) for p in PARAMETER_ORDER}


#: +30 % mass in x, y and z at 10 s (a payload taken on).
MASS_CHANGE = PlantChange(time=10.0, factor={"M11": 1.3, "M22": 1.3, "M33": 1.3},
                          bounds_max={"M11": 140.0, "M22": 150.0, "M33": 170.0})
FORGETTING_RATES = (0.0, 0.3, 1.0, 2.0, 3.0, 5.0, 10.0)
#: The tracking error that shows adaptation (a 30 % mass error alone costs about 5 mm).
RECOVERY_THRESHOLD = 1e-3


def _plant(system: Any) -> dict[str, float]:
    """The true plant ``M11..D44`` of the system (its parameters over the defaults)."""
    spec = load_system(system)
    values = {**PLANT.defaults(), **spec.components[spec.roles()["plant"]].parameters}
    spec.close()
    return {p: float(values[p]) for p in PARAMETER_ORDER}


def _distance(estimates: dict[str, float], plant: dict[str, float]) -> float:
    """``||(phi_hat - phi) / (bound widths)||`` (the paper's bounds)."""
    return float(np.sqrt(sum(((estimates[p] - plant[p]) / (BOUNDS[p][1] - BOUNDS[p][0])) ** 2
                             for p in PARAMETER_ORDER)))


def supervisor_inputs(data: np.ndarray) -> np.ndarray:
    """The supervisor's inputs at each point of a run of the paper's loop (n, inputs), in the
    interface's order: the measured channels from ``plant``, the reference from ``trajectory``
    and the known current ``vc_*`` 0 (unconnected in that loop: unknown)."""
    zero = np.zeros(len(data))
    return np.column_stack([
        zero if n.startswith("vc_") else np.asarray(
            data[f"trajectory.{n}" if "_des" in n else f"plant.{n}"], dtype=float)
        for n in SUPERVISOR.input_names])


def _step_cost(data: np.ndarray, settings: Sequence[str], steps: int = 2000,
               repeat: int = 3) -> float:
    """Microseconds per step of the supervisor core alone (set inputs, outputs, do_step) with
    these settings, driven by the recorded inputs of a run; best of ``repeat``."""
    params: dict[str, object] = {}
    for s in settings:
        name, _, value = s.partition("=")
        comp, _, var = name.partition(".")
        if comp == "supervisor":
            v = SUPERVISOR[var]
            params[var] = value if v.type == "String" else (
                int(float(value)) if v.type == "Integer" else float(value))
    u = supervisor_inputs(data)
    t = np.asarray(data["time"], dtype=float)
    n = min(steps, len(t) - 1)
    best = float("inf")
    for _ in range(repeat):
        sup = Supervisor(params)
        t0 = time.perf_counter()
        for k in range(n):
            sup.set_inputs(slice(None), u[k])
            sup.outputs()
            sup.do_step(float(t[k]), float(t[k + 1] - t[k]))
        best = min(best, (time.perf_counter() - t0) / n)
    return 1e6 * best


def _row(key: str, label: str, alpha: float, res: Any, plant: dict[str, float],
         settings: Sequence[str]) -> dict[str, Any]:
    s = summary(res.data, res.wall_time_s)
    d = res.data
    rows = [int(d[f"supervisor.selected_{q}"][-1]) for q in DOF]
    return {
        "mode": key, "label": label, "alpha": alpha,
        "in_loop": "continuous" if min(rows) < 0 else ("row " + "/".join(map(str, rows))
                                                         if len(set(rows)) > 1
                                                         else f"row {rows[0]}"),
        "n_switches": s["n_switches"],
        "settle_time_0_1m": s["settle_time_0_1m"],
        **{f"steady_rms_{q}_mm": 1e3 * s["steady_error_rms"][q] for q in DOF},
        "distance_to_true": _distance(s["estimates"], plant),
        "step_cost_us": _step_cost(d, settings),
        **{f"{p}_hat": s["estimates"][p] for p in PARAMETER_ORDER},
    }


def modes_study(system: Any, out: Path, stop_time: float | None = None
                ) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """Every mode at each alpha, and the ideal, on the paper's scenario: the table rows and
    the tracking error norm of each run (``time`` and one column per run) for the figures."""
    plant = _plant(system)
    bank = out / "beyond_true_plant_bank.csv"
    write_bank(bank, np.array([[plant[p] for p in PARAMETER_ORDER]]))
    runs: list[tuple[str, str, float, tuple[str, ...]]] = [
        ("ideal", "ideal: computed torque with the true parameters", ALPHAS[0],
         (f"supervisor.bank_file={bank}",))]
    runs += [(m.key, m.label, a, (*m.settings, f"supervisor.alpha={a!r}"))
             for a in ALPHAS for m in MODES]
    rows: list[dict[str, Any]] = []
    curves: dict[str, np.ndarray] = {}
    for key, label, alpha, settings in runs:
        res = simulate_by_role(system, settings, stop_time=stop_time)
        rows.append(_row(key, label, alpha, res, plant, settings))
        curves.setdefault("time", np.asarray(res["time"]))
        curves[f"{key} alpha={alpha:g}"] = np.linalg.norm(tracking_error(res.data), axis=1)
    return rows, curves


def recovery_time(t: np.ndarray, err_norm: np.ndarray, t_change: float,
                  threshold: float = RECOVERY_THRESHOLD) -> float | None:
    """Time after ``t_change`` from which ``err_norm`` stays below ``threshold`` to the end
    (0 if it never exceeds it after the change; None if it is above it at the end)."""
    after = t >= t_change
    above = np.nonzero(after & (err_norm >= threshold))[0]
    if len(above) == 0:
        return 0.0
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1] - t_change)


def _change_settings(plant: dict[str, float], t_change: float) -> list[str]:
    return ([f"plant.change_time={t_change!r}"]
            + [f"plant.{p}_after={v!r}" for p, v in MASS_CHANGE.after(plant).items()]
            + [f"supervisor.{p}_max={v!r}" for p, v in MASS_CHANGE.bounds_max.items()])


def change_study(system: Any, forgetting_rates: Sequence[float] = FORGETTING_RATES,
                 t_change: float | None = None, stop_time: float | None = None
                 ) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """The plant change (:data:`MASS_CHANGE`): the paper's supervisor, and continuous per-DOF
    selection at each forgetting rate with alpha = 0 (and at 0, 1, 3 /s with the working
    alpha). Table rows and the error norm of each run."""
    plant = _plant(system)
    tc = MASS_CHANGE.time if t_change is None else t_change
    base = _change_settings(plant, tc)
    cont = (_GRAM, _CONTINUOUS, _PER_DOF)
    runs: list[tuple[str, str, float, float, tuple[str, ...]]] = [
        ("paper", "the paper's supervisor", ALPHAS[0], 0.0, ())]
    runs += [("per_dof_continuous", "continuous + per-DOF", 0.0, lam, cont)
             for lam in forgetting_rates]
    runs += [("per_dof_continuous", "continuous + per-DOF", ALPHAS[0], lam, cont)
             for lam in forgetting_rates if lam in (0.0, 1.0, 3.0)]
    after = MASS_CHANGE.after(plant)
    rows: list[dict[str, Any]] = []
    curves: dict[str, np.ndarray] = {}
    for key, label, alpha, lam, mode in runs:
        settings = [*base, *mode, f"supervisor.alpha={alpha!r}", f"supervisor.forgetting={lam!r}"]
        res = simulate_by_role(system, settings, stop_time=stop_time)
        t = np.asarray(res["time"])
        err = np.linalg.norm(tracking_error(res.data), axis=1)
        est = {p: float(res[f"supervisor.{p}_hat"][-1]) for p in PARAMETER_ORDER}
        end = t[-1]
        rows.append({
            "mode": key, "label": label, "alpha": alpha, "forgetting": lam,
            "recovery_below_1mm_s": recovery_time(t, err, tc),
            "rms_before_change_mm": 1e3 * float(np.sqrt(np.mean(err[(t >= tc / 2) & (t < tc)]
                                                                ** 2))),
            "max_from_2s_after_mm": 1e3 * float(np.max(err[t >= min(tc + 2.0, end)])),
            "rms_last_5s_mm": 1e3 * float(np.sqrt(np.mean(err[t >= end - 5.0] ** 2))),
            "n_switches": int(res["supervisor.n_switches"][-1]),
            **{f"{p}_hat": est[p] for p in ("M11", "M22", "M33")},
            "distance_to_plant_after": _distance(est, after),
        })
        curves.setdefault("time", t)
        curves[f"{key} alpha={alpha:g} forgetting={lam:g}"] = err
    return rows, curves


# ------------------------------------------------------------------------- report


def _error_figure(curves: dict[str, np.ndarray], title: str, keys: Sequence[str],
                  t_change: float | None = None):
    fig = report.new_figure(8, 4.5)
    ax = fig.add_subplot()
    t = curves["time"]
    for k in keys:
        ax.semilogy(t, curves[k] + 1e-12, lw=1, label=k)
    ax.axhline(0.1, color="gray", ls="--", lw=1)
    ax.axhline(RECOVERY_THRESHOLD, color="gray", ls=":", lw=1)
    if t_change is not None:
        ax.axvline(t_change, color="tab:red", ls=":", lw=1)
    ax.set_ylim(1e-7, 10)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("||eta_des - eta|| [m]")
    ax.legend(fontsize=6, ncol=2)
    ax.set_title(title)
    return fig


def _recovery_figure(rows: Sequence[dict[str, Any]], stop: float):
    fig = report.new_figure(6, 3.8)
    ax = fig.add_subplot()
    for alpha, marker in ((0.0, "o-"), (ALPHAS[0], "s--")):
        pts = [(r["forgetting"], r["recovery_below_1mm_s"]) for r in rows
               if r["mode"] == "per_dof_continuous" and r["alpha"] == alpha]
        lam = [p[0] for p in pts]
        rec = [p[1] if p[1] is not None else np.nan for p in pts]
        line = ax.plot(lam, rec, marker, label=f"continuous + per-DOF, alpha = {alpha:g}")[0]
        never = [x for x, y in pts if y is None]
        ax.plot(never, [stop] * len(never), "x", color=line.get_color(), ms=9, clip_on=False)
    ax.plot([], [], "kx", label="never (above 1 mm at the end)")
    ax.axhline(2.0, color="gray", ls=":", lw=1, label="goal: 2 s")
    ax.set_xlabel("forgetting [1/s]")
    ax.set_ylabel("time to stay below 1 mm after the change [s]")
    ax.set_ylim(0, stop)
    ax.legend(fontsize=7)
    ax.set_title("Recovery after +30 % mass against the forgetting rate")
    return fig


def _table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    return report.table([[r[c] for c in columns] for r in rows], header=list(columns), digits=4)


def beyond(system: Any, out: Path, stop_time: float | None = None,
           forgetting_rates: Sequence[float] = FORGETTING_RATES,
           t_change: float | None = None) -> tuple[str, str]:
    """Run both studies, write their files into ``out`` and return ``(title, html)``."""
    out = Path(out)
    modes, mode_curves = modes_study(system, out, stop_time)
    change, change_curves = change_study(system, forgetting_rates, t_change, stop_time)
    tc = MASS_CHANGE.time if t_change is None else t_change
    write_rows(out / "beyond_modes.csv", modes)
    write_rows(out / "beyond_change.csv", change)
    write_json({"modes": modes, "change": change, "mass_change": vars(MASS_CHANGE),
                "recovery_threshold_m": RECOVERY_THRESHOLD}, out / "beyond.json")
    figs = []
    keys = [k for k in mode_curves if k != "time" and (k.startswith(("ideal", "paper"))
                                                       or k.endswith("alpha=0"))]
    figs.append(report.figure(_error_figure(mode_curves, "Paper scenario: tracking error per "
                                            "mode (alpha = 0 for the modes)", keys),
                              "Tracking error norm of the ideal loop, the paper's supervisor "
                              "and each mode (log scale; 0.1 m and 1 mm lines)", dpi=110,
                              save_to=out / "beyond_modes_error.png"))
    keys = [k for k in change_curves if k != "time" and ("alpha=0 " in k or k.startswith("paper"))]
    figs.append(report.figure(_error_figure(change_curves, "+30 % mass at t = "
                                            f"{tc:g} s: tracking error", keys, tc),
                              "Tracking error after the mass change, per forgetting rate "
                              "(continuous + per-DOF, alpha = 0) and with the paper's "
                              "supervisor", dpi=110, save_to=out / "beyond_change_error.png"))
    stop = float(change_curves["time"][-1])
    figs.append(report.figure(_recovery_figure(change, stop - tc),
                              "Time after the change until the error stays below 1 mm, "
                              "against the forgetting rate", dpi=110,
                              save_to=out / "beyond_recovery.png"))
    return "Beyond the paper", _html(modes, change, figs)


def _html(modes: Sequence[dict[str, Any]], change: Sequence[dict[str, Any]],
          figs: Sequence[str]) -> str:
    text = report.paragraph(
        "The supervisor's modes (see the docstring of auvcosim.model.supervisor) on the paper's "
        "scenario, against the ideal loop (computed torque with the true parameters at the same "
        "steps). distance_to_true: ||(phi_hat - phi) / bound widths||; step_cost_us: the "
        "supervisor core alone per step, driven by the run's recorded inputs (best of 3, a "
        "shared machine: noisy). alpha = 1e-14 is the working cost; at alpha = 0 the "
        "candidate-independent alpha int |T|^2 term no longer hides the differences between "
        "y candidates under the 5 % hysteresis.")
    cols = ["label", "alpha", "in_loop", "n_switches", "settle_time_0_1m", "steady_rms_x_mm",
            "steady_rms_y_mm", "distance_to_true", "step_cost_us"]
    text += _table(modes, cols)
    text += report.paragraph(
        "A changing plant: +30 % in M11, M22 and M33 at t = 10 s, the bounds widened to M11 <= "
        "140, M22 <= 150, M33 <= 170. recovery_below_1mm_s: time after the change from which "
        "||eta_des - eta|| stays below 1 mm to the end (empty: never).")
    cols = ["label", "alpha", "forgetting", "recovery_below_1mm_s", "rms_before_change_mm",
            "max_from_2s_after_mm", "rms_last_5s_mm", "n_switches", "M11_hat", "M22_hat",
            "M33_hat", "distance_to_plant_after"]
    return text + _table(change, cols) + "".join(figs)

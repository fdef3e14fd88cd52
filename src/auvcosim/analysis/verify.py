"""``auvcosim verify``: the paper's stability argument as numbers, next to what the loop did.

:func:`verify` reads the system (``.ssp``, ``.ssd`` or folder) with its parameter sets and
``--set`` overrides, analyses the error dynamics ``A_C`` of the paper's eq. 19 from the gains
*before* simulating, runs the closed loop with the native engine (recording every candidate's
cost through the co-simulation observer), evaluates chi, the ultimate bounds, frozen-time
linearizations and the paper's claims with :mod:`auvcosim.analysis.stability`, and writes
``DIR/verification.json`` and a self-contained ``DIR/index.html``.

Exit codes (returned, the CLI passes them on):

* ``0``: verified: ``A_C`` is Hurwitz, ``P > 0`` solves the Lyapunov equation (relative residual
  below 1e-9, agrees with scipy), the simulation completed and every *proven* bound held on the
  simulated tail. Claims of the paper that do not hold are findings in the report, not failures.
* ``1``: verification failed (the report is still written): ``A_C`` not Hurwitz (e.g. a gain
  ``<= 0``; then nothing is simulated, the supervisor itself refuses such gains), the Lyapunov
  check failed, the run failed, or a proven bound was violated. A one-line reason goes to stderr.
* ``2``: bad input: raised as :class:`auvcosim.errors.InputError` (missing system, unknown
  ``--set`` name, a non-numeric gain, a ``Q`` that is not positive definite, ...).
"""

from __future__ import annotations

import html
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import RunFailure, SettingError, SystemDescriptionError
from ..model.controller import error_poles
from ..model.parameters import PARAMETER_ORDER, check_finite, vector
from ..model.variables import DOF, PLANT, SUPERVISOR, TRAJECTORY
from ..simulation import apply_parameter_sets, parse_assignments, simulate, split_settings
from ..ssp.read import load_system
from . import report as rp
from . import stability as stab
from .bank import BankRecorder
from .claims import PAPER_CONVERGENCE_TIME, convergence, switching, verdict
from .results import write_json

__all__ = [
    "EXIT_OK",
    "EXIT_FAILED",
    "LYAPUNOV_RTOL",
    "PAPER_CONVERGENCE_TIME",
    "Verification",
    "run_verification",
    "write_report",
    "verify",
]

EXIT_OK = 0
EXIT_FAILED = 1
#: Largest accepted ``||P A + A^T P + Q||_F / ||Q||_F`` and ``max|P - P_scipy| / ||P||``.
LYAPUNOV_RTOL = 1e-9
#: "absolute convergence is attained in 7 s" (paper, section 5).
#: Time constants of ``A_C`` between the last switch and the start of the tail, and between the
#: start of the forcing window and the start of the tail.
TAIL_TIME_CONSTANTS = 10.0
#: Times at which the plant and the closed loops are linearized (clipped to the run).
LINEARIZATION_TIMES = (0.0, 0.01, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 20.0)
_STATES = [f"e_{d}" for d in DOF] + [f"e_{d}_dot" for d in DOF]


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


# ------------------------------------------------------------------------------- inputs


def _component(spec, model: str, role: str) -> str:
    names = [n for n, c in spec.components.items() if c.model == model]
    if not names:
        raise SystemDescriptionError(f"{spec.path}: no {role} component (model {model})")
    return names[0]


def _check_time(name: str, value) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SettingError(f"{name} {value!r}: not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise SettingError(f"{name} {value!r}: must be a finite time > 0")
    return v


def _cols(data, comp: str, names: Sequence[str]) -> np.ndarray:
    return np.column_stack([np.asarray(data[f"{comp}.{n}"], dtype=float) for n in names])


# ------------------------------------------------------------------------------- analysis


def _ac_section(l1: float, l2: float, Q: np.ndarray) -> tuple[dict, object]:
    sys_ = stab.error_system(l1, l2)
    poles = stab.pole_analysis(sys_)
    closed = np.sort_complex(np.tile(error_poles(l1, l2), 4).astype(complex))
    ac = {
        "formula": "zeta_dot = A_C zeta + B w, zeta = [e; e_d], A_C = [[0, I], [-L2 I, -L1 I]], "
                   "B = [0; I] (paper eq. 19, 23)",
        "Lambda1": l1, "Lambda2": l2,
        "A_C": sys_.A, "B": sys_.B, "states": _STATES,
        "eigenvalues": poles["eigenvalues"],
        "natural_frequency": poles["natural_frequency"],
        "damping_ratio": poles["damping_ratio"],
        "max_real_part": poles["max_real_part"],
        "decay_rate": poles["decay_rate"],
        "hurwitz": poles["hurwitz"],
        "closed_form_poles": closed,
        "closed_form_max_abs_diff": float(np.max(np.abs(
            np.sort_complex(poles["eigenvalues"]) - closed))),
    }
    return ac, sys_


def _lyap_section(A: np.ndarray, Q: np.ndarray, l1: float, l2: float) -> dict:
    ly = stab.solve_lyapunov(A, Q)
    ly["Q"] = Q
    ly["equation"] = "P A_C + A_C^T P = -Q, solved as P = control.lyap(A_C.T, Q)"
    if ly.get("solvable") and np.allclose(Q, np.diag(np.diag(Q))):
        q = np.diag(Q)
        Pc = np.zeros_like(Q)
        for i in range(4):
            blk = stab.lyapunov_closed_form(l1, l2, q[i], q[4 + i])
            idx = np.ix_([i, 4 + i], [i, 4 + i])
            Pc[idx] = blk
        ly["closed_form_P"] = Pc
        ly["closed_form_max_abs_diff"] = float(np.max(np.abs(ly["P"] - Pc)))
    return ly


def _lyap_failures(ly: dict) -> list[str]:
    if not ly.get("solvable"):
        return [f"Lyapunov equation: {ly.get('reason')}"]
    out = []
    if not ly["positive_definite"]:
        out.append(f"P is not positive definite (smallest eigenvalue {ly['lambda_min']:.3g})")
    if ly["relative_residual"] > LYAPUNOV_RTOL:
        out.append(f"Lyapunov residual {ly['relative_residual']:.3g} > {LYAPUNOV_RTOL:g}")
    if ly["scipy_max_abs_diff"] > LYAPUNOV_RTOL * max(1.0, ly["norm"]):
        out.append(f"P differs from scipy's solution by {ly['scipy_max_abs_diff']:.3g}")
    return out


def _tail(t: np.ndarray, switch_times: list[float], decay_rate: float,
          tail_start: float | None) -> dict:
    t0, t_end = float(t[0]), float(t[-1])
    tau = 1.0 / decay_rate
    settle = TAIL_TIME_CONSTANTS * tau
    last_switch = max(switch_times) if switch_times else t0
    if tail_start is None:
        t_tail = max(t0 + 0.5 * (t_end - t0), last_switch + settle)
        how = (f"max(second half of the run, last switch + {TAIL_TIME_CONSTANTS:g} time "
               "constants of A_C)")
    else:
        t_tail = float(tail_start)
        how = "given"
    t_w = max(t0, t_tail - settle)
    return {
        "t_tail": t_tail, "t_end": t_end, "t_forcing": t_w, "time_constant": tau,
        "last_switch": last_switch, "rule": how,
        "empty": bool(t_tail >= t_end),
        "definition": (
            f"Ultimate bounds are statements about t -> inf; they are tested on the tail "
            f"[t_tail, t_end] with t_tail = {how}. chi_max is the sup of ||chi|| over the "
            f"forcing window [t_tail - {TAIL_TIME_CONSTANTS:g} tau, t_end] (tau = 1/decay "
            "rate of A_C), so forcing from before the window has decayed by e^-10 when the "
            "tail starts."
        ),
    }


def _p2p_envelope(A: np.ndarray, t: np.ndarray, zeta: np.ndarray, w_norm: np.ndarray,
                  gain: float, k0: int) -> dict:
    """Finite-time check ``||zeta(t)|| <= ||e^{A (t - t1)}|| ||zeta(t1)|| + gamma_1 sup||w||``
    on ``t >= t1 = t[k0]`` (uniform grid)."""
    from scipy.linalg import expm

    tt = t[k0:]
    h = float(tt[1] - tt[0]) if len(tt) > 1 else 0.0
    step = expm(A * h)
    mats = np.empty((len(tt), len(A), len(A)))
    cur = np.eye(len(A))
    for k in range(len(tt)):
        mats[k] = cur
        cur = cur @ step
    decay = np.linalg.norm(mats, ord=2, axis=(1, 2))
    env = decay * np.linalg.norm(zeta[k0]) + gain * np.maximum.accumulate(w_norm[k0:])
    z = np.linalg.norm(zeta[k0:], axis=1)
    ratio = z / env
    return {"t": tt, "envelope": env, "max_ratio": float(np.max(ratio)),
            "held": bool(np.all(z <= env * (1 + 1e-9)))}


def _linearization_points(data, names: dict, t: np.ndarray, t_e: np.ndarray,
                          switch_times: list[float]) -> list[dict]:
    times = sorted({*(x for x in LINEARIZATION_TIMES if x <= t[-1]), float(t[-1]),
                    *switch_times[:5]})
    idx = sorted({int(min(np.searchsorted(t, x - 1e-12), len(t) - 1)) for x in times})
    plant, sup, traj = names["plant"], names["supervisor"], names["trajectory"]
    x = np.hstack([_cols(data, plant, DOF), _cols(data, plant, [f"{d}_dot" for d in DOF])])
    T = _cols(data, sup, [f"T{d}" for d in DOF])
    ref = np.hstack([_cols(data, traj, [f"{d}_des" for d in DOF]),
                     _cols(data, traj, [f"{d}_des_dot" for d in DOF]),
                     _cols(data, traj, [f"{d}_des_ddot" for d in DOF])])
    return [{"t": float(t[k]), "x": x[k], "T": T[k], "T_E": t_e, "ref": ref[k], "index": k}
            for k in idx]


def _claims(t, e_norm, e, zeta_norm, selected, n, mono, jdot_frac, r_err_norm, tail, lin,
            s_zeta_value, stop_time) -> list[dict]:
    tail_mask = t >= tail["t_tail"] if not tail["empty"] else t >= t[-1]
    claims = [convergence(t, e, tail_mask), switching(t, selected, n)]
    viol = mono["n_violating"]
    worst = int(np.argmax(mono["max_relative_drawdown"]))
    frac_dec = float(np.median(mono["fraction_decreasing"]))
    claims.append({
        "key": "cost_detectability_monotone",
        "claim": "cost detectability, Lemma 4 condition 1: every J_i(t) of eq. 31 is "
                 "monotonically increasing (eq. 32-33)",
        "paper": "monotone for every candidate",
        "measured": (f"{viol} of {n} candidates' J_i(t) decrease at some point; largest "
                     f"relative drawdown {mono['max_relative_drawdown'][worst]:.3g} (candidate "
                     f"{worst}); J_i decreases on {100 * frac_dec:.3g}% of the steps (median "
                     "over candidates); the exact derivative "
                     "(|e|^2 + alpha|T|^2 - J |r|^2) / (int|r|^2 + rho) is negative on "
                     f"{100 * jdot_frac:.3g}% of the points (median)"),
        "criterion": "holds if no J_i ever decreases (relative tolerance 1e-12 per step)",
        "n_violating": viol,
        "holds": bool(viol == 0), "verdict": verdict(viol == 0),
        "note": "eq. 31 is a ratio: dJ/dt = (|e|^2 + alpha |T|^2 - J |r|^2) / (int |r|^2 + "
                "rho), negative whenever J |r|^2 > |e|^2 + alpha |T|^2; eq. 33 is only an "
                "upper bound on dJ/dt and does not show monotonicity",
    })
    n_stab = int(np.sum(lin["candidates"]["hurwitz_all"])) if lin else 0
    claims.append({
        "key": "feasibility",
        "claim": "feasibility, Lemma 2: at least one stabilizing controller in the bank",
        "paper": ">= 1",
        "measured": (f"{n_stab} of {n} candidates have a Hurwitz frozen-time closed loop at "
                     f"all {len(lin['t']) if lin else 0} linearization points; worst max Re = "
                     f"{lin['worst']['max_real_part']:.4g}" if lin else "not evaluated"),
        "criterion": "holds if some candidate is Hurwitz at every linearization point "
                     "(frozen-time: necessary evidence, not a proof for the time-varying loop)",
        "holds": bool(n_stab >= 1) if lin else None,
        "verdict": verdict(bool(n_stab >= 1) if lin else None),
    })
    sup_all = float(np.max(zeta_norm))
    ok = sup_all <= s_zeta_value
    claims.append({
        "key": "s_zeta",
        "claim": "the system lies in S_zeta = {||zeta|| <= 2 Gamma ||P|| / lambda_min(Q)} "
                 "(section 4.4, eq. 30)",
        "paper": f"||zeta|| <= {s_zeta_value:.4g} (as printed)",
        "measured": f"sup ||zeta(t)|| over the run = {sup_all:.4g} (||zeta(0)|| = "
                    f"{zeta_norm[0]:.4g})",
        "criterion": "holds if ||zeta(t)|| <= 2 Gamma ||P|| / lambda_min(Q) for all t",
        "holds": bool(ok), "verdict": verdict(ok),
    })
    if r_err_norm is not None and not tail["empty"]:
        m = t >= tail["t_tail"]
        tail_max = float(np.max(r_err_norm[m]))
        ok = tail_max <= 1e-3
        claims.append({
            "key": "eq34",
            "claim": "eq. 34: lim ||r_f - eta_des|| = 0 for the final candidate's fictitious "
                     "reference r_f",
            "paper": "0",
            "measured": f"max over the tail {tail_max:.3g} m, final {r_err_norm[-1]:.3g} m",
            "criterion": "holds if ||r_f - eta_des|| <= 1 mm over the tail",
            "note": "for the candidate in the loop eq. 20 reduces to r_dd + L1 r_d + L2 r = "
                    "eta_des_dd + L1 eta_des_d + L2 eta_des, so r_f -> eta_des by construction "
                    "(whatever the tracking error); the residual is the sampled filter's",
            "holds": bool(ok), "verdict": verdict(ok),
        })
    return claims


def run_verification(
    system: str | Path = "ssp",
    *,
    settings: Iterable[str] | Mapping[str, Mapping[str, object]] = (),
    parameter_sets: Mapping[str, str | Path] | None = None,
    q_diag=None,
    q_scale: float = 1.0,
    stop_time: float | None = None,
    tail_start: float | None = None,
) -> Verification:
    """Analyse and simulate; return a :class:`Verification` (nothing is written).

    Parameters
    ----------
    system : str or Path
        ``.ssp`` archive, ``.ssd`` file or a folder with ``SystemStructure.ssd``.
    settings : iterable of str or mapping
        ``COMPONENT.NAME=VALUE`` overrides (as ``--set``).
    parameter_sets : mapping, optional
        Component -> ``.ssv`` file applied on top of the SSD's bindings.
    q_diag, q_scale
        The Lyapunov weight ``Q`` (see :func:`auvcosim.analysis.stability.weight_matrix`; default
        identity).
    stop_time : float, optional
        Simulated time (default: the SSD's stop time).
    tail_start : float, optional
        Start of the tail on which ultimate bounds are tested (default: see ``_tail``).

    Raises
    ------
    auvcosim.errors.InputError
        Bad input (exit code 2 in the CLI).
    """
    spec = load_system(system)
    try:
        return _run(spec, system, settings, parameter_sets, q_diag, q_scale, stop_time,
                    tail_start)
    finally:
        tmp = getattr(spec, "_tmp", None)  # an extracted .ssp archive
        if tmp is not None:
            tmp.cleanup()


def _run(spec, system, settings, parameter_sets, q_diag, q_scale, stop_time,
         tail_start) -> Verification:
    spec = apply_parameter_sets(spec, parameter_sets)
    overrides = settings if isinstance(settings, Mapping) else parse_assignments(settings)
    typed = split_settings(spec, overrides)
    names = {
        "plant": _component(spec, PLANT.model, "plant"),
        "supervisor": _component(spec, SUPERVISOR.model, "supervisor"),
        "trajectory": _component(spec, TRAJECTORY.model, "trajectory"),
    }
    sup_defaults, plant_defaults = SUPERVISOR.defaults(), PLANT.defaults()
    sup = {**sup_defaults, **{k: v for k, v in typed[names["supervisor"]].items()
                              if k in sup_defaults}}
    plant_all = {**plant_defaults, **{k: v for k, v in typed[names["plant"]].items()
                                      if k in plant_defaults}}
    plant = {p: check_finite(p, plant_all[p]) for p in PARAMETER_ORDER}
    t_e = np.array([check_finite(f"TE{d}", typed[names["plant"]].get(f"TE{d}", 0.0))
                    for d in DOF])
    l1 = check_finite("Lambda1", sup["Lambda1"])
    l2 = check_finite("Lambda2", sup["Lambda2"])
    Q = stab.weight_matrix(q_diag, q_scale)
    stop = _check_time("stop time", stop_time)
    tail_start = _check_time("tail start", tail_start)
    run_end = stop if stop is not None else spec.stop_time
    if tail_start is not None and tail_start >= run_end:
        raise SettingError(f"tail start {tail_start:g}: must be before the end of the run "
                           f"({run_end:g} s)")

    failures: list[str] = []
    report: dict = {
        "auvcosim_version": __version__,
        "system": str(getattr(spec, "origin", None) or system),
        "settings": [f"{c}.{k}={v}" for c, kv in overrides.items() for k, v in kv.items()],
        "parameter_sets": {k: str(v) for k, v in (parameter_sets or {}).items()},
        "exit_codes": {"0": "verified", "1": "verification failed (reason in 'failures')",
                       "2": "bad input (no report)"},
        "parameters": {
            "Lambda1": l1, "Lambda2": l2, "plant": plant, "T_E": t_e,
            "supervisor": {k: sup[k] for k in ("alpha", "rho", "hysteresis", "n_candidates",
                                               "seed", "bank_file")},
            "bounds": {p: [sup[f"{p}_min"], sup[f"{p}_max"]] for p in PARAMETER_ORDER},
            "Q": Q,
        },
    }
    ac, sys_ = _ac_section(l1, l2, Q)
    report["error_dynamics"] = ac
    ly = _lyap_section(sys_.A, Q, l1, l2)
    report["lyapunov"] = ly
    if not ac["hurwitz"]:
        bad = [f"{n} = {v:g}" for n, v in (("Lambda1", l1), ("Lambda2", l2)) if v <= 0]
        failures.append(
            f"A_C is not Hurwitz (max Re(eig) = {ac['max_real_part']:.4g})"
            + (f": {' and '.join(bad)} must be > 0" if bad else "")
            + "; the loop was not simulated")
        failures += _lyap_failures(ly)
        report["simulation"] = {"simulated": False,
                                "reason": "A_C is not Hurwitz: nothing to simulate (the "
                                          "supervisor refuses gains <= 0)"}
        report["failures"] = failures
        report["exit_code"] = EXIT_FAILED
        return Verification(report=report, failures=failures)
    failures += _lyap_failures(ly)

    rec = BankRecorder(names["supervisor"])
    sim_failure = None
    try:
        result = simulate(spec, engine="native", settings=overrides, stop_time=stop,
                          observer=rec)
    except RunFailure as exc:
        result, sim_failure = exc.result, str(exc)
        failures.append(f"the simulation failed: {exc}")
    data = result.data
    report["simulation"] = {
        "simulated": True, "engine": "native", "algorithm": result.algorithm,
        "steps": result.steps, "base_step": result.base_step, "complete": result.complete,
        "failure": sim_failure, "final_time": float(data["time"][-1]) if len(data) else None,
        "wall_time_s": result.wall_time_s,
    }
    if len(data) < 3 or rec.core is None:
        report["failures"] = failures
        report["exit_code"] = EXIT_FAILED
        return Verification(report=report, result=result, failures=failures)
    try:
        arrays = _data_sections(report, data, rec, names, plant, t_e, l1, l2, Q, sys_, ly,
                                tail_start, failures)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        if sim_failure is None:
            raise
        arrays = {}  # a failed run's partial data may not be analysable: the failure says why
        for key in ("chi", "bounds", "linearization", "claims"):
            report.pop(key, None)
    report["failures"] = failures
    report["exit_code"] = EXIT_FAILED if failures else EXIT_OK
    return Verification(report=report, arrays=arrays, result=result, failures=failures)


def _data_sections(report, data, rec, names, plant, t_e, l1, l2, Q, sys_, ly, tail_start,
                   failures) -> dict:
    pl, su, tr = names["plant"], names["supervisor"], names["trajectory"]
    core = rec.core
    bank = np.asarray(core.bank, dtype=float)
    n = len(bank)
    cost = rec.arrays()
    t = np.asarray(data["time"], dtype=float)
    eta = _cols(data, pl, DOF)
    v = _cols(data, pl, [f"{d}_dot" for d in DOF])
    a_minus = _cols(data, pl, [f"{d}_ddot" for d in DOF])
    eta_des = _cols(data, tr, [f"{d}_des" for d in DOF])
    v_des = _cols(data, tr, [f"{d}_des_dot" for d in DOF])
    a_des = _cols(data, tr, [f"{d}_des_ddot" for d in DOF])
    T = _cols(data, su, [f"T{d}" for d in DOF])
    phi_hat = _cols(data, su, [f"{p}_hat" for p in PARAMETER_ORDER])
    selected = np.asarray(data[f"{su}.selected"]).astype(int)
    phi = np.array([plant[p] for p in PARAMETER_ORDER])
    M, D = vector(plant, "M"), vector(plant, "D")

    e, ed = eta_des - eta, v_des - v
    zeta = np.hstack([e, ed])
    zeta_norm = np.linalg.norm(zeta, axis=1)
    e_norm = np.linalg.norm(e, axis=1)
    # one-sided accelerations at a sample: the plant's output (force of the step before) and
    # the acceleration with the force applied from this sample on
    a_plus = (T + t_e - D * np.abs(v) * v) / M
    w_minus = a_des - a_minus + l1 * ed + l2 * e
    a_minus[0] = a_plus[0]  # no force acted before t0: only the right-hand value exists
    w_minus[0] = a_des[0] - a_plus[0] + l1 * ed[0] + l2 * e[0]
    w_plus = a_des - a_plus + l1 * ed + l2 * e
    w_norm = np.maximum(np.linalg.norm(w_minus, axis=1), np.linalg.norm(w_plus, axis=1))

    sb = report["parameters"]["bounds"]
    lo = np.minimum([sb[p][0] for p in PARAMETER_ORDER], bank.min(axis=0))
    hi = np.maximum([sb[p][1] for p in PARAMETER_ORDER], bank.max(axis=0))
    cm = stab.chi_terms(v, a_minus, phi, phi_hat, lo, hi, t_e)
    cp = stab.chi_terms(v, a_plus, phi, phi_hat, lo, hi, t_e)
    bound_sel = np.maximum(cm["bound_selected"], cp["bound_selected"])
    bound_box = np.maximum(cm["bound_box"], cp["bound_box"])
    # eq. 17 holds where the force was just computed from the state: the supervisor's points
    fresh = cost["fresh"]
    ident = float(np.max(np.abs(cp["chi"][fresh] - w_plus[fresh]))
                  / max(1.0, float(np.max(np.abs(w_plus[fresh])))))
    pointwise = {
        side: {
            "chi_le_selected_bound": bool(np.all(c["chi_norm"] <= c["bound_selected"]
                                                 * (1 + 1e-12) + 1e-300)),
            "selected_bound_le_box_bound": bool(np.all(c["bound_selected"]
                                                       <= c["bound_box"] * (1 + 1e-12))),
        }
        for side, c in (("minus", cm), ("plus", cp))
    }

    switch_times = [float(t[k]) for k in np.nonzero(np.diff(selected) != 0)[0] + 1]
    tail = _tail(t, switch_times, report["error_dynamics"]["decay_rate"], tail_start)
    win = t >= tail["t_forcing"] - 1e-12
    tm = t >= tail["t_tail"] - 1e-12
    chi_levels = {
        "box": {"name": "a priori worst case over the candidate box (the paper's eq. 29)",
                "formula": "Gamma (max_{phi_hat in box} ||Y e_phi|| + T_Emax), Gamma = "
                           "1/min(M_ii,min)",
                "sup_window": float(np.max(bound_box[win]))},
        "selected": {"name": "the paper's bound for the candidate in the loop",
                     "formula": "||Mh^-1|| (||Y e_phi|| + T_Emax)",
                     "sup_window": float(np.max(bound_sel[win]))},
        "measured": {"name": "measured forcing of the error dynamics",
                     "formula": "||e_dd + L1 e_d + L2 e|| (= ||chi|| of eq. 23)",
                     "sup_window": float(np.max(w_norm[win]))},
    }
    for k, arr in (("box", bound_box), ("selected", bound_sel), ("measured", w_norm)):
        chi_levels[k]["sup_run"] = float(np.max(arr))
        chi_levels[k]["sup_tail"] = float(np.max(arr[tm])) if tm.any() else None
        # a bound computed from this level is proven only if the level covers the forcing
        chi_levels[k]["covers_measured"] = bool(np.all(arr[win] >= w_norm[win]))
    report["chi"] = {
        "definition": "chi = [0; w], w = -Mh^-1 (Y e_phi + T_E), e_phi = phi_hat - phi; Y from "
                      "the simulated eta_d and eta_dd (eq. 36). At each sample the force "
                      "jumps, so eta_dd and chi are evaluated on both sides (eta_dd(t-) is the "
                      "plant's output, eta_dd(t+) = M^-1 (T + T_E - D|eta_d|eta_d)) and the "
                      "larger is used",
        "Gamma": cm["gamma"], "T_E_max": cm["t_e_max"],
        "box_lo": lo, "box_hi": hi, "phi": phi,
        "levels": chi_levels,
        "eq17_identity_max_rel_error": ident,
        "pointwise": pointwise,
    }

    gain = stab.peak_to_peak_gain(sys_)
    report["peak_to_peak_gain"] = {
        "gain": gain["gain"], "t_final": gain["t_final"],
        "quadrature_error_estimate": gain["quadrature_error_estimate"],
        "formula": "gamma_1 = int_0^inf ||e^{A_C t} B||_2 dt (control.impulse_response)",
    }
    bounds = []
    zeta_tail_max = float(np.max(zeta_norm[tm])) if tm.any() else None
    lyap_ok = bool(ly.get("solvable") and ly["positive_definite"])
    for src, lvl in chi_levels.items():
        if not lyap_ok:
            break
        for b in stab.ultimate_bounds(ly, Q, sys_.B, lvl["sup_window"], cm["gamma"],
                                      gain["gain"]):
            if b["key"] == "paper_eq30_literal":
                continue
            b.update(chi_source=src, chi_max=lvl["sup_window"])
            bounds.append(b)
    if lyap_ok:
        lit = stab.ultimate_bounds(ly, Q, sys_.B, 0.0, cm["gamma"], gain["gain"])[0]
        lit.update(chi_source=None, chi_max=None)
        bounds.insert(0, lit)
    for b in bounds:
        b["zeta_tail_max"] = zeta_tail_max
        if zeta_tail_max is None:
            b["held"], b["ratio"] = None, None
        else:
            b["held"] = bool(zeta_tail_max <= b["value"])
            b["ratio"] = b["value"] / zeta_tail_max if zeta_tail_max > 0 else math.inf
        if b["chi_source"] is not None and not chi_levels[b["chi_source"]]["covers_measured"]:
            b["valid"] = False
            b["assumptions"] += ("; NOT proven here: this chi level is below the measured "
                                 "forcing somewhere in the window")
        if b["valid"] and b["held"] is False:
            failures.append(f"proven bound violated: {b['name']} ({b['chi_source']} chi) = "
                            f"{b['value']:.4g} < max ||zeta|| on the tail {zeta_tail_max:.4g}")
    if tail["empty"]:
        failures.append(f"no tail to test the ultimate bounds on: it would start at "
                        f"{tail['t_tail']:.4g} s, after the end of the run ({tail['t_end']:.4g} "
                        "s); simulate longer")
    k_w = int(np.argmax(win))
    env = _p2p_envelope(sys_.A, t, zeta, w_norm, gain["gain"], k_w)
    if not env["held"]:
        failures.append(f"finite-time peak-to-peak envelope violated (max ratio "
                        f"{env['max_ratio']:.4g})")
    report["bounds"] = {
        "tail": tail,
        "zeta_definition": "zeta = [eta_des - eta; eta_des_dot - eta_dot] from the result "
                           "columns",
        "zeta_norm_max_run": float(np.max(zeta_norm)),
        "zeta_norm_initial": float(zeta_norm[0]),
        "zeta_norm_max_tail": zeta_tail_max,
        "norm_PB": float(np.linalg.norm(ly["P"] @ sys_.B, 2)) if lyap_ok else None,
        "level_set_factor": math.sqrt(ly["lambda_max"] / ly["lambda_min"]) if lyap_ok else None,
        "lambda_min_Q": float(np.min(np.linalg.eigvalsh(Q))),
        "entries": bounds,
        "finite_time_peak_to_peak": {
            "statement": "||zeta(t)|| <= ||e^{A_C (t - t1)}|| ||zeta(t1)|| + gamma_1 "
                         "sup_{[t1, t]} ||chi|| for t >= t1 = start of the forcing window "
                         "(measured chi)",
            "t1": float(t[k_w]), "max_ratio": env["max_ratio"], "held": env["held"],
        },
    }

    points = _linearization_points(data, names, t, t_e, switch_times)
    lin = stab.linearized_checks(plant, bank, l1, l2, points)
    true_sys = stab.closed_loop_system(plant, phi, l1, l2)
    true_diff = max(float(np.max(np.abs(stab.control.linearize(
        true_sys, p["x"], np.concatenate([p["ref"], p["T_E"]])).A - sys_.A))) for p in points)
    box_worst = [stab.box_worst_real_part(plant, lo, hi, l1, l2, p["x"][4:]) for p in points]
    sel_at = [int(selected[p["index"]]) for p in points]
    report["linearization"] = {
        "method": "frozen-time: control.nlsys(plant.dynamics) closed with each candidate's "
                  "computed torque (reference and T_E held), control.linearize about "
                  "(eta, eta_d) of the simulated trajectory; cross-checked with the analytic "
                  "Jacobian",
        "t": lin["t"],
        "plant": lin["plant"],
        "plant_jacobian_max_abs_diff": max(r["jacobian_max_abs_diff"] for r in lin["plant"]),
        "candidates_max_real_part": lin["candidates"]["max_real_part"],
        "candidates_eigenvalues": lin["candidates"]["eigenvalues"],
        "candidates_hurwitz_all": lin["candidates"]["hurwitz_all"],
        "closed_loop_jacobian_max_abs_diff": lin["candidates"]["jacobian_max_abs_diff"],
        "worst": lin["worst"],
        "selected_at_points": sel_at,
        "box_worst_max_real_part": box_worst,
        "true_parameters_jacobian_vs_A_C_max_abs_diff": true_diff,
    }

    mono = stab.cost_monotonicity(t, cost["J"])
    alpha = float(core.alpha)
    rho = float(core.rho)
    jdot_num = cost["e2"] + alpha * np.sum(T * T, axis=1)[:, None] - cost["J"] * cost["r2"]
    jdot_frac = float(np.median(np.mean(jdot_num[1:] < 0, axis=0)))
    E_sel = cost["E_sel"]
    r_err = np.linalg.norm(E_sel - e, axis=1)
    report["costs"] = {
        "n_candidates": n, "alpha": alpha, "rho": rho,
        "monotonicity": mono,
        "J_final": cost["J"][-1],
        "J_max": cost["J"].max(axis=0),
        "derivative_negative_fraction_median": jdot_frac,
    }
    s_zeta = 2.0 * cm["gamma"] * ly["norm"] / float(np.min(np.linalg.eigvalsh(Q))) \
        if lyap_ok else math.inf
    report["claims"] = _claims(t, e_norm, e, zeta_norm, selected, n, mono, jdot_frac, r_err,
                               tail, lin, s_zeta, float(t[-1] - t[0]))
    report["bank"] = bank
    stride = max(1, len(t) // 2000)
    report["series"] = {
        "stride": stride, "note": f"every {stride}th recorded point",
        "t": t[::stride], "zeta_norm": zeta_norm[::stride], "e_norm": e_norm[::stride],
        "chi_measured": w_norm[::stride], "chi_selected_bound": bound_sel[::stride],
        "chi_box_bound": bound_box[::stride], "selected": selected[::stride],
    }
    return {
        "t": t, "zeta_norm": zeta_norm, "e": e, "e_norm": e_norm, "w_norm": w_norm,
        "bound_sel": bound_sel, "bound_box": bound_box, "J": cost["J"], "selected": selected,
        "envelope_t": env["t"], "envelope": env["envelope"], "lin": lin, "r_err": r_err,
        "gain_t": gain["t"], "gain_sigma": gain["sigma"],
    }


# -------------------------------------------------------------------------------- output


def _bins_max(t, y, n=3000):
    """Max of ``y`` over ``n`` bins of ``t`` (keeps peaks when plotting long series)."""
    t, y = np.asarray(t), np.asarray(y)
    if len(t) <= n:
        return t, y
    edges = np.linspace(0, len(t), n + 1).astype(int)
    return t[edges[:-1]], np.maximum.reduceat(y, edges[:-1])


_COLORS = {"paper_eq30_literal": "tab:gray", "paper_eq30_chi": "tab:orange",
           "lyapunov_correct": "tab:red", "lyapunov_PB": "tab:purple",
           "peak_to_peak": "tab:green"}
_STYLES = {"box": "--", "selected": "-.", "measured": ":", None: "-"}


def _figures(v: Verification) -> dict[str, str]:
    r, a = v.report, v.arrays
    figs = {}
    ac = r["error_dynamics"]
    # poles
    fig = rp.new_figure(10, 4.5)
    ax, ax2 = fig.subplots(1, 2, width_ratios=[3, 2]) if a else (fig.add_subplot(), None)
    if a:
        eig = a["lin"]["candidates"]["eigenvalues"]
        ax.scatter(eig.real.ravel(), eig.imag.ravel(), s=8, alpha=0.35, color="tab:blue",
                   label="candidates' frozen-time closed loops (all points)")
        pe = np.concatenate([p["eigenvalues"] for p in a["lin"]["plant"]])
        ax2.scatter(pe.real, pe.imag, marker="s", s=14, color="tab:gray")
        ax2.set_xscale("symlog", linthresh=1.0)
        ax2.axvline(0, color="k", lw=0.8)
        ax2.set_xlabel("Re (symlog)")
        ax2.set_title("open-loop plant, linearized at the points")
    ax.scatter(ac["eigenvalues"].real, ac["eigenvalues"].imag, marker="x", s=80,
               color="tab:red", label="A_C (eq. 19)", zorder=3)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title("error dynamics and closed loops")
    ax.legend(fontsize=8)
    figs["poles"] = rp.figure(fig, "Eigenvalues of A_C, of the linearized plant and of every "
                                   "candidate's frozen-time closed loop.")
    if not a:
        return figs
    t = a["t"]
    b = r["bounds"]
    tail = b["tail"]
    # zeta with bounds
    fig = rp.new_figure(9, 7.5)
    ax = fig.add_subplot()
    tb, zb = _bins_max(t, a["zeta_norm"])
    ax.semilogy(tb, zb, color="k", lw=1.2, label="simulated ||zeta(t)||")
    te, ee = _bins_max(a["envelope_t"], a["envelope"])
    ax.semilogy(te, ee, color="tab:green", lw=0.8, alpha=0.6,
                label="finite-time peak-to-peak envelope (measured chi)")
    if not tail["empty"]:
        ax.axvspan(tail["t_tail"], tail["t_end"], color="tab:blue", alpha=0.07, label="tail")
        for e_ in b["entries"]:
            lab = e_["name"] + (f" [{e_['chi_source']} chi]" if e_["chi_source"] else "")
            ax.hlines(e_["value"], tail["t_tail"], tail["t_end"],
                      color=_COLORS.get(e_["key"], "tab:brown"),
                      linestyles=_STYLES[e_["chi_source"]], lw=1.4, label=lab)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||zeta|| [m, m/s, rad, rad/s mixed]")
    ax.set_title("||zeta(t)|| and the ultimate bounds (over the tail)")
    fig.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="outside lower center", ncol=2)
    figs["zeta"] = rp.figure(fig, "Simulated ||zeta(t)|| (bin maxima) with every bound drawn "
                                  "over the tail window on which it is tested. Line style: "
                                  "dashed = box chi, dash-dot = selected-candidate bound, "
                                  "dotted = measured chi.")
    # chi
    fig = rp.new_figure(9, 4.5)
    ax = fig.add_subplot()
    for y, lab, c in ((a["bound_box"], "box bound Gamma(max ||Y e_phi|| + T_Emax)", "tab:red"),
                      (a["bound_sel"], "selected bound ||Mh^-1||(||Y e_phi|| + T_Emax)",
                       "tab:orange"),
                      (a["w_norm"], "measured ||chi|| = ||e_dd + L1 e_d + L2 e||", "k")):
        tb, yb = _bins_max(t, np.maximum(y, 1e-16))
        ax.semilogy(tb, yb, color=c, lw=1, label=lab)
    if not tail["empty"]:
        ax.axvspan(tail["t_forcing"], tail["t_end"], color="tab:blue", alpha=0.07,
                   label="forcing window")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||chi|| [m/s2 mixed]")
    ax.legend(fontsize=8)
    figs["chi"] = rp.figure(fig, "The paper's chi bound (eq. 29) for the candidate in the loop "
                                 "and over the candidate box, against the measured forcing.")
    # costs
    fig = rp.new_figure(9, 6)
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    J = a["J"]
    tb = _bins_max(t, t)[0]
    for i in range(J.shape[1]):
        jb = _bins_max(t, J[:, i])[1]
        ax1.semilogy(tb[1:], np.maximum(jb[1:], 1e-300), lw=0.7, alpha=0.7)
    sel = a["selected"]
    ax1.semilogy(t[1:], np.maximum(J[np.arange(len(t)), sel][1:], 1e-300), color="k", lw=1.6,
                 label="candidate in the loop")
    ax1.set_ylabel("J_i(t) (eq. 31)")
    ax1.legend(fontsize=8)
    ax2.step(t, sel, where="post", color="k")
    ax2.set_ylabel("selected")
    ax2.set_xlabel("t [s]")
    figs["costs"] = rp.figure(fig, "Every candidate's cost J_i(t) and the selected candidate. "
                                   "Cost detectability (Lemma 4) needs each J_i monotone.")
    # errors
    fig = rp.new_figure(9, 4.5)
    ax = fig.add_subplot()
    for i, d in enumerate(DOF):
        tb, yb = _bins_max(t, np.maximum(np.abs(a["e"][:, i]), 1e-16))
        ax.semilogy(tb, yb, lw=0.9, label=f"|e_{d}|")
    for thr in (0.1, 0.01, 0.001):
        ax.axhline(thr, color="gray", lw=0.6, ls=":")
    ax.axvline(PAPER_CONVERGENCE_TIME, color="tab:red", lw=0.8, ls="--",
               label="paper: converged at 7 s")
    ax.set_ylim(bottom=1e-9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|eta_des - eta| [m, rad]")
    ax.legend(fontsize=8, ncol=3)
    figs["errors"] = rp.figure(fig, "Tracking error per DOF (bin maxima), with 0.1 m, 1 cm, "
                                    "1 mm levels and the paper's 7 s.")
    return figs


def _cplx_rows(eig, wn, zeta):
    return [[i + 1, complex(x), w, z] for i, (x, w, z) in enumerate(zip(eig, wn, zeta,
                                                                     strict=True))]


def _html(v: Verification, figs: dict[str, str]) -> str:
    r = v.report
    ac, ly = r["error_dynamics"], r["lyapunov"]
    par = r["parameters"]
    ok = not v.failures
    intro = (f"<p>{rp.badge(ok, 'verified (exit 0)', 'verification failed (exit 1)')} "
             f"system <code>{html.escape(r['system'])}</code>, settings "
             f"<code>{html.escape(' '.join(r['settings']) or '(none)')}</code>.</p>")
    if v.failures:
        intro += "<ul>" + "".join(f"<li>{html.escape(f)}</li>" for f in v.failures) + "</ul>"
    intro += rp.paragraph(
        "Exit codes: 0 verified (A_C Hurwitz, P > 0 solves the Lyapunov equation, the run "
        "completed and every proven bound held on the tail); 1 verification failed (reasons "
        "above); 2 bad input. Claims of the paper that the data contradict are reported below "
        "and do not change the exit code.")
    sections = []
    rows = [["Lambda1", par["Lambda1"]], ["Lambda2", par["Lambda2"]],
            ["T_E", ", ".join(rp.fmt(x) for x in par["T_E"])],
            ["Q diagonal", ", ".join(rp.fmt(x) for x in np.diag(par["Q"]))]]
    rows += [[f"plant {k}", val] for k, val in par["plant"].items()]
    rows += [[f"bounds {k}", f"[{rp.fmt(lo)}, {rp.fmt(hi)}]"]
             for k, (lo, hi) in par["bounds"].items()]
    rows += [[f"supervisor {k}", str(val)] for k, val in par["supervisor"].items()]
    sim = r["simulation"]
    if sim.get("simulated"):
        rows += [["engine", "native (in-process cores)"], ["steps", str(sim["steps"])],
                 ["final time", sim["final_time"]]]
    sections.append(("Set-up", rp.table(rows, header=["parameter", "value"])))

    body = rp.pre(ac["formula"])
    body += rp.matrix(ac["A_C"], row_labels=_STATES, col_labels=_STATES, digits=4,
                      caption="A_C (built with control.ss)")
    body += rp.table(_cplx_rows(ac["eigenvalues"], ac["natural_frequency"],
                                ac["damping_ratio"]),
                     header=["#", "eigenvalue", "natural frequency [rad/s]", "damping ratio"],
                     caption="Eigenvalues (control.damp)")
    body += ("<p>" + rp.badge(ac["hurwitz"], "Hurwitz", "not Hurwitz") + html.escape(
        f" max Re = {ac['max_real_part']:.6g}; decay rate {ac['decay_rate']:.6g} 1/s; the "
        f"roots of s^2 + L1 s + L2 agree to {ac['closed_form_max_abs_diff']:.2g}.") + "</p>")
    sections.append(("Error dynamics A_C (eq. 19)", body + figs.get("poles", "")))

    body = rp.pre(ly["equation"] + "\nclosed form per DOF (A = [[0, 1], [-L2, -L1]], "
                  "Q = diag(q_e, q_ed)):\n  p12 = q_e/(2 L2), p22 = (q_e/L2 + q_ed)/(2 L1), "
                  "p11 = L1 q_e/(2 L2) + (q_e + L2 q_ed)/(2 L1)")
    if ly.get("solvable"):
        body += rp.matrix(ly["P"], row_labels=_STATES, col_labels=_STATES, digits=5,
                          caption="P")
        rows = [
            ["residual ||P A_C + A_C^T P + Q||_F", ly["residual"]],
            ["relative residual (/ ||Q||_F)", ly["relative_residual"]],
            ["symmetry max|P - P^T|", ly["symmetry_error"]],
            ["positive definite", rp.badge(ly["positive_definite"], "yes", "no")],
            ["eigenvalues of P", ", ".join(rp.fmt(x, 6) for x in ly["eigenvalues"])],
            ["||P||_2", ly["norm"]],
            ["condition number", ly["condition_number"]],
            ["max |P - scipy solve_continuous_lyapunov|", ly["scipy_max_abs_diff"]],
            ["max |P - Kronecker solve|", ly["kron_max_abs_diff"]],
            ["max |P - closed form|", ly.get("closed_form_max_abs_diff")],
            ["method", ly["method"]],
        ]
        body += rp.table(rows, header=["check", "value"], digits=4)
    else:
        body += rp.paragraph(ly.get("reason", "no solution"))
    sections.append(("Lyapunov equation (eq. 27)", body))

    if "chi" in r:
        c = r["chi"]
        body = rp.paragraph(c["definition"])
        body += rp.paragraph(
            f"Gamma = max ||Mh^-1|| over the box = {c['Gamma']:.6g} 1/kg; T_Emax = "
            f"||T_E|| = {c['T_E_max']:.6g}. The box is the candidate bounds, widened to contain "
            "every bank row; max ||Y e_phi|| over it is exact (rows of Y use disjoint "
            "parameters, and each row is largest at a corner).")
        rows = [[lv["name"], lv["formula"], lv["sup_run"], lv["sup_window"], lv["sup_tail"]]
                for lv in c["levels"].values()]
        body += rp.table(rows, header=["chi level", "formula", "sup over the run",
                                       "sup over the forcing window", "sup over the tail"])
        pw = c["pointwise"]
        le_sel = all(s["chi_le_selected_bound"] for s in pw.values())
        le_box = all(s["selected_bound_le_box_bound"] for s in pw.values())
        body += rp.paragraph(
            "Pointwise checks of eq. 29 at every sample (both sides): ||chi|| <= selected bound: "
            f"{le_sel}; selected bound <= box bound: {le_box}. Eq. 17 identity (chi from the "
            "regressor vs e_dd + L1 e_d + L2 e, at the supervisor's communication points): max "
            "relative "
            f"error {c['eq17_identity_max_rel_error']:.3g}.")
        sections.append(("chi and its bound (eq. 23, 29)", body + figs.get("chi", "")))

    if "bounds" in r:
        b = r["bounds"]
        tl = b["tail"]
        body = rp.paragraph(tl["definition"])
        body += rp.paragraph(
            f"Tail [{tl['t_tail']:.4g}, {tl['t_end']:.4g}] s, forcing window from "
            f"{tl['t_forcing']:.4g} s (tau = {tl['time_constant']:.4g} s, last switch "
            f"{tl['last_switch']:.4g} s). ||zeta(0)|| = {b['zeta_norm_initial']:.4g}, "
            f"max ||zeta|| over the run {b['zeta_norm_max_run']:.4g}, over the tail "
            f"{rp.fmt(b['zeta_norm_max_tail'])}. ||P B|| = {rp.fmt(b['norm_PB'])}, "
            f"sqrt(lambda_max(P)/lambda_min(P)) = {rp.fmt(b['level_set_factor'])}, "
            f"lambda_min(Q) = {b['lambda_min_Q']:.4g}, gamma_1 = "
            f"{r['peak_to_peak_gain']['gain']:.6g} (quadrature error "
            f"{r['peak_to_peak_gain']['quadrature_error_estimate']:.2g}).")
        rows = [[e_["name"], e_["formula"], e_["chi_source"] or "-", e_["chi_max"], e_["value"],
                 rp.badge(e_["valid"], "proven", "not a bound"), e_["zeta_tail_max"],
                 rp.badge(e_["held"], "held", "violated"), e_["ratio"]]
                for e_ in b["entries"]]
        body += rp.table(rows, header=["bound", "formula", "chi", "chi_max", "value", "status",
                                       "max ||zeta|| tail", "on the tail", "value / max"])
        body += "<ul>" + "".join(
            f"<li><b>{html.escape(e_['name'])}</b>: {html.escape(e_['assumptions'])}</li>"
            for e_ in b["entries"] if e_["chi_source"] in (None, "box")) + "</ul>"
        ft = b["finite_time_peak_to_peak"]
        body += ("<p>" + rp.badge(ft["held"], "held", "violated") + " " + html.escape(
            f"{ft['statement']}: max ||zeta|| / envelope = {ft['max_ratio']:.4g} from "
            f"t1 = {ft['t1']:.4g} s.") + "</p>")
        sections.append(("Ultimate bounds vs the simulated ||zeta|| (eq. 28-30)",
                         body + figs.get("zeta", "")))

    if "linearization" in r:
        li = r["linearization"]
        body = rp.paragraph(li["method"])
        body += rp.paragraph(
            f"Points t = {', '.join(rp.fmt(x) for x in li['t'])} s. Linearized plant vs "
            f"analytic Jacobian: max deviation {li['plant_jacobian_max_abs_diff']:.2g}; closed "
            f"loops: {li['closed_loop_jacobian_max_abs_diff']:.2g}; the linearized closed loop "
            f"with the true parameters equals A_C to "
            f"{li['true_parameters_jacobian_vs_A_C_max_abs_diff']:.2g} at every point.")
        mr = li["candidates_max_real_part"]
        bank = r["bank"]
        rows = [[i, *(rp.fmt(x, 5) for x in bank[i]), float(np.max(mr[i])),
                 float(np.min(mr[i])), rp.badge(bool(li["candidates_hurwitz_all"][i]),
                                                "yes", "no")]
                for i in range(len(mr))]
        body += rp.table(rows, header=["candidate", *PARAMETER_ORDER, "max Re (worst point)",
                                       "max Re (best point)", "Hurwitz at all points"])
        w = li["worst"]
        body += rp.paragraph(
            f"Worst case in the bank: max Re = {w['max_real_part']:.5g} (candidate "
            f"{w['candidate']}, t = {w['t']:.4g} s). Worst case over the whole candidate box "
            "(41 x 41 grid per DOF) at each point: "
            + ", ".join(rp.fmt(x, 5) for x in li["box_worst_max_real_part"])
            + f". Selected candidate at the points: {li['selected_at_points']}.")
        sections.append(("Linearized plant and candidate closed loops", body))

    if "claims" in r:
        rows = [[c["claim"], c["paper"], c["measured"], c["criterion"],
                 rp.badge(c["holds"])] for c in r["claims"]]
        body = rp.table(rows, header=["claim", "paper", "measured", "criterion", "verdict"])
        notes = [c for c in r["claims"] if c.get("note")]
        body += "<ul>" + "".join(f"<li><b>{html.escape(c['claim'])}</b>: "
                                 f"{html.escape(c['note'])}</li>" for c in notes) + "</ul>"
        sections.append(("The paper's claims", body + figs.get("costs", "")
                         + figs.get("errors", "")))
    sections.append(("What is and is not verified", rp.paragraph(
        "All analysis is of the continuous-time error dynamics of eq. 19 evaluated on the "
        "sampled simulation (plant RK4, force held over each supervisor step): chi is evaluated "
        "on both sides of each sample but not between samples; frozen-time linearizations are "
        "evidence, not a proof, for the time-varying switched loop; the claims are measured "
        "over the simulated horizon only.")))
    return rp.html_page("auvcosim stability verification", sections, intro=intro,
                        footer=f"auvcosim {__version__}; python-control analysis of section 4.4 "
                               "of Rasul and Mukherjee (JEMS 2024)")


def write_report(v: Verification, output_dir: Path) -> tuple[Path, Path]:
    """Write ``verification.json`` and ``index.html`` into ``output_dir``; return both paths."""
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    j = out / "verification.json"
    write_json(v.report, j, indent=1)
    h = out / "index.html"
    h.write_text(_html(v, _figures(v)))
    return j, h


def verify(
    system: str | Path | None = "ssp",
    *,
    settings: Iterable[str] = (),
    parameter_sets: Mapping[str, str | Path] | None = None,
    output_dir: Path = Path("build/verify"),
    q_diag=None,
    q_scale: float = 1.0,
    stop_time: float | None = None,
    tail_start: float | None = None,
    quiet: bool = False,
) -> int:
    """Run :func:`run_verification`, write the report and return the exit code (0 or 1).

    Bad input raises :class:`auvcosim.errors.InputError` (the CLI's exit code 2). On a failed
    verification a one-line reason is printed to stderr; otherwise (unless ``quiet``) one
    summary line to stdout.
    """
    v = run_verification("ssp" if system is None else system, settings=settings,
                         parameter_sets=parameter_sets, q_diag=q_diag, q_scale=q_scale,
                         stop_time=stop_time, tail_start=tail_start)
    j, h = write_report(v, output_dir)
    if v.failures:
        print(f"auvcosim verify: verification failed: {v.failures[0]}"
              + (f" (+{len(v.failures) - 1} more)" if len(v.failures) > 1 else "")
              + f"; report in {h}", file=sys.stderr)
    elif not quiet:
        held = [e for e in v.report["bounds"]["entries"] if e["valid"]]
        max_re = v.report["error_dynamics"]["max_real_part"]
        cond = v.report["lyapunov"]["condition_number"]
        print(f"auvcosim verify: A_C Hurwitz (max Re {max_re:.4g}), P > 0 (cond {cond:.4g}), "
              f"{sum(bool(e['held']) for e in held)}/{len(held)} proven bounds held; wrote {h} "
              f"and {j}")
    return v.exit_code

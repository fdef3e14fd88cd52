"""What the simulated loop did against the paper's lemmas: linearizations, costs, claims.

Pure section functions like those of :mod:`auvcosim.analysis.verify_sections` (each returns a
frozen record with ``to_json()``, none changes its inputs):

* :func:`linearization_section`: the plant and every candidate's closed loop (computed torque
  with ``(Mh_i, Dh_i)``) linearized at frozen times of the simulated trajectory, with the worst
  case over the candidate box (Lemma 2, feasibility), and the loop with the candidate actually
  in it at each point (per DOF, or a continuous candidate: not necessarily a bank row);
* :func:`costs_section`: every candidate's cost ``J_i(t)`` of eq. 31, its monotonicity
  (Lemma 4, cost detectability) and the sign of ``dJ_i/dt``;
* :func:`claims_section`: the paper's claims, each with a measured value, one criterion and a
  verdict (convergence in 7 s and finite switching from :mod:`auvcosim.analysis.claims`,
  monotone costs, feasibility, ``S_zeta`` of eq. 30, eq. 34). A claim that does not hold is a
  finding, not a failure of the verification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import stability as stab
from .claims import convergence, switching, verdict
from .verify_records import RunColumns, Setup
from .verify_sections import Chi, ErrorDynamics, Lyapunov, Signals, Tail

__all__ = [
    "LINEARIZATION_TIMES",
    "Linearization",
    "linearization_section",
    "Costs",
    "costs_section",
    "Claims",
    "s_zeta_radius",
    "claims_section",
]

#: Times at which the plant and the closed loops are linearized (clipped to the run).
LINEARIZATION_TIMES = (0.0, 0.01, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 20.0)


# ------------------------------------------------------------------------ linearization


@dataclass(frozen=True)
class Linearization:
    """Frozen-time linearizations (``checks``: the result of
    :func:`auvcosim.analysis.stability.linearized_checks`), the candidate in the loop at the
    points, the worst real part over the whole box and how far the loop with the true
    parameters is from ``A_C``."""

    checks: dict[str, Any]
    selected_at_points: list[int]
    box_worst_max_real_part: list[float]
    true_parameters_jacobian_vs_A_C_max_abs_diff: float
    #: the candidate actually in the loop at each point (:func:`stability.in_loop_checks`), its
    #: bank row per DOF (-1: continuous) and its parameters
    in_loop: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        lin = self.checks
        return {
            "method": "frozen-time: control.nlsys(plant.dynamics) closed with each candidate's "
                      "computed torque (reference and T_E held), control.linearize about "
                      "(eta, eta_d) of the simulated trajectory; cross-checked with the "
                      "analytic Jacobian",
            "t": lin["t"],
            "plant": lin["plant"],
            "plant_jacobian_max_abs_diff": max(r["jacobian_max_abs_diff"]
                                               for r in lin["plant"]),
            "candidates_max_real_part": lin["candidates"]["max_real_part"],
            "candidates_eigenvalues": lin["candidates"]["eigenvalues"],
            "candidates_hurwitz_all": lin["candidates"]["hurwitz_all"],
            "closed_loop_jacobian_max_abs_diff": lin["candidates"]["jacobian_max_abs_diff"],
            "worst": lin["worst"],
            "selected_at_points": self.selected_at_points,
            "box_worst_max_real_part": self.box_worst_max_real_part,
            "true_parameters_jacobian_vs_A_C_max_abs_diff":
                self.true_parameters_jacobian_vs_A_C_max_abs_diff,
            "in_loop": self.in_loop,
        }


def _linearization_points(run: RunColumns, t_e: np.ndarray) -> list[dict[str, Any]]:
    """The points of :data:`LINEARIZATION_TIMES` within the run, its end and the first five
    switches, each with ``t``, ``x = (eta, eta_d)``, ``T``, ``T_E``, ``ref`` and its index."""
    t = run.t
    times = sorted({*(x for x in LINEARIZATION_TIMES if x <= t[-1]), float(t[-1]),
                    *run.switch_times()[:5]})
    idx = sorted({min(int(np.searchsorted(t, x - 1e-12)), len(t) - 1) for x in times})
    x = np.hstack([run.eta, run.eta_d])
    ref = np.hstack([run.eta_des, run.eta_des_d, run.eta_des_dd])
    return [{"t": float(t[k]), "x": x[k], "T": run.T[k], "T_E": t_e, "ref": ref[k], "index": k}
            for k in idx]


def linearization_section(run: RunColumns, setup: Setup, error_dynamics: ErrorDynamics,
                          chi: Chi) -> Linearization:
    """Linearize the plant and every candidate's loop at the points of the run; the loop with
    the true parameters must be ``A_C`` (a cross-check of the model, eq. 19)."""
    points = _linearization_points(run, setup.t_e)
    l1, l2 = setup.lambda1, setup.lambda2
    lin = stab.linearized_checks(setup.plant, run.bank, l1, l2, points)
    true_sys = stab.closed_loop_system(setup.plant, setup.phi, l1, l2)
    true_diff = max(float(np.max(np.abs(stab.control.linearize(
        true_sys, p["x"], np.concatenate([p["ref"], p["T_E"]])).A - error_dynamics.A)))
        for p in points)
    box_worst = [stab.box_worst_real_part(setup.plant, chi.box_lo, chi.box_hi, l1, l2,
                                          p["x"][4:]) for p in points]
    idx = [p["index"] for p in points]
    in_loop = {"method": "the same frozen-time linearization with the parameters in the loop at "
                         "each point (per DOF they may come from different bank rows, or from "
                         "no row: continuous minimisation)",
               **stab.in_loop_checks(setup.plant, run.phi_hat[idx], l1, l2, points),
               "rows_per_dof": run.selected_dof[idx], "parameters": run.phi_hat[idx]}
    return Linearization(checks=lin,
                         selected_at_points=[int(run.selected[p["index"]]) for p in points],
                         box_worst_max_real_part=box_worst,
                         true_parameters_jacobian_vs_A_C_max_abs_diff=true_diff,
                         in_loop=in_loop)


# -------------------------------------------------------------------------------- costs


@dataclass(frozen=True)
class Costs:
    """The bank's costs: monotonicity per candidate, final and largest ``J_i``, the median
    fraction of points where ``dJ_i/dt < 0``, and ``r_err = ||r_f - eta_des||`` of the
    candidate in the loop per point (eq. 34)."""

    n_candidates: int
    alpha: float
    rho: float
    monotonicity: dict[str, Any]
    J_final: np.ndarray
    J_max: np.ndarray
    derivative_negative_fraction_median: float
    r_err: np.ndarray
    #: the bank was refined during the run: a row's history holds several candidates
    refined: bool = False

    def to_json(self) -> dict[str, Any]:
        out = {
            "n_candidates": self.n_candidates, "alpha": self.alpha, "rho": self.rho,
            "monotonicity": self.monotonicity,
            "J_final": self.J_final,
            "J_max": self.J_max,
            "derivative_negative_fraction_median": self.derivative_negative_fraction_median,
        }
        if self.refined:
            out["note"] = REFINED_NOTE
        return out


#: What the cost histories mean when the bank was refined during the run.
REFINED_NOTE = ("the bank was refined during the run (refine_period > 0): the history of a bank "
                "row holds the costs of the candidates that held that row in turn (each drawn "
                "with its whole-history cost), and the bank shown is the final one")


def costs_section(run: RunColumns, signals: Signals, refined: bool = False) -> Costs:
    """Eq. 31 is a ratio, ``dJ/dt = (|e|^2 + alpha |T|^2 - J |r|^2) / (int |r|^2 + rho)``:
    count where its numerator is negative, beside the monotonicity of the recorded ``J_i``.
    ``refined``: the bank changed during the run (said in the section and the claim)."""
    c = run.costs
    mono = stab.cost_monotonicity(run.t, c.J)
    jdot_num = c.e2 + run.alpha * np.sum(run.T * run.T, axis=1)[:, None] - c.J * c.r2
    jdot_frac = float(np.median(np.mean(jdot_num[1:] < 0, axis=0)))
    return Costs(n_candidates=run.n_candidates, alpha=run.alpha, rho=run.rho,
                 monotonicity=mono, J_final=c.J[-1], J_max=c.J.max(axis=0),
                 derivative_negative_fraction_median=jdot_frac,
                 r_err=np.linalg.norm(c.E_sel - signals.e, axis=1), refined=refined)


# ------------------------------------------------------------------------------- claims


@dataclass(frozen=True)
class Claims:
    """The paper's claims in report order, each a dict with ``key``, ``claim``, ``paper``,
    ``measured``, ``criterion``, ``holds`` and ``verdict`` (and an optional ``note``)."""

    entries: list[dict[str, Any]]

    def to_json(self) -> list[dict[str, Any]]:
        return self.entries


def _claim_monotone(costs: Costs) -> dict[str, Any]:
    mono, n, jdot_frac = costs.monotonicity, costs.n_candidates, \
        costs.derivative_negative_fraction_median
    viol = mono["n_violating"]
    worst = int(np.argmax(mono["max_relative_drawdown"]))
    frac_dec = float(np.median(mono["fraction_decreasing"]))
    return {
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
                "upper bound on dJ/dt and does not show monotonicity"
                + (f"; {REFINED_NOTE}" if costs.refined else ""),
    }


def _claim_feasibility(lin: dict[str, Any] | None, n: int) -> dict[str, Any]:
    n_stab = int(np.sum(lin["candidates"]["hurwitz_all"])) if lin else 0
    return {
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
    }


def _claim_s_zeta(zeta_norm: np.ndarray, s_zeta: float) -> dict[str, Any]:
    sup_all = float(np.max(zeta_norm))
    ok = sup_all <= s_zeta
    return {
        "key": "s_zeta",
        "claim": "the system lies in S_zeta = {||zeta|| <= 2 Gamma ||P|| / lambda_min(Q)} "
                 "(section 4.4, eq. 30)",
        "paper": f"||zeta|| <= {s_zeta:.4g} (as printed)",
        "measured": f"sup ||zeta(t)|| over the run = {sup_all:.4g} (||zeta(0)|| = "
                    f"{zeta_norm[0]:.4g})",
        "criterion": "holds if ||zeta(t)|| <= 2 Gamma ||P|| / lambda_min(Q) for all t",
        "holds": bool(ok), "verdict": verdict(ok),
    }


def _claim_eq34(t: np.ndarray, r_err: np.ndarray, tail: Tail) -> dict[str, Any]:
    tail_max = float(np.max(r_err[t >= tail.t_tail]))
    ok = tail_max <= 1e-3
    return {
        "key": "eq34",
        "claim": "eq. 34: lim ||r_f - eta_des|| = 0 for the final candidate's fictitious "
                 "reference r_f",
        "paper": "0",
        "measured": f"max over the tail {tail_max:.3g} m, final {r_err[-1]:.3g} m",
        "criterion": "holds if ||r_f - eta_des|| <= 1 mm over the tail",
        "note": "for the candidate in the loop eq. 20 reduces to r_dd + L1 r_d + L2 r = "
                "eta_des_dd + L1 eta_des_d + L2 eta_des, so r_f -> eta_des by construction "
                "(whatever the tracking error); the residual is the sampled filter's",
        "holds": bool(ok), "verdict": verdict(ok),
    }


def s_zeta_radius(lyapunov: Lyapunov, gamma: float) -> float:
    """The radius of ``S_zeta`` as printed in eq. 30, ``2 Gamma ||P|| / lambda_min(Q)``
    (``inf`` without a positive definite ``P``)."""
    if not lyapunov.proven:
        return math.inf
    return 2.0 * gamma * lyapunov.solution["norm"] / float(np.min(np.linalg.eigvalsh(lyapunov.Q)))


def claims_section(run: RunColumns, signals: Signals, tail: Tail, linearization: Linearization,
                   costs: Costs, s_zeta: float) -> Claims:
    """The paper's claims measured on the run (eq. 34 only when the run has a tail)."""
    t = run.t
    tail_mask = t >= tail.t_tail if not tail.empty else t >= t[-1]
    n = run.n_candidates
    entries = [convergence(t, signals.e, tail_mask), switching(t, run.selected, n),
               _claim_monotone(costs), _claim_feasibility(linearization.checks, n),
               _claim_s_zeta(signals.zeta_norm, s_zeta)]
    if not tail.empty:
        entries.append(_claim_eq34(t, costs.r_err, tail))
    return Claims(entries=entries)

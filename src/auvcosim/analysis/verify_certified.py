"""The report's certified section: a-priori bounds (:mod:`auvcosim.analysis.certified`) against
what the loop did.

:func:`certified_section` builds the loop's per-DOF description from the set-up (plant,
candidate in the loop, gains, step, reference, disturbance bounds), certifies the three
statements and the closed-form cross-check, simulates the box's corners for statements 2 and 3
(the fixed-candidate loop of :func:`auvcosim.analysis.certified.simulate_fixed`, from the run's
state at the start of the statement) and compares each bound with the simulated tail.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.parameters import PARAMETER_ORDER, vector
from ..model.plant import substeps
from ..model.variables import DOF
from . import certified as cb
from .verify_records import RunColumns, Setup
from .verify_sections import Signals, Tail

__all__ = ["TARGETS", "Certified", "LoopInputs", "certified_section", "N_SIGMA", "N_HOLDER",
           "disturbance_from", "current_check"]

#: The current's deviation bound, in standard deviations of the Gauss-Markov current.
N_SIGMA = 4.0
#: The current's Hoelder constant ``rho = N_HOLDER sigma sqrt(2 / tau)``: increments over a lag
#: ``d`` have the standard deviation ``sigma sqrt(2 d / tau)`` (for ``d << tau``), and the
#: largest ratio over a 20 s run sampled at 1 ms stays near ``sqrt(2 ln(T/h))`` = 4.5 (Levy's
#: modulus of continuity): 6 leaves a margin. The report checks both on the run's current.
N_HOLDER = 6.0
#: The targets the report measures itself against (issue: certified bounds that are tight).
TARGETS = {"statement_1_zeta": 1.1, "statement_1_dof_xy": 1.3, "statements_2_3_zeta": 1.1,
           "cross_check_zeta": 2.0, "seconds": 2.0}
#: The simulations' floor [m, m/s]: a position of 10 m moves by ``h e_d`` per step, which rounds
#: away below ulp(10) / 2, so a simulated error below this is rounding, not dynamics (a bound
#: below it is compared with the floor and no ratio is given).
FLOOR = 1e-11
#: Starts of the statement tried after the last switch [s after it; the first is the sample
#: after the switch's, where the new candidate's force acts for sure] (each one whose trapping
#: condition holds gives a valid bound; the report keeps their minimum).
START_OFFSETS = (1e-9, 1.0, 4.0)


def disturbance_from(setup: Setup, environment: dict[str, Any] | None,
                     te_bound: np.ndarray | None, current_bound: np.ndarray | None,
                     te_connected: bool, current_connected: bool) -> cb.Disturbance:
    """The disturbance's description: ``T_E0`` from the plant's unconnected ``TE*`` inputs,
    ``T_b`` from ``--te-bound`` or the waves of the Environment's parameters, the mean current
    from its ``vc_*_mean`` (or the plant's unconnected ``vc_*`` inputs) and its deviation bound
    from ``--current-bound`` or ``N_SIGMA * current_sigma``."""
    te0 = np.zeros(4) if te_connected else np.asarray(setup.t_e, dtype=float)
    teb = np.zeros(4)
    mean = np.zeros(4)
    cbnd = np.zeros(4)
    rate = np.full(4, math.inf)
    src = []
    plant_vc = setup.plant_inputs
    if environment is not None and current_connected:
        mean[:3] = [float(environment[f"vc_{d}_mean"]) for d in ("x", "y", "z")]
        sigma, tau = float(environment["current_sigma"]), float(environment["current_tau"])
        cbnd[:3] = N_SIGMA * sigma
        if sigma > 0:
            rate[:3] = N_HOLDER * sigma * math.sqrt(2.0 / tau)
        src.append(f"current: mean from the Environment, deviation <= {N_SIGMA:g} sigma, "
                   f"|c(t) - c(s)| <= {N_HOLDER:g} sigma sqrt(2 |t - s| / tau)")
    elif not current_connected:
        mean[:3] = [float(plant_vc.get(f"vc_{d}", 0.0)) for d in ("x", "y", "z")]
    if environment is not None and te_connected and float(environment["Hs"]) > 0:
        from ..model.environment import draw_waves

        w = draw_waves(float(environment["Hs"]), float(environment["Tp"]),
                       float(environment["gamma"]), int(environment["n_waves"]),
                       (float(environment["wave_band_min"]), float(environment["wave_band_max"])),
                       float(environment["wave_direction"]), int(environment["seed"]))
        acc = float(np.sum(w.w2a))  # sup of the fluid acceleration (at the surface, z >= 0)
        teb = np.array([float(environment["Mw11"]) * abs(w.cos_b) * acc,
                        float(environment["Mw22"]) * abs(w.sin_b) * acc,
                        float(environment["Mw33"]) * acc, 0.0])
        src.append("T_E: sum of the wave components' acceleration amplitudes at the surface")
    if te_bound is not None:
        teb = np.maximum(teb, te_bound)
        src.append("T_E: --te-bound")
    if current_bound is not None:
        cbnd[:3] = np.maximum(cbnd[:3], current_bound)
        src.append("current: --current-bound")
    return cb.Disturbance(te0=te0, te_bound=teb, current_mean=mean, current_bound=cbnd,
                          current_rate=rate, source="; ".join(src) or "none (calm water)")


def current_check(vc: np.ndarray, h: float, dist: cb.Disturbance) -> dict[str, Any]:
    """The run's current against the assumptions (an a-posteriori check of an assumption, not an
    input of the bound): its largest deviation from the mean, and its largest
    ``|c(t + d) - c(t)| / sqrt(d)`` over lags ``d = 2^j h`` up to about 1 s."""
    dev = vc - dist.current_mean[:3]
    out: dict[str, Any] = {"max_deviation": np.abs(dev).max(axis=0),
                           "bound": dist.current_bound[:3]}
    ratios = np.zeros(3)
    lag = 1
    while lag < len(vc) and lag * h <= 1.0:
        d = np.abs(vc[lag:] - vc[:-lag]).max(axis=0) / math.sqrt(lag * h)
        ratios = np.maximum(ratios, d)
        lag *= 2
    out["max_holder_ratio"] = ratios
    out["holder"] = dist.current_rate[:3]
    out["held"] = bool(np.all(out["max_deviation"] <= out["bound"] + 1e-15)
                       and np.all(ratios <= dist.current_rate[:3]))
    return out


@dataclass(frozen=True)
class Certified:
    """The section's JSON (``report``), its failures (a certified bound violated) and the
    arrays for a figure."""

    report: dict[str, Any]
    failures: list[str] = field(default_factory=list)


def _ratio(bound: float, sim: float) -> float | None:
    if not (math.isfinite(bound) and sim > 0):
        return None
    return bound / sim


def _entries(st: cb.Statement, sim_e: np.ndarray | None, sim_ed: np.ndarray | None,
             sim_z: float | None, tol: float) -> list[dict[str, Any]]:
    """Rows: per DOF ``e`` and ``e_d``, then ``||zeta||``: value, simulated, ratio, held
    (``sim_* = None``: nothing simulated to compare with, e.g. an empty tail)."""

    def row(quantity: str, dof: str | None, val: float | None, ult: float | None,
            sim: float | None) -> dict[str, Any]:
        ratio: float | None = None
        held: bool | None = None
        if val is not None and sim is not None:
            held = bool(sim <= val * (1 + tol) + FLOOR)
            ratio = _ratio(val, sim) if sim > FLOOR else None
        return {"quantity": quantity, "dof": dof, "value": val, "ultimate": ult,
                "simulated": sim, "ratio": ratio, "held": held}

    rows = []
    for i, b in enumerate(st.dofs):
        for what, j, sims in (("e", 0, sim_e), ("e_dot", 1, sim_ed)):
            rows.append(row(f"|{what}_{DOF[i]}|", DOF[i], b.tail[j] if b.certified else None,
                            b.ultimate[j] if b.certified else None,
                            None if sims is None else float(sims[i])))
    rows.append(row("||zeta||", None, st.zeta_tail if st.certified else None,
                    st.zeta_ultimate if st.certified else None, sim_z))
    return rows


def _tail_max(e: np.ndarray, ed: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Per DOF max |e|, |e_d| and max ||zeta|| (axis 0 time; optional batch axis 1: the max over
    the batch, ||zeta|| from the phase-wise worst per DOF)."""
    if e.ndim == 3:
        ae, aed = np.abs(e).max(axis=1), np.abs(ed).max(axis=1)  # (N, 4): worst row per DOF
        z = np.sqrt(np.sum(e**2 + ed**2, axis=2))  # each row's ||zeta||
        zmax_rows = float(z.max())
        # the worst combination of rows (the DOFs are decoupled): phase-wise worst per DOF
        zmax = float(np.sqrt(np.max(np.sum(np.max(e**2 + ed**2, axis=1), axis=1))))
        return ae.max(axis=0), aed.max(axis=0), max(zmax, zmax_rows)
    return np.abs(e).max(axis=0), np.abs(ed).max(axis=0), float(
        np.sqrt(np.sum(e**2 + ed**2, axis=1)).max())


def _starts(run: RunColumns, signals: Signals, tail: Tail, omega: float,
            k_start: int) -> list[cb.Start]:
    out = []
    t = run.t
    for off in START_OFFSETS:
        k = int(np.searchsorted(t, t[k_start] + off))
        if k >= len(t) or t[k] >= tail.t_tail - 1e-9:
            continue
        z = np.concatenate([signals.e[k], signals.e_d[k]])
        out.append((z, omega * float(t[k]), float(tail.t_tail - t[k])))
    return out


@dataclass(frozen=True)
class LoopInputs:
    """What the certified section reads of the run besides its columns: the supervisor's step
    ``h``, the run's ``algorithm`` and components' ``steps``, the ``reference``, the
    disturbance bounds ``dist``, whether the plant ``saturates`` (thruster limits) and the
    Environment's current ``(N, 3)`` when it is connected (``None``: not)."""

    h: float
    algorithm: str
    steps: dict[str, float]
    reference: cb.Reference
    dist: cb.Disturbance
    saturates: bool
    current: np.ndarray | None = None


def _nominal(setup: Setup, run: RunColumns) -> tuple[cb.Plant, cb.Candidate]:
    """The true plant and the candidate in the loop at the end of the run."""
    phi = run.phi_hat[-1]
    return (cb.Plant(M=vector(setup.plant, "M"), D=vector(setup.plant, "D")),
            cb.Candidate(Mh=phi[0::2], Dh=phi[1::2]))


def certified_section(setup: Setup, run: RunColumns, signals: Signals, tail: Tail,
                      inputs: LoopInputs, *, corners: bool = True) -> Certified:
    """Certify statements 1-3 and the cross-check; compare with the run and the corners."""
    h, algorithm, steps = inputs.h, inputs.algorithm, inputs.steps
    reference, dist, current = inputs.reference, inputs.dist, inputs.current
    plant, candidate = _nominal(setup, run)
    phi = run.phi_hat[-1]
    last = tail.last_switch
    k_start = int(np.searchsorted(run.t, last - 1e-12))
    base = {
        "definition": (
            "A priori: computed from the plant, the candidate in the loop, L1, L2, the step h "
            "over which the force is held, the reference and the disturbance bounds; no "
            "simulated value enters a bound. The statement starts after the last switch "
            f"(t = {last:.4g} s): from a state there (the run's, at the times tried) the "
            "trapping condition is checked, and each start at which it holds bounds the "
            f"error on the tail [t_tail, inf) = [{tail.t_tail:.4g} s, inf); the tightest is "
            "kept. 'ultimate' is the bound on limsup (t -> inf), which needs no state."),
        "before_the_statement": (
            f"Before t = {last:.4g} s the supervisor switches (finitely often, by the hysteresis "
            "rule); nothing is certified there: the run's max ||zeta|| over the whole run is in "
            "the paper's bounds section, and the error then is the transient from the initial "
            "state under the candidates in turn."),
        "assumptions": list(cb.ASSUMPTIONS),
        "disturbance": {**dist.to_json(), **(
            {"run_current_check": current_check(current, h, dist)}
            if current is not None and len(current) > 1 else {})},
        "h": h, "algorithm": algorithm, "steps": steps,
        "candidate": {p: float(v) for p, v in zip(PARAMETER_ORDER, phi, strict=True)},
        "targets": TARGETS,
    }
    covered = []
    if algorithm != "gauss-seidel":
        covered.append(f"the run uses the {algorithm} algorithm (the bound assumes Gauss-Seidel: "
                       "the force at t_k from the state at t_k)")
    if len(set(steps.values())) > 1:
        covered.append(f"the components' steps differ ({steps}): the bound assumes one step")
    if inputs.saturates:
        covered.append("the plant has thruster limits (the bound assumes none)")
    if covered:
        return Certified({**base, "status": "not covered", "reasons": covered,
                          "statements": []})
    loops = cb.dof_loops(plant, candidate, cb.ControlLaw(setup.lambda1, setup.lambda2, h),
                         reference, dist)
    starts = _starts(run, signals, tail, reference.omega, k_start)
    t0 = time.perf_counter()
    s1 = cb.certify_loop(loops, starts, "1: the candidate in the loop")
    box = {p: (float(lo), float(hi)) for p, (lo, hi) in setup.candidate_bounds().items()}
    s2 = cb.box_statement("2: any candidate in the box, nominal plant", loops, "candidate", box,
                          starts)
    s3 = cb.box_statement("3: any plant in the box, the candidate in the loop", loops, "plant",
                          box, starts)
    xc = [cb.cross_check(lp) for lp in loops]
    seconds = time.perf_counter() - t0
    # the run's tail
    mask = tail.tail_mask(run.t)
    se: np.ndarray | None = None
    sed: np.ndarray | None = None
    sz: float | None = None
    if mask.any():
        se, sed, sz = _tail_max(signals.e[mask], signals.e_d[mask])
    tol = 1e-9
    failures: list[str] = []
    statements = []
    for st in (s1,):
        ent = _entries(st, se, sed, sz, tol)
        statements.append({**st.to_json(), "compared_with": "the run's tail", "entries": ent})
    # the corners, from the run's state at the latest start
    corner_seconds = 0.0
    for st, which in ((s2, "candidate"), (s3, "plant")):
        js = st.to_json()
        if corners and starts and mask.any():
            tc = time.perf_counter()
            k = int(np.searchsorted(run.t, tail.t_tail - starts[-1][2] - 1e-12))
            ce, ced, rows = _corners(setup, which, box, run, k, tail, inputs)
            corner_seconds += time.perf_counter() - tc
            ent = _entries(st, *_tail_max(ce, ced), tol)
            mean = (" with the mean current (not its deviation)"
                    if np.any(dist.current_mean) else "")
            js.update({"compared_with": f"the box's corners simulated from the run's state at "
                                        f"t = {run.t[k]:.4g} s{mean}", "corners": rows,
                       "entries": ent})
        else:
            js.update({"compared_with": None, "entries": []})
        statements.append(js)
    for js in statements:
        for e in js["entries"]:
            if e["held"] is False:
                failures.append(f"certified bound violated: statement {js['name']}, "
                                f"{e['quantity']} simulated {e['simulated']:.6g} > bound "
                                f"{e['value']:.6g}")
    xrows = [{"dof": DOF[i], "e": x[0], "e_dot": x[1]} for i, x in enumerate(xc)]
    xz = math.sqrt(sum(x[0] ** 2 + x[1] ** 2 for x in xc))
    cross: dict[str, Any] = {"formula": (
        "continuous time: |e| <= G_e sup|u_ref|, |e_d| <= G_e sup|d/dt u_ref| (e = h_e * u_ref, "
        "e_d = h_e * d/dt u_ref), with u_ref = (1 - k) a_des - (Dh/M) f(v_des) + (D/M) "
        "f(v_des - m) - T_E0/M; plus the hold of u_held (a held mean h/2 sup|d/dt u_held| and a "
        "zero-mean sawtooth), the held feedback by small gain, the linear remainder "
        "2 |delta| V |e_d| and the disturbance bounds; not a certificate of the sampled loop's "
        "nonlinear remainder"),
        "dofs": xrows, "zeta_norm": xz, "simulated": sz,
        "ratio": None if sz is None else _ratio(xz, sz),
        "held": None if sz is None else bool(sz <= xz * (1 + tol))}
    report = {**base, "status": "computed", "statements": statements, "cross_check": cross,
              "seconds": seconds, "corner_seconds": corner_seconds,
              "targets_met": _targets(statements, cross, seconds)}
    return Certified(report, failures)


def _corners(setup: Setup, which: str, box: dict[str, tuple[float, float]], run: RunColumns,
             k: int, tail: Tail, inputs: LoopInputs
             ) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """The four corners (mass, damping) per DOF, simulated together from the run's state at
    sample ``k`` (DOFs are decoupled: row j uses corner j in every DOF)."""
    h, dist = inputs.h, inputs.dist
    plant, candidate = _nominal(setup, run)
    lo = {p: box[p][0] for p in PARAMETER_ORDER}
    hi = {p: box[p][1] for p in PARAMETER_ORDER}
    rows: list[dict[str, Any]] = []
    mm, dd = [], []
    for m_end in (lo, hi):
        for d_end in (lo, hi):
            mm.append(vector(m_end, "M"))
            dd.append(vector(d_end, "D"))
            rows.append({"M": "min" if m_end is lo else "max",
                         "D": "min" if d_end is lo else "max"})
    mm_a, dd_a = np.array(mm), np.array(dd)
    nb = len(rows)
    if which == "candidate":
        plants = cb.Plant(M=np.tile(plant.M, (nb, 1)), D=np.tile(plant.D, (nb, 1)))
        candidates = cb.Candidate(Mh=mm_a, Dh=dd_a)
    else:
        plants = cb.Plant(M=mm_a, D=dd_a)
        candidates = cb.Candidate(Mh=np.tile(candidate.Mh, (nb, 1)),
                                  Dh=np.tile(candidate.Dh, (nb, 1)))
    n_int = substeps(h, float(setup.plant_inputs.get("h_int", h)))
    window = cb.FixedRun(stop_time=float(run.t[-1]), eta0=run.eta[k], eta_d0=run.eta_d[k],
                         start=k, record_from=tail.t_tail, n_int=n_int)
    _, e, ed = cb.simulate_fixed(plants, candidates,
                                 cb.ControlLaw(setup.lambda1, setup.lambda2, h),
                                 inputs.reference, window, te=dist.te0,
                                 current=dist.current_mean)
    for j, r in enumerate(rows):
        r["zeta_norm"] = float(np.sqrt(np.sum(e[:, j] ** 2 + ed[:, j] ** 2, axis=1)).max())
    return e, ed, rows


def _targets(statements: list[dict[str, Any]], cross: dict[str, Any], seconds: float
             ) -> list[dict[str, Any]]:
    """Each target of :data:`TARGETS`: the measured figure and whether it is met."""
    out = []

    def zeta(js: dict[str, Any]) -> dict[str, Any] | None:
        return next((e for e in js["entries"] if e["dof"] is None), None)

    s1 = statements[0]
    z1 = zeta(s1)
    out.append({"target": "statement 1: ||zeta|| bound within 1.1x of the simulated tail max, "
                          "and holds", "limit": TARGETS["statement_1_zeta"],
                "measured": z1["ratio"] if z1 else None,
                "met": bool(z1 and z1["ratio"] is not None and z1["held"]
                            and z1["ratio"] <= TARGETS["statement_1_zeta"])})
    for d in ("x", "y"):
        e = next((e for e in s1["entries"] if e["quantity"] == f"|e_{d}|"), None)
        out.append({"target": f"statement 1: |e_{d}| within 1.3x and holds",
                    "limit": TARGETS["statement_1_dof_xy"],
                    "measured": e["ratio"] if e else None,
                    "met": bool(e and e["ratio"] is not None and e["held"]
                                and e["ratio"] <= TARGETS["statement_1_dof_xy"])})
    for js in statements[1:]:
        z = zeta(js) if js["entries"] else None
        out.append({"target": f"statement {js['name'][:1]}: ||zeta|| within 1.1x of the worst "
                              "corner", "limit": TARGETS["statements_2_3_zeta"],
                    "measured": z["ratio"] if z else None,
                    "met": bool(z and z["ratio"] is not None and z["held"]
                                and z["ratio"] <= TARGETS["statements_2_3_zeta"])})
    out.append({"target": "cross-check: ||zeta|| within 2x of the simulated tail max",
                "limit": TARGETS["cross_check_zeta"], "measured": cross["ratio"],
                "met": bool(cross["ratio"] is not None and cross["held"]
                            and cross["ratio"] <= TARGETS["cross_check_zeta"])})
    out.append({"target": "bounds computed in under 2 s", "limit": TARGETS["seconds"],
                "measured": seconds, "met": bool(seconds < TARGETS["seconds"])})
    return out

"""The stability argument of the paper's section 4.4, one pure function per report section.

Each section function takes what it needs (records of :mod:`auvcosim.analysis.verify_records`
or of an earlier section), changes none of it and returns a frozen record; ``to_json()`` gives
the section's part of ``verification.json``, ``failures`` what the section found to fail
verification (the orchestrator, :func:`auvcosim.analysis.verify.run_verification`, collects
them).

* :func:`error_dynamics_section`: ``zeta_dot = A_C zeta + B w`` of eq. 19 with
  ``A_C = [[0, I], [-L2 I, -L1 I]]``, its poles and the Hurwitz verdict;
* :func:`lyapunov_section`: ``P A_C + A_C^T P = -Q`` (eq. 27), with its closed form per DOF;
* :func:`tail_section`: the tail ``[t_tail, t_end]`` on which ultimate bounds are tested and
  the forcing window before it;
* :func:`error_signals`: ``zeta = [e; e_d]`` and the measured forcing ``e_dd + L1 e_d + L2 e``
  on both sides of each sample;
* :func:`chi_section`: chi of eq. 23 against both sides of its bound, eq. 29;
* :func:`gain_section`, :func:`peak_to_peak_envelope`: ``gamma_1 = int ||e^{A_C t} B|| dt``
  and the finite-time peak-to-peak envelope;
* :func:`bounds_section`: the paper's eq. 30 and the proven ultimate bounds against the
  simulated ``||zeta||`` on the tail;
* :func:`series_section`: the thinned series the report keeps.

The linearizations, the costs and the paper's claims are in
:mod:`auvcosim.analysis.verify_claims`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..model.controller import error_poles
from ..model.parameters import PARAMETER_ORDER, vector
from ..model.variables import DOF
from . import stability as stab
from .verify_records import RunColumns, Setup

__all__ = [
    "LYAPUNOV_RTOL",
    "TAIL_TIME_CONSTANTS",
    "STATES",
    "ErrorDynamics",
    "error_dynamics_section",
    "Lyapunov",
    "lyapunov_section",
    "Tail",
    "tail_section",
    "Signals",
    "error_signals",
    "ChiLevel",
    "Chi",
    "chi_section",
    "Gain",
    "gain_section",
    "Envelope",
    "peak_to_peak_envelope",
    "Bounds",
    "bounds_section",
    "Series",
    "series_section",
]

#: Largest accepted ``||P A + A^T P + Q||_F / ||Q||_F`` and ``max|P - P_scipy| / ||P||``.
LYAPUNOV_RTOL = 1e-9
#: Time constants of ``A_C`` between the last switch and the start of the tail, and between the
#: start of the forcing window and the start of the tail.
TAIL_TIME_CONSTANTS = 10.0
#: Names of the states of ``zeta = [e; e_d]``.
STATES = [f"e_{d}" for d in DOF] + [f"e_{d}_dot" for d in DOF]


# ------------------------------------------------------------------ error dynamics A_C


@dataclass(frozen=True)
class ErrorDynamics:
    """``A_C`` of eq. 19 as ``control.ss`` (``system``), its poles (``poles``: the result of
    :func:`auvcosim.analysis.stability.pole_analysis`) and the roots of ``s^2 + L1 s + L2``."""

    lambda1: float
    lambda2: float
    system: Any
    poles: dict[str, Any]
    closed_form_poles: np.ndarray
    closed_form_max_abs_diff: float
    failures: list[str] = field(default_factory=list)

    @property
    def A(self) -> np.ndarray:
        return np.asarray(self.system.A)

    @property
    def B(self) -> np.ndarray:
        return np.asarray(self.system.B)

    @property
    def hurwitz(self) -> bool:
        return bool(self.poles["hurwitz"])

    @property
    def decay_rate(self) -> float:
        return float(self.poles["decay_rate"])

    def to_json(self) -> dict[str, Any]:
        p = self.poles
        return {
            "formula": "zeta_dot = A_C zeta + B w, zeta = [e; e_d], A_C = [[0, I], [-L2 I, "
                       "-L1 I]], B = [0; I] (paper eq. 19, 23)",
            "Lambda1": self.lambda1, "Lambda2": self.lambda2,
            "A_C": self.system.A, "B": self.system.B, "states": STATES,
            "eigenvalues": p["eigenvalues"],
            "natural_frequency": p["natural_frequency"],
            "damping_ratio": p["damping_ratio"],
            "max_real_part": p["max_real_part"],
            "decay_rate": p["decay_rate"],
            "hurwitz": p["hurwitz"],
            "closed_form_poles": self.closed_form_poles,
            "closed_form_max_abs_diff": self.closed_form_max_abs_diff,
        }


def error_dynamics_section(lambda1: float, lambda2: float) -> ErrorDynamics:
    """``A_C`` from the gains, its eigenvalues (``control.damp``) and the closed-form poles.

    A non-Hurwitz ``A_C`` is a failure (then nothing is simulated: the supervisor refuses gains
    ``<= 0``)."""
    sys_ = stab.error_system(lambda1, lambda2)
    poles = stab.pole_analysis(sys_)
    closed = np.sort_complex(np.tile(error_poles(lambda1, lambda2), 4).astype(complex))
    diff = float(np.max(np.abs(np.sort_complex(poles["eigenvalues"]) - closed)))
    failures = []
    if not poles["hurwitz"]:
        bad = [f"{n} = {v:g}" for n, v in (("Lambda1", lambda1), ("Lambda2", lambda2)) if v <= 0]
        failures.append(
            f"A_C is not Hurwitz (max Re(eig) = {poles['max_real_part']:.4g})"
            + (f": {' and '.join(bad)} must be > 0" if bad else "")
            + "; the loop was not simulated")
    return ErrorDynamics(lambda1=lambda1, lambda2=lambda2, system=sys_, poles=poles,
                         closed_form_poles=closed, closed_form_max_abs_diff=diff,
                         failures=failures)


# -------------------------------------------------------------- Lyapunov equation, eq. 27


@dataclass(frozen=True)
class Lyapunov:
    """``P`` with its checks (``solution``: the result of
    :func:`auvcosim.analysis.stability.solve_lyapunov`), the weight ``Q`` and, for a diagonal
    ``Q``, the closed-form ``P``."""

    solution: dict[str, Any]
    Q: np.ndarray
    closed_form_P: np.ndarray | None = None
    closed_form_max_abs_diff: float | None = None
    failures: list[str] = field(default_factory=list)

    @property
    def proven(self) -> bool:
        """``P`` exists and is positive definite: ``V = zeta^T P zeta`` is a Lyapunov function."""
        return bool(self.solution.get("solvable") and self.solution["positive_definite"])

    def to_json(self) -> dict[str, Any]:
        out = {**self.solution, "Q": self.Q,
               "equation": "P A_C + A_C^T P = -Q, solved as P = control.lyap(A_C.T, Q)"}
        if self.closed_form_P is not None:
            out["closed_form_P"] = self.closed_form_P
            out["closed_form_max_abs_diff"] = self.closed_form_max_abs_diff
        return out


def _lyapunov_failures(ly: dict[str, Any]) -> list[str]:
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


def lyapunov_section(A: np.ndarray, Q: np.ndarray, lambda1: float,
                     lambda2: float) -> Lyapunov:
    """Solve ``P A_C + A_C^T P = -Q`` and check it; failures: no solution, ``P`` not positive
    definite, a relative residual or a difference to scipy's solution above
    :data:`LYAPUNOV_RTOL`."""
    ly = stab.solve_lyapunov(A, Q)
    closed = diff = None
    if ly.get("solvable") and np.allclose(Q, np.diag(np.diag(Q))):
        q = np.diag(Q)
        closed = np.zeros_like(Q)
        for i in range(4):
            blk = stab.lyapunov_closed_form(lambda1, lambda2, q[i], q[4 + i])
            closed[np.ix_([i, 4 + i], [i, 4 + i])] = blk
        diff = float(np.max(np.abs(ly["P"] - closed)))
    return Lyapunov(solution=ly, Q=Q, closed_form_P=closed, closed_form_max_abs_diff=diff,
                    failures=_lyapunov_failures(ly))


# ------------------------------------------------------------------- tail, error signals


@dataclass(frozen=True)
class Tail:
    """The tail ``[t_tail, t_end]`` on which ultimate bounds are tested and the forcing window
    ``[t_forcing, t_end]`` over which ``chi_max`` is taken (``empty``: no tail in the run)."""

    t_tail: float
    t_end: float
    t_forcing: float
    time_constant: float
    last_switch: float
    rule: str
    empty: bool
    definition: str

    def tail_mask(self, t: np.ndarray) -> np.ndarray:
        return t >= self.t_tail - 1e-12

    def window_mask(self, t: np.ndarray) -> np.ndarray:
        return t >= self.t_forcing - 1e-12

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def tail_section(t: np.ndarray, switch_times: list[float], decay_rate: float,
                 tail_start: float | None) -> Tail:
    """The tail: from ``tail_start`` if given, else from ``max(second half of the run, last
    switch + TAIL_TIME_CONSTANTS / decay rate)``; the forcing window starts
    :data:`TAIL_TIME_CONSTANTS` time constants of ``A_C`` before it."""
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
    return Tail(
        t_tail=t_tail, t_end=t_end, t_forcing=max(t0, t_tail - settle), time_constant=tau,
        last_switch=last_switch, rule=how, empty=bool(t_tail >= t_end),
        definition=(
            f"Ultimate bounds are statements about t -> inf; they are tested on the tail "
            f"[t_tail, t_end] with t_tail = {how}. chi_max is the sup of ||chi|| over the "
            f"forcing window [t_tail - {TAIL_TIME_CONSTANTS:g} tau, t_end] (tau = 1/decay "
            "rate of A_C), so forcing from before the window has decayed by e^-10 when the "
            "tail starts."
        ),
    )


@dataclass(frozen=True)
class Signals:
    """The tracking error ``e = eta_des - eta``, ``zeta = [e; e_d]`` and the measured forcing
    ``w = e_dd + L1 e_d + L2 e`` on both sides of each sample (N points).

    At a sample the force jumps: ``eta_dd_minus`` is the plant's output (the force of the step
    before; at ``t0``, where no force acted before, the right-hand value), ``eta_dd_plus =
    M^-1 (T + T_E - D|eta_d|eta_d)`` the acceleration with the force applied from the sample
    on. ``w_norm`` is the larger of ``||w_minus||`` and ``||w_plus||``.
    """

    t: np.ndarray
    e: np.ndarray
    e_d: np.ndarray
    zeta: np.ndarray
    zeta_norm: np.ndarray
    e_norm: np.ndarray
    eta_dd_minus: np.ndarray
    eta_dd_plus: np.ndarray
    w_minus: np.ndarray
    w_plus: np.ndarray
    w_norm: np.ndarray


def error_signals(run: RunColumns, setup: Setup) -> Signals:
    """:class:`Signals` from the simulated columns and the true plant."""
    l1, l2 = setup.lambda1, setup.lambda2
    M, D = vector(setup.plant, "M"), vector(setup.plant, "D")
    v, a_des = run.eta_d, run.eta_des_dd
    e, ed = run.eta_des - run.eta, run.eta_des_d - run.eta_d
    zeta = np.hstack([e, ed])
    a_plus = (run.T + setup.t_e - D * np.abs(v) * v) / M
    a_minus = run.eta_dd.copy()
    w_minus = a_des - a_minus + l1 * ed + l2 * e
    a_minus[0] = a_plus[0]  # no force acted before t0: only the right-hand value exists
    w_minus[0] = a_des[0] - a_plus[0] + l1 * ed[0] + l2 * e[0]
    w_plus = a_des - a_plus + l1 * ed + l2 * e
    return Signals(
        t=run.t, e=e, e_d=ed, zeta=zeta, zeta_norm=np.linalg.norm(zeta, axis=1),
        e_norm=np.linalg.norm(e, axis=1), eta_dd_minus=a_minus, eta_dd_plus=a_plus,
        w_minus=w_minus, w_plus=w_plus,
        w_norm=np.maximum(np.linalg.norm(w_minus, axis=1), np.linalg.norm(w_plus, axis=1)),
    )


# ----------------------------------------------------------------- chi, eq. 23 and eq. 29


@dataclass(frozen=True)
class ChiLevel:
    """One level of ``||chi||``: its sup over the run, the forcing window and the tail, and
    whether it covers the measured forcing over the window (a bound computed from it is proven
    only then)."""

    name: str
    formula: str
    sup_window: float
    sup_run: float
    sup_tail: float | None
    covers_measured: bool


@dataclass(frozen=True)
class Chi:
    """chi of eq. 23 against its bound, eq. 29: ``Gamma``, ``T_Emax``, the candidate box
    ``[box_lo, box_hi]`` (the supervisor's bounds widened to contain every bank row), the
    levels ``box``, ``selected``, ``measured``, the eq. 17 identity and the pointwise checks;
    ``bound_selected`` and ``bound_box`` per point (the larger of both sides)."""

    gamma: float
    t_e_max: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    phi: np.ndarray
    levels: dict[str, ChiLevel]
    eq17_identity_max_rel_error: float
    pointwise: dict[str, dict[str, bool]]
    bound_selected: np.ndarray
    bound_box: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {
            "definition": "chi = [0; w], w = -Mh^-1 (Y e_phi + T_E), e_phi = phi_hat - phi; Y "
                          "from the simulated eta_d and eta_dd (eq. 36). At each sample the "
                          "force jumps, so eta_dd and chi are evaluated on both sides (eta_dd(t-) "
                          "is the plant's output, eta_dd(t+) = M^-1 (T + T_E - D|eta_d|eta_d)) "
                          "and the larger is used",
            "Gamma": self.gamma, "T_E_max": self.t_e_max,
            "box_lo": self.box_lo, "box_hi": self.box_hi, "phi": self.phi,
            "levels": {k: asdict(lv) for k, lv in self.levels.items()},
            "eq17_identity_max_rel_error": self.eq17_identity_max_rel_error,
            "pointwise": self.pointwise,
        }


def _chi_levels(bound_box: np.ndarray, bound_sel: np.ndarray, w_norm: np.ndarray,
                win: np.ndarray, tm: np.ndarray) -> dict[str, ChiLevel]:
    texts = {
        "box": ("a priori worst case over the candidate box (the paper's eq. 29)",
                "Gamma (max_{phi_hat in box} ||Y e_phi|| + T_Emax), Gamma = 1/min(M_ii,min)",
                bound_box),
        "selected": ("the paper's bound for the candidate in the loop",
                     "||Mh^-1|| (||Y e_phi|| + T_Emax)", bound_sel),
        "measured": ("measured forcing of the error dynamics",
                     "||e_dd + L1 e_d + L2 e|| (= ||chi|| of eq. 23)", w_norm),
    }
    return {k: ChiLevel(name=name, formula=formula, sup_window=float(np.max(arr[win])),
                        sup_run=float(np.max(arr)),
                        sup_tail=float(np.max(arr[tm])) if tm.any() else None,
                        covers_measured=bool(np.all(arr[win] >= w_norm[win])))
            for k, (name, formula, arr) in texts.items()}


def chi_section(run: RunColumns, setup: Setup, signals: Signals, tail: Tail) -> Chi:
    """chi on both sides of each sample (:func:`auvcosim.analysis.stability.chi_terms`), its
    levels over the forcing window and the tail, and the pointwise checks of eq. 29."""
    sb = setup.candidate_bounds()
    lo = np.minimum([sb[p][0] for p in PARAMETER_ORDER], run.bank.min(axis=0))
    hi = np.maximum([sb[p][1] for p in PARAMETER_ORDER], run.bank.max(axis=0))
    phi = setup.phi
    cm = stab.chi_terms(run.eta_d, signals.eta_dd_minus, phi, run.phi_hat, lo, hi, setup.t_e)
    cp = stab.chi_terms(run.eta_d, signals.eta_dd_plus, phi, run.phi_hat, lo, hi, setup.t_e)
    bound_sel = np.maximum(cm["bound_selected"], cp["bound_selected"])
    bound_box = np.maximum(cm["bound_box"], cp["bound_box"])
    # eq. 17 holds where the force was just computed from the state: the supervisor's points
    fresh = run.costs.fresh
    w_plus = signals.w_plus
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
    levels = _chi_levels(bound_box, bound_sel, signals.w_norm, tail.window_mask(run.t),
                         tail.tail_mask(run.t))
    return Chi(gamma=cm["gamma"], t_e_max=cm["t_e_max"], box_lo=lo, box_hi=hi, phi=phi,
               levels=levels, eq17_identity_max_rel_error=ident, pointwise=pointwise,
               bound_selected=bound_sel, bound_box=bound_box)


# ------------------------------------------------------------- ultimate bounds, eq. 28-30


@dataclass(frozen=True)
class Gain:
    """``gamma_1 = int_0^inf ||e^{A_C t} B||_2 dt`` with ``sigma(t) = ||e^{A_C t} B||_2``."""

    gain: float
    t_final: float
    quadrature_error_estimate: float
    t: np.ndarray
    sigma: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {
            "gain": self.gain, "t_final": self.t_final,
            "quadrature_error_estimate": self.quadrature_error_estimate,
            "formula": "gamma_1 = int_0^inf ||e^{A_C t} B||_2 dt (control.impulse_response)",
        }


def gain_section(error_dynamics: ErrorDynamics) -> Gain:
    """The peak-to-peak gain of ``A_C`` (:func:`auvcosim.analysis.stability.peak_to_peak_gain`)."""
    g = stab.peak_to_peak_gain(error_dynamics.system)
    return Gain(gain=g["gain"], t_final=g["t_final"],
                quadrature_error_estimate=g["quadrature_error_estimate"], t=g["t"],
                sigma=g["sigma"])


@dataclass(frozen=True)
class Envelope:
    """The finite-time check ``||zeta(t)|| <= ||e^{A_C (t - t1)}|| ||zeta(t1)|| + gamma_1
    sup_{[t1, t]} ||chi||`` on ``t >= t1``: the envelope on ``t``, its largest ratio and
    verdict."""

    t1: float
    t: np.ndarray
    envelope: np.ndarray
    max_ratio: float
    held: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "statement": "||zeta(t)|| <= ||e^{A_C (t - t1)}|| ||zeta(t1)|| + gamma_1 "
                         "sup_{[t1, t]} ||chi|| for t >= t1 = start of the forcing window "
                         "(measured chi)",
            "t1": self.t1, "max_ratio": self.max_ratio, "held": self.held,
        }


def peak_to_peak_envelope(A: np.ndarray, t: np.ndarray, zeta: np.ndarray, w_norm: np.ndarray,
                          gain: float, k0: int) -> Envelope:
    """:class:`Envelope` from ``t1 = t[k0]`` on (uniform grid)."""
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
    return Envelope(t1=float(t[k0]), t=tt, envelope=env, max_ratio=float(np.max(ratio)),
                    held=bool(np.all(z <= env * (1 + 1e-9))))


@dataclass(frozen=True)
class Bounds:
    """Every bound of :func:`auvcosim.analysis.stability.ultimate_bounds` per chi level
    (``entries``, each with its verdict on the tail) and the finite-time envelope."""

    tail: Tail
    zeta_norm_max_run: float
    zeta_norm_initial: float
    zeta_norm_max_tail: float | None
    norm_PB: float | None
    level_set_factor: float | None
    lambda_min_Q: float
    entries: list[dict[str, Any]]
    envelope: Envelope
    failures: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "tail": self.tail.to_json(),
            "zeta_definition": "zeta = [eta_des - eta; eta_des_dot - eta_dot] from the result "
                               "columns",
            "zeta_norm_max_run": self.zeta_norm_max_run,
            "zeta_norm_initial": self.zeta_norm_initial,
            "zeta_norm_max_tail": self.zeta_norm_max_tail,
            "norm_PB": self.norm_PB,
            "level_set_factor": self.level_set_factor,
            "lambda_min_Q": self.lambda_min_Q,
            "entries": self.entries,
            "finite_time_peak_to_peak": self.envelope.to_json(),
        }


def _bound_entries(lyapunov: Lyapunov, B: np.ndarray, levels: dict[str, ChiLevel],
                   gamma: float, gain: float) -> list[dict[str, Any]]:
    """The literal eq. 30 first, then every other bound for each chi level (none without a
    positive definite ``P``)."""
    if not lyapunov.proven:
        return []
    ly, Q = lyapunov.solution, lyapunov.Q
    lit = stab.ultimate_bounds(ly, Q, B, 0.0, gamma, gain)[0]
    out = [{**lit, "chi_source": None, "chi_max": None}]
    for src, lvl in levels.items():
        for b in stab.ultimate_bounds(ly, Q, B, lvl.sup_window, gamma, gain):
            if b["key"] != "paper_eq30_literal":
                out.append({**b, "chi_source": src, "chi_max": lvl.sup_window})
    return out


def _tested(entry: dict[str, Any], zeta_tail_max: float | None,
            levels: dict[str, ChiLevel]) -> tuple[dict[str, Any], list[str]]:
    """``entry`` with its verdict on the tail (a new dict) and its failure, if a proven bound
    was violated."""
    b = {**entry, "zeta_tail_max": zeta_tail_max}
    if zeta_tail_max is None:
        b["held"], b["ratio"] = None, None
    else:
        b["held"] = bool(zeta_tail_max <= b["value"])
        b["ratio"] = b["value"] / zeta_tail_max if zeta_tail_max > 0 else math.inf
    if b["chi_source"] is not None and not levels[b["chi_source"]].covers_measured:
        b["valid"] = False
        b["assumptions"] = b["assumptions"] + ("; NOT proven here: this chi level is below the "
                                               "measured forcing somewhere in the window")
    if b["valid"] and b["held"] is False:
        return b, [f"proven bound violated: {b['name']} ({b['chi_source']} chi) = "
                   f"{b['value']:.4g} < max ||zeta|| on the tail {zeta_tail_max:.4g}"]
    return b, []


def bounds_section(*, signals: Signals, tail: Tail, chi: Chi, gain: Gain, lyapunov: Lyapunov,
                   error_dynamics: ErrorDynamics) -> Bounds:
    """The ultimate bounds against the simulated ``||zeta||`` on the tail.

    Failures: a proven bound below ``max ||zeta||`` on the tail, no tail in the run, the
    finite-time envelope violated."""
    t, zeta_norm = signals.t, signals.zeta_norm
    tm = tail.tail_mask(t)
    zeta_tail_max = float(np.max(zeta_norm[tm])) if tm.any() else None
    entries, failures = [], []
    for b in _bound_entries(lyapunov, error_dynamics.B, chi.levels, chi.gamma, gain.gain):
        entry, found = _tested(b, zeta_tail_max, chi.levels)
        entries.append(entry)
        failures += found
    if tail.empty:
        failures.append(f"no tail to test the ultimate bounds on: it would start at "
                        f"{tail.t_tail:.4g} s, after the end of the run ({tail.t_end:.4g} "
                        "s); simulate longer")
    k_w = int(np.argmax(tail.window_mask(t)))
    env = peak_to_peak_envelope(error_dynamics.A, t, signals.zeta, signals.w_norm, gain.gain,
                                k_w)
    if not env.held:
        failures.append(f"finite-time peak-to-peak envelope violated (max ratio "
                        f"{env.max_ratio:.4g})")
    ly, ok = lyapunov.solution, lyapunov.proven
    return Bounds(
        tail=tail, zeta_norm_max_run=float(np.max(zeta_norm)),
        zeta_norm_initial=float(zeta_norm[0]), zeta_norm_max_tail=zeta_tail_max,
        norm_PB=float(np.linalg.norm(ly["P"] @ error_dynamics.B, 2)) if ok else None,
        level_set_factor=math.sqrt(ly["lambda_max"] / ly["lambda_min"]) if ok else None,
        lambda_min_Q=float(np.min(np.linalg.eigvalsh(lyapunov.Q))),
        entries=entries, envelope=env, failures=failures,
    )


# ------------------------------------------------------------------------------- series


@dataclass(frozen=True)
class Series:
    """Every ``stride``-th point of the signals the report keeps (about 2000 points)."""

    stride: int
    t: np.ndarray
    zeta_norm: np.ndarray
    e_norm: np.ndarray
    chi_measured: np.ndarray
    chi_selected_bound: np.ndarray
    chi_box_bound: np.ndarray
    selected: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {
            "stride": self.stride, "note": f"every {self.stride}th recorded point",
            "t": self.t, "zeta_norm": self.zeta_norm, "e_norm": self.e_norm,
            "chi_measured": self.chi_measured, "chi_selected_bound": self.chi_selected_bound,
            "chi_box_bound": self.chi_box_bound, "selected": self.selected,
        }


def series_section(run: RunColumns, signals: Signals, chi: Chi) -> Series:
    """The thinned series of ``||zeta||``, ``||e||``, the chi levels and the selection."""
    s = max(1, len(run.t) // 2000)
    return Series(stride=s, t=run.t[::s], zeta_norm=signals.zeta_norm[::s],
                  e_norm=signals.e_norm[::s], chi_measured=signals.w_norm[::s],
                  chi_selected_bound=chi.bound_selected[::s], chi_box_bound=chi.bound_box[::s],
                  selected=run.selected[::s])

"""python-control checks of the paper's stability argument (section 4.4, eq. 19 and 23-34).

The tracking error ``e = eta_des - eta`` of the computed-torque loop with candidate parameters
``phi_hat`` obeys (paper's eq. 17-19, 23)

    zeta_dot = A_C zeta + B w,   zeta = [e; e_d],   A_C = [[0, I], [-L2 I, -L1 I]],
    B = [0; I],   w = -Mh^-1 (Y(eta_d, eta_dd) e_phi + T_E),   e_phi = phi_hat - phi,

so the paper's ``chi`` is ``B w`` and ``||chi|| = ||w||``. This module builds ``A_C`` with
python-control, solves ``P A_C + A_C^T P = -Q`` (``control.lyap(A_C.T, Q)``: python-control
solves ``A X + X A^T + Q = 0``), evaluates the paper's chi bound and the ultimate bounds that
follow from ``V = zeta^T P zeta``, the peak-to-peak gain of the error filter, frozen-time
linearizations of the plant and of every candidate's closed loop, and the monotonicity of the
costs (cost detectability, Lemma 4).

All functions are pure (inputs in, numbers out). Only this module and
:mod:`auvcosim.analysis.verify` import python-control; the FMU cores never do.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence

import control
import numpy as np
import scipy.integrate
import scipy.linalg

from ..errors import WeightError
from ..model.controller import computed_torque
from ..model.parameters import D_COLUMNS, M_COLUMNS, PARAMETER_ORDER, finite_float, vector
from ..model.plant import dynamics as plant_dynamics
from ..model.variables import DOF

__all__ = [
    "WeightError",
    "weight_matrix",
    "check_weight",
    "error_matrix",
    "input_matrix",
    "error_system",
    "pole_analysis",
    "lyapunov_closed_form",
    "solve_lyapunov",
    "regressor",
    "gamma_box",
    "chi_terms",
    "peak_to_peak_gain",
    "ultimate_bounds",
    "plant_system",
    "plant_jacobian",
    "closed_loop_system",
    "closed_loop_jacobian",
    "linearized_checks",
    "in_loop_checks",
    "box_worst_real_part",
    "cost_monotonicity",
]

_M, _D = list(M_COLUMNS), list(D_COLUMNS)


# ------------------------------------------------------------------------------ the weight Q


def _numbers(q, name: str) -> list[float]:
    if isinstance(q, str):
        parts = [p for p in q.replace(";", ",").split(",") if p.strip()]
    else:
        parts = list(np.atleast_1d(np.asarray(q, dtype=object)).ravel())
    out = []
    for i, p in enumerate(parts):
        try:
            out.append(finite_float(p))
        except ValueError as exc:
            raise WeightError(f"{name}: entry {i + 1}: {exc}") from None
    return out


def weight_matrix(q_diag=None, q_scale: float = 1.0, n_dof: int = 4,
                  name: str = "Q (q_diag)") -> np.ndarray:
    """The Lyapunov weight ``Q = q_scale * diag(q)`` for ``zeta = [e; e_d]``.

    Parameters
    ----------
    q_diag : None, str or sequence of float
        ``None``: identity. One value: ``q I``. Two values ``q_e, q_ed``: ``q_e`` on every
        position error, ``q_ed`` on every velocity error. ``2 n_dof`` values: the whole
        diagonal in the order of ``zeta``. A string is a comma-separated list.
    q_scale : float
        Factor on the whole matrix (> 0).
    n_dof : int
        Degrees of freedom (``zeta`` has ``2 n_dof`` entries).
    name : str
        How the weight is named in error messages.

    Returns
    -------
    numpy.ndarray
        ``(2 n_dof, 2 n_dof)`` diagonal, positive definite.

    Raises
    ------
    WeightError
        A wrong number of entries, a non-number, or an entry ``<= 0`` (then ``Q`` is not
        positive definite).
    """
    scale = _numbers([q_scale], "Q (q_scale)")[0]
    if scale <= 0:
        raise WeightError(f"Q (q_scale) = {scale} must be > 0 (Q must be positive definite)")
    n = 2 * n_dof
    if q_diag is None:
        values = [1.0] * n
    else:
        values = _numbers(q_diag, name)
        if len(values) == 1:
            values = values * n
        elif len(values) == 2:
            values = [values[0]] * n_dof + [values[1]] * n_dof
        elif len(values) != n:
            raise WeightError(f"{name}: expected 1, 2 or {n} values, got {len(values)}")
    for i, v in enumerate(values):
        if v <= 0:
            raise WeightError(f"{name}: entry {i + 1} = {v} must be > 0 "
                              "(Q must be positive definite)")
    return check_weight(scale * np.diag(values), name)


def check_weight(Q, name: str = "Q") -> np.ndarray:
    """Return ``Q`` as a float array if finite, square, symmetric and positive definite.

    Raises
    ------
    WeightError
        Naming ``name`` and what is wrong (one line).
    """
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[0] != Q.shape[1]:
        raise WeightError(f"{name}: must be a square matrix, got shape {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise WeightError(f"{name}: has non-finite entries")
    scale = max(1.0, float(np.max(np.abs(Q))))
    if np.max(np.abs(Q - Q.T)) > 1e-12 * scale:
        raise WeightError(f"{name}: not symmetric")
    lam = float(np.min(np.linalg.eigvalsh(Q)))
    if lam <= 0:
        raise WeightError(f"{name}: not positive definite (smallest eigenvalue {lam:g})")
    return Q


# ---------------------------------------------------------------------- A_C of eq. 19 and 23


def error_matrix(lambda1: float, lambda2: float, n_dof: int = 4) -> np.ndarray:
    """``A_C = [[0, I], [-L2 I, -L1 I]]`` of the paper's eq. 19 in ``zeta = [e; e_d]``."""
    eye, zero = np.eye(n_dof), np.zeros((n_dof, n_dof))
    return np.block([[zero, eye], [-float(lambda2) * eye, -float(lambda1) * eye]])


def input_matrix(n_dof: int = 4) -> np.ndarray:
    """``B = [0; I]``: ``chi = B w`` enters only the velocity-error rows (eq. 23)."""
    return np.vstack([np.zeros((n_dof, n_dof)), np.eye(n_dof)])




def error_system(lambda1: float, lambda2: float, n_dof: int = 4) -> control.StateSpace:
    """The error dynamics ``zeta_dot = A_C zeta + B w``, output ``zeta``, as ``control.ss``."""
    dofs = DOF[:n_dof] if n_dof <= 4 else tuple(str(i) for i in range(n_dof))
    states = [f"e_{d}" for d in dofs] + [f"e_{d}_dot" for d in dofs]
    return control.ss(
        error_matrix(lambda1, lambda2, n_dof), input_matrix(n_dof), np.eye(2 * n_dof),
        np.zeros((2 * n_dof, n_dof)), states=states, outputs=states,
        inputs=[f"w_{d}" for d in dofs], name="error_dynamics",
    )


def pole_analysis(sys: control.StateSpace) -> dict:
    """Eigenvalues of ``sys.A`` with the Hurwitz verdict, damping and natural frequency.

    Returns
    -------
    dict
        ``eigenvalues`` (complex array), ``max_real_part``, ``hurwitz`` (all real parts < 0),
        ``natural_frequency`` and ``damping_ratio`` (from ``control.damp``, same order as
        ``eigenvalues``), ``decay_rate`` (``-max_real_part``).
    """
    with np.errstate(invalid="ignore", divide="ignore"):  # a pole at 0 has no damping ratio
        wn, zeta, poles = control.damp(sys, doprint=False)
    poles = np.asarray(poles, dtype=complex)
    max_re = float(np.max(poles.real))
    return {
        "eigenvalues": poles,
        "max_real_part": max_re,
        "hurwitz": bool(max_re < 0),
        "natural_frequency": np.asarray(wn, dtype=float),
        "damping_ratio": np.asarray(zeta, dtype=float),
        "decay_rate": -max_re,
    }


# --------------------------------------------------------------------- the Lyapunov equation


def lyapunov_closed_form(lambda1: float, lambda2: float, q_e: float = 1.0,
                         q_ed: float = 1.0) -> np.ndarray:
    """Closed-form ``P`` of ``P A + A^T P = -diag(q_e, q_ed)`` for ``A = [[0, 1], [-L2, -L1]]``.

    With ``P = [[p1, p2], [p2, p3]]`` the three distinct entries of the equation read
    ``-2 L2 p2 = -q_e``, ``p1 - L1 p2 - L2 p3 = 0`` and ``2 (p2 - L1 p3) = -q_ed``, so

        p2 = q_e / (2 L2),  p3 = (q_e / L2 + q_ed) / (2 L1),
        p1 = L1 q_e / (2 L2) + (q_e + L2 q_ed) / (2 L1).
    """
    l1, l2 = float(lambda1), float(lambda2)
    p2 = q_e / (2.0 * l2)
    p3 = (q_e / l2 + q_ed) / (2.0 * l1)
    p1 = l1 * q_e / (2.0 * l2) + (q_e + l2 * q_ed) / (2.0 * l1)
    return np.array([[p1, p2], [p2, p3]])


def solve_lyapunov(A, Q) -> dict:
    """Solve ``P A + A^T P = -Q`` with python-control and check the solution.

    ``control.lyap(A, Q)`` solves ``A X + X A^T + Q = 0``; the paper's eq. 27 is that equation
    for ``A^T``, so ``P = control.lyap(A.T, Q)``. Cross-checks: ``scipy.linalg.
    solve_continuous_lyapunov(A.T, -Q)`` (python-control uses it when slycot is missing) and an
    independent Kronecker solve ``(A^T (x) I + I (x) A^T) vec P = -vec Q``.

    Returns
    -------
    dict
        ``solvable`` (False when two eigenvalues of ``A`` sum to zero: no unique solution,
        then only ``reason`` and ``eigenvalue_pair_sum_min`` are set), ``P``, ``residual``
        (Frobenius norm of ``P A + A^T P + Q``), ``relative_residual`` (over ``||Q||_F``),
        ``symmetry_error`` (``max |P - P^T|``), ``eigenvalues`` (of the symmetric part,
        ascending), ``positive_definite``, ``norm`` (``||P||_2``), ``condition_number``,
        ``lambda_min``, ``lambda_max``, ``scipy_max_abs_diff``, ``kron_max_abs_diff``,
        ``method``.
    """
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    lam = np.linalg.eigvals(A)
    pair = float(np.min(np.abs(lam[:, None] + lam[None, :])))
    scale = max(1.0, float(np.max(np.abs(lam))))
    out: dict = {"eigenvalue_pair_sum_min": pair}
    if pair <= 1e-10 * scale:
        out.update(solvable=False, reason="two eigenvalues of A_C sum to zero "
                   f"(min |l_i + l_j| = {pair:.3g}): the Lyapunov equation has no unique solution")
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            P = np.asarray(control.lyap(A.T, Q), dtype=float)
        except (RuntimeWarning, ValueError, np.linalg.LinAlgError) as exc:
            out.update(solvable=False, reason=f"control.lyap failed: {exc}")
            return out
    P_scipy = scipy.linalg.solve_continuous_lyapunov(A.T, -Q)
    n = len(A)
    K = np.kron(A.T, np.eye(n)) + np.kron(np.eye(n), A.T)
    P_kron = np.linalg.solve(K, -Q.ravel()).reshape(n, n)
    residual = P @ A + A.T @ P + Q
    sym = 0.5 * (P + P.T)
    eig = np.linalg.eigvalsh(sym)
    pd = bool(eig[0] > 0)
    out.update(
        solvable=True,
        method="control.lyap(A_C.T, Q) (python-control " + control.__version__ + ")",
        P=P,
        residual=float(np.linalg.norm(residual)),
        relative_residual=float(np.linalg.norm(residual) / np.linalg.norm(Q)),
        symmetry_error=float(np.max(np.abs(P - P.T))),
        eigenvalues=eig,
        positive_definite=pd,
        norm=float(np.linalg.norm(P, 2)),
        condition_number=float(eig[-1] / eig[0]) if pd else math.inf,
        lambda_min=float(eig[0]),
        lambda_max=float(eig[-1]),
        scipy_max_abs_diff=float(np.max(np.abs(P - P_scipy))),
        kron_max_abs_diff=float(np.max(np.abs(P - P_kron))),
    )
    return out


# -------------------------------------------------------------------- chi and the bounds


def regressor(eta_d, eta_dd) -> np.ndarray:
    """The regressor ``Y`` of the paper's eq. 36 (``Y phi = M eta_dd + D |eta_d| eta_d``).

    Parameters
    ----------
    eta_d, eta_dd : array_like, shape (4,) or (N, 4)

    Returns
    -------
    numpy.ndarray, shape (N, 4, 8)
        Columns in ``PARAMETER_ORDER`` (M11, D11, M22, D22, ...): row ``i`` holds
        ``eta_dd_i`` under ``Mii`` and ``|eta_d_i| eta_d_i`` under ``Dii``.
    """
    v = np.atleast_2d(np.asarray(eta_d, dtype=float))
    a = np.atleast_2d(np.asarray(eta_dd, dtype=float))
    Y = np.zeros((len(v), 4, 8))
    for i in range(4):
        Y[:, i, _M[i]] = a[:, i]
        Y[:, i, _D[i]] = np.abs(v[:, i]) * v[:, i]
    return Y


def gamma_box(m_lower) -> float:
    """``Gamma = max ||Mh^-1||_2`` over a box of diagonal ``Mh`` with lower bounds ``m_lower``.

    ``||diag(m)^-1||_2 = 1 / min m``, largest at the smallest lower bound (the paper's eq. 12).
    """
    return 1.0 / float(np.min(np.asarray(m_lower, dtype=float)))


def chi_terms(eta_d, eta_dd, phi, phi_hat, box_lo, box_hi, t_e) -> dict:
    """The paper's chi (eq. 23) and both sides of its bound (eq. 29) along a trajectory.

    Parameters
    ----------
    eta_d, eta_dd : array_like, shape (N, 4)
        Measured velocity and acceleration.
    phi : array_like, shape (8,)
        True plant parameters (``PARAMETER_ORDER``).
    phi_hat : array_like, shape (N, 8) or (8,)
        Parameters of the candidate in the loop at each point.
    box_lo, box_hi : array_like, shape (8,)
        The candidate box.
    t_e : array_like, shape (4,)
        The (constant) disturbance ``T_E``.

    Returns
    -------
    dict
        ``chi`` (N, 4): ``w = -Mh^-1 (Y e_phi + T_E)``; ``chi_norm``; ``Y_e_phi_norm``;
        ``bound_selected``: ``||Mh^-1|| (||Y e_phi|| + ||T_E||)`` for the candidate in the loop;
        ``Y_e_phi_box``: ``max ||Y e_phi||`` over every ``phi_hat`` in the box (exact: the rows
        of ``Y`` use disjoint parameters, and ``|a eM + b eD|`` is largest at a corner);
        ``bound_box``: ``Gamma (max_box ||Y e_phi|| + ||T_E||)``; ``gamma``; ``t_e_max``.
    """
    v = np.atleast_2d(np.asarray(eta_d, dtype=float))
    a = np.atleast_2d(np.asarray(eta_dd, dtype=float))
    phi = np.asarray(phi, dtype=float)
    phi_hat = np.broadcast_to(np.asarray(phi_hat, dtype=float), (len(v), 8))
    lo, hi = np.asarray(box_lo, dtype=float), np.asarray(box_hi, dtype=float)
    t_e = np.asarray(t_e, dtype=float)
    Y = regressor(v, a)
    e_phi = phi_hat - phi
    ye = np.einsum("nij,nj->ni", Y, e_phi)
    mh = phi_hat[:, _M]
    chi = -(ye + t_e) / mh
    te_max = float(np.linalg.norm(t_e))
    bound_sel = np.max(1.0 / mh, axis=1) * (np.linalg.norm(ye, axis=1) + te_max)
    gam = gamma_box(lo[_M])
    vv = np.abs(v) * v
    worst = np.zeros_like(a)
    for i in range(4):
        for em in (lo[_M[i]] - phi[_M[i]], hi[_M[i]] - phi[_M[i]]):
            for ed in (lo[_D[i]] - phi[_D[i]], hi[_D[i]] - phi[_D[i]]):
                worst[:, i] = np.maximum(worst[:, i], np.abs(a[:, i] * em + vv[:, i] * ed))
    ye_box = np.linalg.norm(worst, axis=1)
    return {
        "chi": chi,
        "chi_norm": np.linalg.norm(chi, axis=1),
        "Y_e_phi_norm": np.linalg.norm(ye, axis=1),
        "bound_selected": bound_sel,
        "Y_e_phi_box": ye_box,
        "bound_box": gam * (ye_box + te_max),
        "gamma": gam,
        "t_e_max": te_max,
    }


def peak_to_peak_gain(sys: control.StateSpace, n_points: int = 6001, decades: float = 30.0,
                      max_points: int = 200001) -> dict:
    """``gamma_1 = int_0^inf ||C e^{A t} B||_2 dt`` from ``control.impulse_response``.

    For ``zeta_dot = A zeta + B w`` this is the induced gain from ``sup ||w(t)||_2`` to
    ``sup ||zeta(t)||_2`` (Young's inequality): ``||zeta(t)|| <= ||e^{A (t - t1)}|| ||zeta(t1)||
    + gamma_1 sup_{[t1, t]} ||w||``. The integral is Simpson's rule over ``[0, decades /
    decay rate]`` (the neglected tail is below ``e^-decades`` of the peak) on a grid that
    resolves the fastest mode (step <= 0.02 / max |eig|, at most ``max_points`` samples).

    Returns
    -------
    dict
        ``gain``, ``t`` and ``sigma`` (``||C e^{A t} B||_2`` on the grid), ``t_final``,
        ``quadrature_error_estimate`` (difference to Simpson on every second sample).
        ``gain`` is ``inf`` when ``A`` is not Hurwitz.
    """
    lam = np.linalg.eigvals(sys.A)
    rate = -float(np.max(lam.real))
    if rate <= 0:
        return {"gain": math.inf, "t": np.zeros(0), "sigma": np.zeros(0), "t_final": math.inf,
                "quadrature_error_estimate": math.nan}
    t_final = decades / rate
    # resolve the fastest mode too (at most max_points samples)
    n = max(n_points, min(max_points, math.ceil(t_final * float(np.max(np.abs(lam))) / 0.02)))
    n += (n + 1) % 2  # odd, for Simpson's rule
    t = np.linspace(0.0, t_final, n)
    resp = control.impulse_response(sys, timepts=t)
    y = np.asarray(resp.outputs).reshape(sys.noutputs, sys.ninputs, len(t))
    sigma = np.linalg.norm(np.transpose(y, (2, 0, 1)), ord=2, axis=(1, 2))
    gain = float(scipy.integrate.simpson(sigma, x=t))
    coarse = float(scipy.integrate.simpson(sigma[::2], x=t[::2]))
    return {"gain": gain, "t": t, "sigma": sigma, "t_final": t_final,
            "quadrature_error_estimate": abs(gain - coarse)}


def ultimate_bounds(lyap: Mapping, Q, B, chi_max: float, gamma: float,
                    gain_l1: float) -> list[dict]:
    """The paper's bound (eq. 30) and the bounds that the Lyapunov argument really gives.

    Parameters
    ----------
    lyap : mapping
        The result of :func:`solve_lyapunov` (``P`` positive definite).
    Q, B : array_like
        The weight and the input matrix of ``chi = B w``.
    chi_max : float
        ``sup ||chi(t)||`` over the window the bound is applied to.
    gamma : float
        The paper's ``Gamma`` (``max ||Mh^-1||``).
    gain_l1 : float
        :func:`peak_to_peak_gain`.

    Returns
    -------
    list of dict
        Each with ``key``, ``name``, ``formula``, ``assumptions``, ``valid`` (True if it is a
        proven ultimate bound on ``||zeta||`` given ``||chi|| <= chi_max``) and ``value``.
    """
    P = np.asarray(lyap["P"])
    lq = float(np.min(np.linalg.eigvalsh(np.asarray(Q, dtype=float))))
    norm_p = float(lyap["norm"])
    norm_pb = float(np.linalg.norm(P @ np.asarray(B), 2))
    kappa = math.sqrt(lyap["lambda_max"] / lyap["lambda_min"])
    return [
        {
            "key": "paper_eq30_literal",
            "name": "paper eq. 30 as printed",
            "formula": "2 Gamma ||P|| / lambda_min(Q)",
            "assumptions": "as printed: the factor ||Y e_phi|| + T_Emax of eq. 29 is dropped, so "
                           "the value has units of 1/kg and does not depend on the data; not a "
                           "bound on ||zeta||",
            "valid": False,
            "value": 2.0 * gamma * norm_p / lq,
        },
        {
            "key": "paper_eq30_chi",
            "name": "paper eq. 30 with chi restored",
            "formula": "2 ||P|| chi_max / lambda_min(Q)",
            "assumptions": "the radius outside which dV/dt < 0 (eq. 28-29 with ||chi|| <= "
                           "chi_max); trajectories can leave this ball by the level-set factor "
                           "sqrt(lambda_max(P)/lambda_min(P)), so it is not an ultimate bound",
            "valid": False,
            "value": 2.0 * norm_p * chi_max / lq,
        },
        {
            "key": "lyapunov_correct",
            "name": "correct ultimate bound (Khalil Thm 4.18)",
            "formula": "sqrt(lambda_max(P)/lambda_min(P)) * 2 ||P|| chi_max / lambda_min(Q)",
            "assumptions": "V = zeta^T P zeta, dV/dt <= -lambda_min(Q)||zeta||^2 + 2||P|| "
                           "||chi|| ||zeta||; ||chi(t)|| <= chi_max on the window; limit as "
                           "t -> inf (theta -> 1)",
            "valid": True,
            "value": kappa * 2.0 * norm_p * chi_max / lq,
        },
        {
            "key": "lyapunov_PB",
            "name": "tighter Lyapunov bound with ||P B||",
            "formula": "sqrt(lambda_max(P)/lambda_min(P)) * 2 ||P B|| chi_max / lambda_min(Q)",
            "assumptions": "as above, using chi = B w (only the velocity-error rows are forced): "
                           "2 zeta^T P chi <= 2 ||P B|| ||w|| ||zeta||, and ||P B|| <= ||P||",
            "valid": True,
            "value": kappa * 2.0 * norm_pb * chi_max / lq,
        },
        {
            "key": "peak_to_peak",
            "name": "peak-to-peak (impulse response L1) bound",
            "formula": "int_0^inf ||e^{A_C t} B||_2 dt * chi_max",
            "assumptions": "linear error filter zeta_dot = A_C zeta + B w, ||w(t)|| <= chi_max on "
                           "the window; the initial-condition term ||e^{A_C (t-t1)}|| "
                           "||zeta(t1)|| decays to zero; independent of Q",
            "valid": True,
            "value": float(gain_l1) * chi_max,
        },
    ]


# ---------------------------------------------------------------- linearized plant and loops


def _plant_params(params: Mapping) -> dict:
    return {p: float(params[p]) for p in PARAMETER_ORDER}


def plant_system(plant_params: Mapping) -> control.NonlinearIOSystem:
    """The plant as ``control.nlsys`` from :func:`auvcosim.model.plant.dynamics`.

    States ``[eta, eta_d]``, inputs ``[T, T_E]``, outputs the states.
    """
    names = [f"{d}" for d in DOF] + [f"{d}_dot" for d in DOF]
    return control.nlsys(
        plant_dynamics, None, states=names, outputs=names,
        inputs=[f"T{d}" for d in DOF] + [f"TE{d}" for d in DOF],
        params=_plant_params(plant_params), name="plant",
    )


def plant_jacobian(plant_params: Mapping, eta_d) -> tuple[np.ndarray, np.ndarray]:
    """Analytic ``(A, B)`` of the plant about velocity ``eta_d``.

    ``A = [[0, I], [0, -2 diag(D |eta_d| / M)]]``, ``B = [[0, 0], [M^-1, M^-1]]``.
    """
    M, D = vector(plant_params, "M"), vector(plant_params, "D")
    v = np.asarray(eta_d, dtype=float)
    A = np.zeros((8, 8))
    A[:4, 4:] = np.eye(4)
    A[4:, 4:] = np.diag(-2.0 * D * np.abs(v) / M)
    B = np.zeros((8, 8))
    B[4:, :4] = np.diag(1.0 / M)
    B[4:, 4:] = np.diag(1.0 / M)
    return A, B


def _closed_loop_rhs(t, x, u, params):
    T = computed_torque(params["Mh"], params["Dh"], params["Lambda1"], params["Lambda2"],
                        x[:4], x[4:], u[0:4], u[4:8], u[8:12])
    return plant_dynamics(t, x, np.concatenate([T, u[12:16]]), params)


def closed_loop_system(plant_params: Mapping, candidate, lambda1: float,
                       lambda2: float) -> control.NonlinearIOSystem:
    """The true plant in closed loop with the computed torque of one candidate, as ``nlsys``.

    States ``[eta, eta_d]``; inputs ``[eta_des, eta_des_dot, eta_des_ddot, T_E]`` (16).
    ``candidate`` is a parameter vector in ``PARAMETER_ORDER``.
    """
    c = np.asarray(candidate, dtype=float)
    params = {**_plant_params(plant_params), "Mh": c[_M], "Dh": c[_D],
              "Lambda1": float(lambda1), "Lambda2": float(lambda2)}
    names = [f"{d}" for d in DOF] + [f"{d}_dot" for d in DOF]
    inputs = ([f"{d}_des" for d in DOF] + [f"{d}_des_dot" for d in DOF]
              + [f"{d}_des_ddot" for d in DOF] + [f"TE{d}" for d in DOF])
    return control.nlsys(_closed_loop_rhs, None, states=names, outputs=names, inputs=inputs,
                         params=params, name="closed_loop")


def closed_loop_jacobian(plant_params: Mapping, candidate, lambda1: float, lambda2: float,
                         eta_d) -> np.ndarray:
    """Analytic state Jacobian of :func:`closed_loop_system` about velocity ``eta_d``.

    Per DOF: ``[[0, 1], [-(Mh/M) L2, -(Mh/M) L1 - 2 (D - Dh) |eta_d| / M]]``. With
    ``Mh = M, Dh = D`` it is ``A_C``.
    """
    M, D = vector(plant_params, "M"), vector(plant_params, "D")
    c = np.asarray(candidate, dtype=float)
    mh, dh = c[_M], c[_D]
    v = np.abs(np.asarray(eta_d, dtype=float))
    A = np.zeros((8, 8))
    A[:4, 4:] = np.eye(4)
    A[4:, :4] = np.diag(-(mh / M) * lambda2)
    A[4:, 4:] = np.diag(-(mh / M) * lambda1 - 2.0 * (D - dh) * v / M)
    return A


def linearized_checks(plant_params: Mapping, bank, lambda1: float, lambda2: float,
                      points: Sequence[Mapping]) -> dict:
    """Frozen-time linearizations about points of a trajectory.

    Parameters
    ----------
    plant_params : mapping
        True plant M11..D44.
    bank : array_like, shape (n, 8)
        Candidates.
    lambda1, lambda2 : float
        Gains.
    points : sequence of mapping
        Each with ``t``, ``x`` (8,: eta, eta_d), ``T`` (4,), ``T_E`` (4,), ``ref`` (12,:
        eta_des, eta_des_dot, eta_des_ddot).

    Returns
    -------
    dict
        ``plant``: per point the eigenvalues of the linearized plant (``control.linearize`` of
        :func:`plant_system`) and the max deviation from :func:`plant_jacobian`;
        ``candidates``: ``eigenvalues`` (n, n_points, 8), ``max_real_part`` (n, n_points),
        ``jacobian_max_abs_diff`` (vs :func:`closed_loop_jacobian`), ``hurwitz_all`` (n,);
        ``worst``: the largest real part with its candidate and point.
    """
    bank = np.atleast_2d(np.asarray(bank, dtype=float))
    plant = plant_system(plant_params)
    plant_rows = []
    for p in points:
        x = np.asarray(p["x"], dtype=float)
        u = np.concatenate([np.asarray(p["T"], dtype=float), np.asarray(p["T_E"], dtype=float)])
        lin = control.linearize(plant, x, u)
        A, B = plant_jacobian(plant_params, x[4:])
        plant_rows.append({
            "t": float(p["t"]),
            "eigenvalues": np.linalg.eigvals(lin.A),
            "jacobian_max_abs_diff": float(max(np.max(np.abs(lin.A - A)),
                                               np.max(np.abs(lin.B - B)))),
        })
    n, m = len(bank), len(points)
    eig = np.zeros((n, m, 8), dtype=complex)
    diff = 0.0
    for i, cand in enumerate(bank):
        sys = closed_loop_system(plant_params, cand, lambda1, lambda2)
        for j, p in enumerate(points):
            x = np.asarray(p["x"], dtype=float)
            u = np.concatenate([np.asarray(p["ref"], dtype=float),
                                np.asarray(p["T_E"], dtype=float)])
            A = control.linearize(sys, x, u).A
            diff = max(diff, float(np.max(np.abs(
                A - closed_loop_jacobian(plant_params, cand, lambda1, lambda2, x[4:])))))
            eig[i, j] = np.linalg.eigvals(A)
    max_re = np.max(eig.real, axis=2)
    wi, wj = (int(i) for i in np.unravel_index(int(np.argmax(max_re)), max_re.shape))
    return {
        "t": np.array([float(p["t"]) for p in points]),
        "plant": plant_rows,
        "candidates": {
            "eigenvalues": eig,
            "max_real_part": max_re,
            "hurwitz_all": np.all(max_re < 0, axis=1),
            "jacobian_max_abs_diff": diff,
        },
        "worst": {"max_real_part": float(max_re[wi, wj]), "candidate": int(wi),
                  "t": float(points[wj]["t"])},
    }


def in_loop_checks(plant_params: Mapping, phis, lambda1: float, lambda2: float,
                   points: Sequence[Mapping]) -> dict:
    """Frozen-time linearization of the loop with the candidate actually in the loop at each
    point: ``phis[j]`` (``PARAMETER_ORDER``) at ``points[j]`` (as in :func:`linearized_checks`).

    Per-DOF selection and continuous minimisation put a different ``(Mh, Dh)`` in each DOF,
    none of them necessarily a bank row: the checks follow the parameters in the loop. The loops
    decouple, so each DOF's pair of eigenvalues is that of its 2x2 block of the Jacobian.

    Returns
    -------
    dict
        ``max_real_part`` (n_points,), ``max_real_part_per_dof`` (n_points, 4), ``eigenvalues``
        (n_points, 8), ``jacobian_max_abs_diff`` (vs :func:`closed_loop_jacobian`) and
        ``hurwitz_all``.
    """
    phis = np.atleast_2d(np.asarray(phis, dtype=float))
    m = len(points)
    eig = np.zeros((m, 8), dtype=complex)
    per_dof = np.zeros((m, 4))
    diff = 0.0
    for j, p in enumerate(points):
        x = np.asarray(p["x"], dtype=float)
        u = np.concatenate([np.asarray(p["ref"], dtype=float), np.asarray(p["T_E"], dtype=float)])
        A = control.linearize(closed_loop_system(plant_params, phis[j], lambda1, lambda2),
                              x, u).A
        diff = max(diff, float(np.max(np.abs(
            A - closed_loop_jacobian(plant_params, phis[j], lambda1, lambda2, x[4:])))))
        eig[j] = np.linalg.eigvals(A)
        for i in range(4):
            block = A[np.ix_([i, 4 + i], [i, 4 + i])]
            per_dof[j, i] = float(np.max(np.linalg.eigvals(block).real))
    max_re = np.max(eig.real, axis=1)
    return {"max_real_part": max_re, "max_real_part_per_dof": per_dof, "eigenvalues": eig,
            "jacobian_max_abs_diff": diff, "hurwitz_all": bool(np.all(max_re < 0))}


def box_worst_real_part(plant_params: Mapping, box_lo, box_hi, lambda1: float, lambda2: float,
                        eta_d, n_grid: int = 41) -> float:
    """Largest real part of the frozen-time closed-loop eigenvalues over the candidate box.

    Evaluated per DOF (the loops decouple) on an ``n_grid x n_grid`` grid of ``(Mh, Dh)`` that
    includes the corners, from the characteristic polynomial ``s^2 + a1 s + a0`` with
    ``a1 = (Mh/M) L1 + 2 (D - Dh)|eta_d|/M``, ``a0 = (Mh/M) L2``.
    """
    M, D = vector(plant_params, "M"), vector(plant_params, "D")
    lo, hi = np.asarray(box_lo, dtype=float), np.asarray(box_hi, dtype=float)
    v = np.abs(np.asarray(eta_d, dtype=float))
    worst = -math.inf
    for i in range(4):
        mh, dh = np.meshgrid(np.linspace(lo[_M[i]], hi[_M[i]], n_grid),
                             np.linspace(lo[_D[i]], hi[_D[i]], n_grid))
        a1 = (mh / M[i]) * lambda1 + 2.0 * (D[i] - dh) * v[i] / M[i]
        a0 = (mh / M[i]) * lambda2
        disc = a1 * a1 - 4.0 * a0
        re = np.where(disc < 0, -0.5 * a1, 0.5 * (-a1 + np.sqrt(np.abs(disc))))
        worst = max(worst, float(np.max(re)))
    return worst


# ------------------------------------------------------------------ cost detectability (J)


def cost_monotonicity(t, J, rtol: float = 1e-12) -> dict:
    """Is each cost ``J_i(t)`` monotone non-decreasing (Lemma 4, condition 1)?

    A step counts as a decrease when ``J_i(t_{k+1}) < J_i(t_k) - rtol * max(J_i(t_k), 1e-300)``
    (so rounding is not counted).

    Parameters
    ----------
    t : array_like, shape (N,)
    J : array_like, shape (N, n)

    Returns
    -------
    dict
        Per candidate (arrays of length n): ``n_decreasing_steps``, ``fraction_decreasing``,
        ``total_decrease`` (sum of the drops), ``max_drop``, ``max_relative_drawdown``
        (``max_t (max_{s<=t} J(s) - J(t)) / max_{s<=t} J(s)``), ``first_decrease_time``
        (nan if none); and ``n_violating`` (candidates with at least one decrease).
    """
    t = np.asarray(t, dtype=float)
    J = np.asarray(J, dtype=float)
    dJ = np.diff(J, axis=0)
    tol = rtol * np.maximum(np.abs(J[:-1]), 1e-300)
    dec = dJ < -tol
    drops = np.where(dec, -dJ, 0.0)
    runmax = np.maximum.accumulate(J, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(runmax > 0, (runmax - J) / runmax, 0.0)
    first = np.full(J.shape[1], np.nan)
    for i in range(J.shape[1]):
        k = np.nonzero(dec[:, i])[0]
        if len(k):
            first[i] = t[k[0] + 1]
    return {
        "n_decreasing_steps": dec.sum(axis=0),
        "fraction_decreasing": dec.mean(axis=0) if len(dec) else np.zeros(J.shape[1]),
        "total_decrease": drops.sum(axis=0),
        "max_drop": drops.max(axis=0) if len(drops) else np.zeros(J.shape[1]),
        "max_relative_drawdown": rel.max(axis=0),
        "first_decrease_time": first,
        "n_violating": int(np.sum(dec.any(axis=0))),
    }

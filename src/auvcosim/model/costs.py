"""The cost integrals of eq. 31 with fading memory, and the Gram matrices that give the cost of
any candidate: the arithmetic the supervisor's docstring states (numpy only).

Fading memory. With ``lambda = forgetting`` every integral of eq. 31 weighs its integrand by
``exp(-lambda (t - s))``. Over a step ``h`` the old value decays by ``delta = exp(-lambda h)``;
a sampled integrand ``f`` is integrated by the trapezoid rule on the weighted integrand,

    I_k = delta I_{k-1} + (h / 2) (delta f_{k-1} + f_k),

which is ``sum_j w_kj f_j`` with ``w_kj`` the trapezoid weights times ``exp(-lambda (t_k - t_j))``
(the direct weighted quadrature); a value held over the step (the force) is integrated exactly,

    IT_k = delta IT_{k-1} + w_T |T_{k-1}|^2,   w_T = int_0^h exp(-lambda s) ds,

that is ``w_T = (1 - delta) / lambda`` (``h`` at ``lambda = 0``). With ``lambda = 0``,
``delta = 1`` and these are the paper's integrals (the supervisor then runs the undecayed
expressions, bit for bit as before).

Gram matrices. Per DOF, ``g = [F[T], F[|v|v], -F[eta_dd], eta]`` and ``G = int g g^T`` (the same
fading trapezoid, applied to ``g g^T``). A candidate ``(M, D)`` has ``a = 1/M``, ``b = -D/M``,
``e = a F[T] + b F[|v|v] - F[eta_dd] = (a, b, 1, 0) . g`` and ``r = e + eta = (a, b, 1, 1) . g``,
so with ``G = [G_jk]`` (indices 0..3 in the order of ``g``)

    int e^2 = a^2 G00 + 2 a b G01 + b^2 G11 + 2 a G02 + 2 b G12 + G22,
    int r^2 = int e^2 + 2 (a G03 + b G13 + G23) + G33,

quadratic forms of ``x = (a, b, 1)``: ``int e^2 + alpha int T^2 = x^T A x`` and
``int r^2 + rho = x^T B x`` with the 3x3 matrices of :func:`ratio_matrices`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "fading",
    "fading_integral",
    "gram_vectors",
    "gram_update",
    "monomials",
    "gram_forms",
    "quadratic_forms",
    "candidate_forms",
    "ratio_matrices",
]


def fading(forgetting: float, h: float) -> tuple[float, float]:
    """``(delta, w_T)`` of a step ``h``: the decay ``exp(-forgetting h)`` of what the integrals
    hold, and the weight ``int_0^h exp(-forgetting s) ds`` of a value held over the step."""
    if forgetting == 0.0:
        return 1.0, h
    return math.exp(-forgetting * h), -math.expm1(-forgetting * h) / forgetting


def fading_integral(previous: np.ndarray, f_prev: np.ndarray, f: np.ndarray, h: float,
                    delta: float) -> np.ndarray:
    """One trapezoid step of a fading-memory integral: ``delta I + (h/2)(delta f_prev + f)``
    (``I + (h/2)(f_prev + f)`` when ``delta == 1``, the undecayed expression)."""
    if delta == 1.0:
        out: np.ndarray = previous + (0.5 * h) * (f_prev + f)
    else:
        out = delta * previous + (0.5 * h) * (delta * f_prev + f)
    return out


def gram_vectors(filtered: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """``g`` per DOF, (4, 4): rows DOFs, columns ``F[T], F[|v|v], -F[eta_dd], eta``
    (``filtered`` is (3, 4): the filtered channels ``F[T], F[|v|v], F[eta_dd]``)."""
    g = np.empty((4, 4))
    g[:, 0] = filtered[0]
    g[:, 1] = filtered[1]
    g[:, 2] = -filtered[2]
    g[:, 3] = eta
    return g


def gram_update(G: np.ndarray, gg_prev: np.ndarray, g: np.ndarray, h: float,
                delta: float) -> tuple[np.ndarray, np.ndarray]:
    """``(G_k, g_k g_k^T)``: the fading trapezoid step of the Gram matrices (4, 4, 4)."""
    gg = g[:, :, None] * g[:, None, :]
    return fading_integral(G, gg_prev, gg, h, delta), gg


def monomials(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[a^2, 2ab, b^2, 2a, 2b, 1]`` of candidates' ``a = 1/M``, ``b = -D/M`` (n, 4): one row
    per DOF and monomial (row ``6 d + k``), one column per candidate, (24, n)."""
    n = len(a)
    m = np.stack([a * a, 2.0 * a * b, b * b, 2.0 * a, 2.0 * b, np.ones_like(a)])  # (6, n, 4)
    out: np.ndarray = np.ascontiguousarray(m.transpose(2, 0, 1).reshape(24, n))
    return out


#: Positions of ``G00, G01, G11, G02, G12, G22`` and of ``G03, G13, G23`` in a row of 16.
_GE = np.array([0, 1, 5, 2, 6, 10])
_GR = np.array([3, 7, 11])
#: The (8, 24) weight matrix of :func:`quadratic_forms`: row d takes ``int e^2`` of DOF d from
#: its monomials (columns ``6 d .. 6 d + 5``), row 4 + d ``int r^2 - int e^2`` from the last three.
_ROWS_E = np.repeat(np.arange(4), 6)
_COLS_E = np.arange(24)
_ROWS_R = np.repeat(np.arange(4, 8), 3)
_COLS_R = (6 * np.arange(4)[:, None] + np.arange(3, 6)).ravel()


def gram_forms(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The coefficients ``[G00, G01, G11, G02, G12, G22]`` (4, 6) of ``int e^2`` in
    :func:`monomials`, and ``[G03, G13, 2 G23 + G33]`` (4, 3) of ``int r^2 - int e^2`` in the
    last three monomials ``[2a, 2b, 1]``."""
    G16 = G.reshape(4, 16)
    gr = G16[:, _GR]
    gr[:, 2] = 2.0 * gr[:, 2] + G16[:, 15]
    return G16[:, _GE], gr


def quadratic_forms(mono: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(int e^2, int r^2)`` per DOF and candidate, each (4, n), of candidates with
    :func:`monomials` ``mono`` (24, n). ``int e^2`` is clipped at 0 (it is a sum of squares;
    a negative value is the rounding of a difference of large terms).

    One matrix product: the (8, 24) weights of :func:`gram_forms` times ``mono`` (six products
    per form, in one BLAS call whatever the bank size).
    """
    ge, gr = gram_forms(G)
    W = np.zeros((8, 24))
    W[_ROWS_E, _COLS_E] = ge.ravel()
    W[_ROWS_R, _COLS_R] = gr.ravel()
    R = W @ mono
    Ie = R[:4]
    return np.maximum(Ie, 0.0), Ie + R[4:]


def candidate_forms(G: list[list[float]], a: float, b: float) -> tuple[float, float, float]:
    """``(int e^2, int r^2, sum |terms of int e^2|)`` of one candidate ``(a, b)`` on one DOF's
    Gram matrix ``G`` (4x4 as nested lists), on floats; ``int e^2`` clipped at 0 like
    :func:`quadratic_forms`. The third is the size of the numbers whose difference ``int e^2``
    is: its rounding is a few ``eps`` of it (see the supervisor's hysteresis floor)."""
    g0, g1, g2, g3 = G
    terms = (a * a * g0[0], 2.0 * a * b * g0[1], b * b * g1[1], 2.0 * a * g0[2],
             2.0 * b * g1[2], g2[2])
    Ie = sum(terms)
    Ir = Ie + 2.0 * (a * g0[3] + b * g1[3] + g2[3]) + g3[3]
    return max(Ie, 0.0), Ir, sum(map(abs, terms))


def ratio_matrices(G: list[list[float]], IT: float, alpha: float,
                   rho: float) -> tuple[list[list[float]], list[list[float]]]:
    """``(A, B)`` (3x3 nested lists) of one DOF with ``x^T A x = int e^2 + alpha int T^2`` and
    ``x^T B x = int r^2 + rho`` for ``x = (a, b, 1)`` (``G``: 4x4 nested lists, ``IT``:
    ``int T_d^2``).

    ``A = G[:3, :3] + alpha IT e3 e3^T``; ``B = P^T G P + rho e3 e3^T`` with ``P`` mapping
    ``(a, b, 1)`` to ``(a, b, 1, 1)``.
    """
    g0, g1, g2, g3 = G
    c0, c1 = g0[2] + g0[3], g1[2] + g1[3]
    A = [g0[:3], g1[:3], [g2[0], g2[1], g2[2] + alpha * IT]]
    B = [[g0[0], g0[1], c0], [g1[0], g1[1], c1], [c0, c1, g2[2] + 2.0 * g2[3] + g3[3] + rho]]
    return A, B

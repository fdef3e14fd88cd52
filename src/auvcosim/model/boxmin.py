"""The minimiser of a DOF's cost over the box of bounds: unfalsification over a continuum.

Per DOF the cost of a candidate ``(M, D)`` is the ratio of quadratic forms

    J(x) = x^T A x / x^T B x,   x = (a, b, 1),   a = 1/M,   b = -D/M

(:func:`auvcosim.model.costs.ratio_matrices`; ``x^T B x >= rho > 0`` always, and ``B`` is
positive definite once the data excite the DOF). The box ``M in [M_lo, M_hi]``,
``D in [D_lo, D_hi]`` maps one to one onto the convex quadrilateral in ``(a, b)`` with the
vertices ``(1/M, -D/M)`` at its four corners: its edges are ``a = 1/M_lo``, ``a = 1/M_hi``
(constant ``M``) and the lines ``b = -D_lo a``, ``b = -D_hi a`` through the origin (constant
``D``), all straight. :func:`minimise` finds the global minimum exactly:

* **Interior.** ``J`` is a generalized Rayleigh quotient, homogeneous of degree 0 in ``x``, so a
  stationary point of ``J(a, b)`` is a generalized eigenvector, ``A x = J B x``, and its only
  local minima are the eigenvectors of the smallest eigenvalue. If that eigenvector (scaled to
  ``x_3 = 1``) lies in the quadrilateral, it is the minimum over the box. It is computed in
  closed form: ``B`` scaled to a unit diagonal, ``B = L L^T`` (Cholesky), ``C = L^-1 A L^-T``,
  the smallest eigenvalue ``mu`` of the symmetric ``C`` by the trigonometric formula (Smith,
  CACM 4, 1961), its eigenvector ``y`` as the longest cross product of two rows of
  ``C - mu I``, and ``x = L^-T y``.
* **Boundary**, when the interior point is outside the box or ``B`` is not numerically positive
  definite (then ``J`` is constant along a line and its minimum is also on the boundary). On an
  edge ``x(s) = x_0 + s d``, ``s in [0, 1]``,
  ``J(s) = (p2 s^2 + p1 s + p0) / (q2 s^2 + q1 s + q0)``, and ``J'(s) = 0`` reduces (the cubic
  terms cancel) to the quadratic
  ``(p2 q1 - p1 q2) s^2 + 2 (p2 q0 - p0 q2) s + (p1 q0 - p0 q1) = 0``: the minimum over the edge
  is at one of its roots in ``(0, 1)`` or at a vertex.

The arithmetic is on Python floats (3x3 matrices as nested lists), several times faster than
numpy's batched linear algebra on four 3x3 problems; the result is clipped into the box (the
rounding of ``1/a``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["Matrix", "quadratic", "interior", "edges", "minimise"]

#: A 3x3 matrix as rows of floats.
Matrix = Sequence[Sequence[float]]

_PD_TOL = 1e-14  # a pivot of the unit-diagonal B below this: not positive definite


def quadratic(A: Matrix, u: Sequence[float], w: Sequence[float]) -> float:
    """``u^T A w`` for 3-vectors."""
    a0, a1, a2 = A
    w0, w1, w2 = w
    return (u[0] * (a0[0] * w0 + a0[1] * w1 + a0[2] * w2)
            + u[1] * (a1[0] * w0 + a1[1] * w1 + a1[2] * w2)
            + u[2] * (a2[0] * w0 + a2[1] * w1 + a2[2] * w2))


def _smallest_eigenvector(c00: float, c01: float, c02: float, c11: float, c12: float,
                          c22: float) -> tuple[float, float, float] | None:
    """A unit eigenvector of the smallest eigenvalue of the symmetric 3x3 ``C`` (None if all
    three eigenvalues are equal: no direction is preferred)."""
    q = (c00 + c11 + c22) / 3.0
    d0, d1, d2 = c00 - q, c11 - q, c22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (c01 * c01 + c02 * c02 + c12 * c12))
                  / 6.0)
    if p == 0.0:
        return None
    det = (d0 * (d1 * d2 - c12 * c12) - c01 * (c01 * d2 - c12 * c02)
           + c02 * (c01 * c12 - d1 * c02)) / (p * p * p)
    mu = q + 2.0 * p * math.cos(math.acos(max(-1.0, min(1.0, 0.5 * det))) / 3.0
                                + 2.0 * math.pi / 3.0)
    r0 = (c00 - mu, c01, c02)
    r1 = (c01, c11 - mu, c12)
    r2 = (c02, c12, c22 - mu)
    best, norm = (0.0, 0.0, 0.0), 0.0
    for u, w in ((r0, r1), (r0, r2), (r1, r2)):  # the longest cross product of two rows
        c = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
        n = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        if n > norm:
            best, norm = c, n
    if norm == 0.0:
        return None
    s = 1.0 / math.sqrt(norm)
    return best[0] * s, best[1] * s, best[2] * s


def interior(A: Matrix, B: Matrix) -> tuple[float, float] | None:
    """``(a, b)`` of the bottom generalized eigenvector of ``(A, B)`` (module docstring), or
    None where ``B`` is not numerically positive definite or the eigenvector has ``x_3 = 0``.

    With ``S = diag(B)^-1/2``, ``S B S = L L^T`` (unit diagonal), ``Li = L^-1`` (lower
    triangular), ``C = Li S A S Li^T`` and ``x = S Li^T y``; written out on floats.
    """
    b00, b01, b02 = B[0]
    b11, b12, b22 = B[1][1], B[1][2], B[2][2]
    if not (b00 > 0.0 and b11 > 0.0 and b22 > 0.0):
        return None
    s0, s1, s2 = 1.0 / math.sqrt(b00), 1.0 / math.sqrt(b11), 1.0 / math.sqrt(b22)
    l10, l20, r12 = b01 * s0 * s1, b02 * s0 * s2, b12 * s1 * s2
    t = 1.0 - l10 * l10
    if t <= _PD_TOL:
        return None
    l11 = math.sqrt(t)
    l21 = (r12 - l20 * l10) / l11
    t = 1.0 - l20 * l20 - l21 * l21
    if t <= _PD_TOL:
        return None
    l22 = math.sqrt(t)
    i10, i11 = -l10 / l11, 1.0 / l11
    i20, i21, i22 = (l10 * l21 - l11 * l20) / (l11 * l22), -l21 / (l11 * l22), 1.0 / l22
    a00, a01, a02 = A[0][0] * s0 * s0, A[0][1] * s0 * s1, A[0][2] * s0 * s2
    a11, a12, a22 = A[1][1] * s1 * s1, A[1][2] * s1 * s2, A[2][2] * s2 * s2
    # W = Li (S A S), then C = W Li^T (Li lower triangular, its first row e1)
    w10, w11, w12 = i10 * a00 + i11 * a01, i10 * a01 + i11 * a11, i10 * a02 + i11 * a12
    w20 = i20 * a00 + i21 * a01 + i22 * a02
    w21 = i20 * a01 + i21 * a11 + i22 * a12
    w22 = i20 * a02 + i21 * a12 + i22 * a22
    y = _smallest_eigenvector(
        a00, i10 * a00 + i11 * a01, i20 * a00 + i21 * a01 + i22 * a02,
        i10 * w10 + i11 * w11, i20 * w10 + i21 * w11 + i22 * w12,
        i20 * w20 + i21 * w21 + i22 * w22)
    if y is None:
        return None
    x0 = s0 * (y[0] + i10 * y[1] + i20 * y[2])
    x1 = s1 * (i11 * y[1] + i21 * y[2])
    x2 = s2 * i22 * y[2]
    if x2 == 0.0:
        return None
    return x0 / x2, x1 / x2


def _ratio(p: tuple[float, float, float], q: tuple[float, float, float], s: float) -> float:
    return max(0.0, (p[0] * s + p[1]) * s + p[2]) / ((q[0] * s + q[1]) * s + q[2])


def edges(A: Matrix, B: Matrix, vertices: Sequence[tuple[float, float]]
          ) -> tuple[float, float, float]:
    """``(J, a, b)`` of the minimum of ``J`` over the edges of the polygon ``vertices``
    (``(a, b)`` in order around it), from the stationary condition of each edge."""
    best = (math.inf, vertices[0][0], vertices[0][1])
    for k, (a0, b0) in enumerate(vertices):
        a1, b1 = vertices[(k + 1) % len(vertices)]
        x0, d = (a0, b0, 1.0), (a1 - a0, b1 - b0, 0.0)
        p = (quadratic(A, d, d), 2.0 * quadratic(A, d, x0), quadratic(A, x0, x0))
        q = (quadratic(B, d, d), 2.0 * quadratic(B, d, x0), quadratic(B, x0, x0))
        c2 = p[0] * q[1] - p[1] * q[0]
        c1 = 2.0 * (p[0] * q[2] - p[2] * q[0])
        c0 = p[1] * q[2] - p[2] * q[1]
        roots = [0.0]
        if c2 != 0.0:
            disc = c1 * c1 - 4.0 * c2 * c0
            if disc >= 0.0:
                r = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))  # stable: r/c2, c0/r
                roots += [r / c2] + ([c0 / r] if r != 0.0 else [])
        elif c1 != 0.0:
            roots.append(-c0 / c1)
        for s in roots:
            if 0.0 <= s < 1.0:
                J = _ratio(p, q, s)
                if J < best[0]:
                    best = (J, a0 + s * d[0], b0 + s * d[1])
    return best


def minimise(A: Matrix, B: Matrix, m_lo: float, m_hi: float, d_lo: float, d_hi: float
             ) -> tuple[float, float]:
    """``(M, D)`` minimising ``J`` (module docstring) over the box."""
    x = interior(A, B)
    if x is not None:
        a, b = x
        if 1.0 / m_hi <= a <= 1.0 / m_lo and d_lo <= -b / a <= d_hi:
            return min(max(1.0 / a, m_lo), m_hi), min(max(-b / a, d_lo), d_hi)
    corners = [(1.0 / m, -d / m) for m, d in ((m_hi, d_lo), (m_lo, d_lo), (m_lo, d_hi),
                                               (m_hi, d_hi))]
    _, a, b = edges(A, B, corners)
    return min(max(1.0 / a, m_lo), m_hi), min(max(-b / a, d_lo), d_hi)

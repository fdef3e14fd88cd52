/* The minimiser of a ratio of quadratic forms J(a, b) = x^T A x / x^T B x, x = (a, b, 1),
 * over the box of bounds of one DOF's (M, D): the C twin of auvcosim/model/boxmin.py on
 * floats (the interior generalized eigenvector, else the best point of the four edges). */
#include <math.h>
#include <string.h>

#include "supervisor_internal.h"

#define PD_TOL 1e-14
#define PI 3.141592653589793

static double pymin(double a, double b) { return b < a ? b : a; } /* Python's min(a, b) */
static double pymax(double a, double b) { return b > a ? b : a; } /* Python's max(a, b) */

/* u^T A w for 3-vectors */
static double quad3(const double A[3][3], const double *u, const double *w)
{
    return u[0] * (A[0][0] * w[0] + A[0][1] * w[1] + A[0][2] * w[2])
           + u[1] * (A[1][0] * w[0] + A[1][1] * w[1] + A[1][2] * w[2])
           + u[2] * (A[2][0] * w[0] + A[2][1] * w[1] + A[2][2] * w[2]);
}

/* a unit eigenvector of the smallest eigenvalue of the symmetric C; 0 if none is preferred */
static int smallest_eigenvector(double c00, double c01, double c02, double c11, double c12,
                                double c22, double y[3])
{
    double q = (c00 + c11 + c22) / 3.0;
    double d0 = c00 - q, d1 = c11 - q, d2 = c22 - q;
    double p =
        sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (c01 * c01 + c02 * c02 + c12 * c12)) / 6.0);
    double det, mu, r[3][3], best[3] = {0.0, 0.0, 0.0}, norm = 0.0, s;
    static const int pairs[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    if (p == 0.0)
        return 0;
    det = (d0 * (d1 * d2 - c12 * c12) - c01 * (c01 * d2 - c12 * c02) + c02 * (c01 * c12 - d1 * c02))
          / (p * p * p);
    mu = q + 2.0 * p * cos(acos(pymax(-1.0, pymin(1.0, 0.5 * det))) / 3.0 + 2.0 * PI / 3.0);
    r[0][0] = c00 - mu, r[0][1] = c01, r[0][2] = c02;
    r[1][0] = c01, r[1][1] = c11 - mu, r[1][2] = c12;
    r[2][0] = c02, r[2][1] = c12, r[2][2] = c22 - mu;
    for (int k = 0; k < 3; k++) {
        const double *u = r[pairs[k][0]], *w = r[pairs[k][1]];
        double cr[3], n;
        cr[0] = u[1] * w[2] - u[2] * w[1];
        cr[1] = u[2] * w[0] - u[0] * w[2];
        cr[2] = u[0] * w[1] - u[1] * w[0];
        n = cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2];
        if (n > norm) {
            memcpy(best, cr, sizeof best);
            norm = n;
        }
    }
    if (norm == 0.0)
        return 0;
    s = 1.0 / sqrt(norm);
    y[0] = best[0] * s, y[1] = best[1] * s, y[2] = best[2] * s;
    return 1;
}

/* boxmin.interior: (a, b) of the bottom generalized eigenvector of (A, B); 0 if none */
static int interior(const double A[3][3], const double B[3][3], double *a_out, double *b_out)
{
    double b00 = B[0][0], b01 = B[0][1], b02 = B[0][2], b11 = B[1][1], b12 = B[1][2], b22 = B[2][2];
    double s0, s1, s2, l10, l20, r12, t, l11, l21, l22, i10, i11, i20, i21, i22;
    double a00, a01, a02, a11, a12, a22, w10, w11, w12, w20, w21, w22, y[3], x0, x1, x2;
    if (!(b00 > 0.0 && b11 > 0.0 && b22 > 0.0))
        return 0;
    s0 = 1.0 / sqrt(b00), s1 = 1.0 / sqrt(b11), s2 = 1.0 / sqrt(b22);
    l10 = b01 * s0 * s1, l20 = b02 * s0 * s2, r12 = b12 * s1 * s2;
    t = 1.0 - l10 * l10;
    if (t <= PD_TOL)
        return 0;
    l11 = sqrt(t);
    l21 = (r12 - l20 * l10) / l11;
    t = 1.0 - l20 * l20 - l21 * l21;
    if (t <= PD_TOL)
        return 0;
    l22 = sqrt(t);
    i10 = -l10 / l11, i11 = 1.0 / l11;
    i20 = (l10 * l21 - l11 * l20) / (l11 * l22), i21 = -l21 / (l11 * l22), i22 = 1.0 / l22;
    a00 = A[0][0] * s0 * s0, a01 = A[0][1] * s0 * s1, a02 = A[0][2] * s0 * s2;
    a11 = A[1][1] * s1 * s1, a12 = A[1][2] * s1 * s2, a22 = A[2][2] * s2 * s2;
    w10 = i10 * a00 + i11 * a01, w11 = i10 * a01 + i11 * a11, w12 = i10 * a02 + i11 * a12;
    w20 = i20 * a00 + i21 * a01 + i22 * a02;
    w21 = i20 * a01 + i21 * a11 + i22 * a12;
    w22 = i20 * a02 + i21 * a12 + i22 * a22;
    if (!smallest_eigenvector(a00, i10 * a00 + i11 * a01, i20 * a00 + i21 * a01 + i22 * a02,
                              i10 * w10 + i11 * w11, i20 * w10 + i21 * w11 + i22 * w12,
                              i20 * w20 + i21 * w21 + i22 * w22, y))
        return 0;
    x0 = s0 * (y[0] + i10 * y[1] + i20 * y[2]);
    x1 = s1 * (i11 * y[1] + i21 * y[2]);
    x2 = s2 * i22 * y[2];
    if (x2 == 0.0)
        return 0;
    *a_out = x0 / x2;
    *b_out = x1 / x2;
    return 1;
}

static double edge_ratio(const double p[3], const double q[3], double s)
{
    return pymax(0.0, (p[0] * s + p[1]) * s + p[2]) / ((q[0] * s + q[1]) * s + q[2]);
}

/* boxmin.edges over the quadrilateral v (4 vertices (a, b) in order): (a, b) of the minimum */
static void edges(const double A[3][3], const double B[3][3], const double v[4][2], double *a_out,
                  double *b_out)
{
    double bestJ = INFINITY, ba = v[0][0], bb = v[0][1];
    for (int k = 0; k < 4; k++) {
        double a0 = v[k][0], b0 = v[k][1], a1 = v[(k + 1) % 4][0], b1 = v[(k + 1) % 4][1];
        double x0[3], d[3], p[3], q[3], c2, c1, c0, roots[3];
        int nr = 1;
        x0[0] = a0, x0[1] = b0, x0[2] = 1.0;
        d[0] = a1 - a0, d[1] = b1 - b0, d[2] = 0.0;
        p[0] = quad3(A, d, d), p[1] = 2.0 * quad3(A, d, x0), p[2] = quad3(A, x0, x0);
        q[0] = quad3(B, d, d), q[1] = 2.0 * quad3(B, d, x0), q[2] = quad3(B, x0, x0);
        c2 = p[0] * q[1] - p[1] * q[0];
        c1 = 2.0 * (p[0] * q[2] - p[2] * q[0]);
        c0 = p[1] * q[2] - p[2] * q[1];
        roots[0] = 0.0;
        if (c2 != 0.0) {
            double disc = c1 * c1 - 4.0 * c2 * c0;
            if (disc >= 0.0) {
                double r = -0.5 * (c1 + copysign(sqrt(disc), c1));
                roots[nr++] = r / c2;
                if (r != 0.0)
                    roots[nr++] = c0 / r;
            }
        } else if (c1 != 0.0) {
            roots[nr++] = -c0 / c1;
        }
        for (int j = 0; j < nr; j++) {
            double s = roots[j];
            if (0.0 <= s && s < 1.0) {
                double J = edge_ratio(p, q, s);
                if (J < bestJ) {
                    bestJ = J;
                    ba = a0 + s * d[0];
                    bb = b0 + s * d[1];
                }
            }
        }
    }
    *a_out = ba;
    *b_out = bb;
}

/* boxmin.minimise: (M, D) minimising J over the box */
void box_minimum(const double A[3][3], const double B[3][3], double m_lo, double m_hi, double d_lo,
                 double d_hi, double *M, double *D)
{
    double a, b, v[4][2];
    const double md[4][2] = {{m_hi, d_lo}, {m_lo, d_lo}, {m_lo, d_hi}, {m_hi, d_hi}};
    if (interior(A, B, &a, &b)) {
        if (1.0 / m_hi <= a && a <= 1.0 / m_lo && d_lo <= -b / a && -b / a <= d_hi) {
            *M = pymin(pymax(1.0 / a, m_lo), m_hi);
            *D = pymin(pymax(-b / a, d_lo), d_hi);
            return;
        }
    }
    for (int k = 0; k < 4; k++) {
        v[k][0] = 1.0 / md[k][0];
        v[k][1] = -md[k][1] / md[k][0];
    }
    edges(A, B, (const double (*)[2])v, &a, &b);
    *M = pymin(pymax(1.0 / a, m_lo), m_hi);
    *D = pymin(pymax(-b / a, d_lo), d_hi);
}

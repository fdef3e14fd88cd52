/* Integrals and costs of the UnfalsifiedSupervisor's candidates: the C twin of
 * auvcosim/model/costs.py (fading integrals, the Gram forms of any candidate, the ratio
 * matrices of one DOF), every expression in the core's order. */
#include <math.h>

#include "supervisor_internal.h"

/* costs.fading_integral of one value: delta I + (h/2)(delta f_prev + f), or the undecayed
 * I + (h/2)(f_prev + f) when delta == 1 (half_h = 0.5 h) */
double fading_integral(double I, double f_prev, double f, double half_h, double delta)
{
    if (delta == 1.0)
        return I + half_h * (f_prev + f);
    return delta * I + half_h * (delta * f_prev + f);
}

/* argmin of x[0..n) (lowest index on ties; numpy's argmin stops at the first nan) */
size_t argmin(const double *x, size_t n)
{
    size_t best = 0;
    for (size_t i = 0; i < n; i++) {
        if (x[i] != x[i])
            return i;
        if (x[i] < x[best])
            best = i;
    }
    return best;
}

/* costs.candidate_forms: (int e^2 clipped at 0, int r^2, sum |terms of int e^2|) of (a, b) on
 * one DOF's Gram matrix G (4 x 4 row major) */
void candidate_forms(const double *G, double a, double b, double out[3])
{
    double t[6], Ie, S;
    t[0] = a * a * G[0];
    t[1] = 2.0 * a * b * G[1];
    t[2] = b * b * G[5];
    t[3] = 2.0 * a * G[2];
    t[4] = 2.0 * b * G[6];
    t[5] = G[10];
    Ie = t[0];
    S = fabs(t[0]);
    for (int k = 1; k < 6; k++) {
        Ie = Ie + t[k];
        S = S + fabs(t[k]);
    }
    out[1] = Ie + 2.0 * (a * G[3] + b * G[7] + G[11]) + G[15];
    out[0] = 0.0 > Ie ? 0.0 : Ie;
    out[2] = S;
}

/* the joint cost (Ie.sum(axis=0) + alpha IT) / (Ir.sum(axis=0) + rho) of every candidate
 * from the per-DOF integrals Ie, Ir (4 x n each) */
void joint_costs(const Fixed *f, const double *Ie, const double *Ir, double IT, double *J)
{
    size_t n = (size_t)f->n;
    double aIT = f->alpha * IT;
    for (size_t i = 0; i < n; i++)
        J[i] = (((Ie[i] + Ie[n + i]) + Ie[2 * n + i]) + Ie[3 * n + i] + aIT)
               / ((((Ir[i] + Ir[n + i]) + Ir[2 * n + i]) + Ir[3 * n + i]) + f->rho);
}

/* costs.quadratic_forms: every candidate's (int e^2 clipped at 0, int r^2) per DOF from the
 * Gram matrices, into Ie, Ir (4 x n each) */
void quadratic_forms(const Sup *m, const double G4[4][16], double *Ie, double *Ir)
{
    size_t n = (size_t)m->f.n;
    for (int d = 0; d < 4; d++) {
        const double *G = G4[d];
        double ge[6], gr[3];
        ge[0] = G[0], ge[1] = G[1], ge[2] = G[5], ge[3] = G[2], ge[4] = G[6], ge[5] = G[10];
        gr[0] = G[3], gr[1] = G[7], gr[2] = 2.0 * G[11] + G[15];
        for (size_t i = 0; i < n; i++) {
            double a = m->a[i * 4 + d], b = m->b[i * 4 + d];
            double mono[6], Re, Rr;
            mono[0] = a * a;
            mono[1] = 2.0 * a * b;
            mono[2] = b * b;
            mono[3] = 2.0 * a;
            mono[4] = 2.0 * b;
            mono[5] = 1.0;
            Re = ge[0] * mono[0];
            for (int k = 1; k < 6; k++)
                Re = Re + ge[k] * mono[k];
            Rr = gr[0] * mono[3] + gr[1] * mono[4] + gr[2] * mono[5];
            Ie[d * n + i] = Re < 0.0 ? 0.0 : Re;
            Ir[d * n + i] = Re + Rr;
        }
    }
}

/* costs.ratio_matrices of one DOF */
void ratio_matrices(const double *G, double IT, double alpha, double rho, double A[3][3],
                    double B[3][3])
{
    double c0 = G[2] + G[3], c1 = G[6] + G[7];
    A[0][0] = G[0], A[0][1] = G[1], A[0][2] = G[2];
    A[1][0] = G[4], A[1][1] = G[5], A[1][2] = G[6];
    A[2][0] = G[8], A[2][1] = G[9], A[2][2] = G[10] + alpha * IT;
    B[0][0] = G[0], B[0][1] = G[1], B[0][2] = c0;
    B[1][0] = G[4], B[1][1] = G[5], B[1][2] = c1;
    B[2][0] = c0, B[2][1] = c1, B[2][2] = G[10] + 2.0 * G[11] + G[15] + rho;
}

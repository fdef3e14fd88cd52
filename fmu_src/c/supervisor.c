/* UnfalsifiedSupervisor: candidate bank, fictitious references (eq. 20), cost (eq. 31),
 * hysteresis switching and the selected candidate's computed-torque force (eq. 13).
 *
 * The C twin of auvcosim/model/supervisor.py (its docstring states the model), cut like it:
 * this file holds switching, the pending update, the outputs, the configuration and the FMU
 * state; costs.c, refine.c, boxmin.c and bank.c the rest (supervisor_internal.h lists them).
 * The same bank
 * for the same (n_candidates, seed) (lo + (hi - lo) * default_rng(seed).random((n, 8)), row
 * major), bank_file read as load_bank reads it, the same filter, fictitious reference, cost,
 * hysteresis, measured_force semantics and outputs, every expression in the numpy core's order.
 *
 * For candidate i with a_i = 1/Mh_i, b_i = -Dh_i/Mh_i (per DOF) the fictitious error is
 *     e_i = a_i F[T] + b_i F[|v|v] - F[eta_dd],   r_i = e_i + eta,
 * with F the error filter e_dd + L1 e_d + L2 e = w, discretised exactly under a zero-order
 * hold over the communication step (phi = expm([[0, 1, 0], [-L2, -L1, 1], [0, 0, 0]] h)), fed
 * with the force applied over the last interval (T*_applied, or our own last output when
 * measured_force = 0), |eta_d - v_c| (eta_d - v_c) with the known current of the interval's
 * start, and eta_dd.  The cost is
 *     J_i = (int |e_i|^2 + alpha int |T|^2) / (int |r_i|^2 + rho)
 * (trapezoidal integrals, T held; with forgetting = lambda > 0 every integral fades by
 * delta = exp(-lambda h) a step: I_k = delta I_{k-1} + (h/2)(delta q_{k-1} + q_k),
 * IT_k = delta IT_{k-1} + (1 - delta)/lambda |T_{k-1}|^2), and the candidate in the loop
 * changes to argmin J (lowest index on ties) only when J_current > (1 + hysteresis) min J.
 *
 * The state is committed at each fmi2DoStep with the inputs of its start; the outputs are the
 * update pending from the committed state to the current inputs (direct feedthrough).
 *
 * Beyond the paper (issue 13, the core's docstring): selection = 1 (per-DOF costs and
 * hysteresis), forgetting, cost_form = 1 (per DOF the 4 x 4 Gram matrix of
 * [F[T], F[|v|v], -F[eta_dd], eta], any candidate's integrals as quadratic forms, a switch
 * beating the rounding floor), refine_period/refine_fraction (the worst of the bank redrawn
 * around the best, default_rng([seed, k, unit]) normals reflected into the bounds) and
 * continuous = 1 (the minimiser of the cost over the box of bounds as the challenger,
 * boxmin.py on floats).
 *
 * Rounding.  numpy evaluates the 2 x 2 filter product with BLAS (fused multiply-adds on
 * hardware that has them, as here: this file calls fma() at that one place), the Gram forms
 * with one BLAS matrix product (another summation order than the sequential one here) and some
 * sums with SIMD: outputs agree with the core to rounding (measured: 1e-16 .. 4e-15 relative
 * on recorded loop inputs), selections and switch times exactly.  A refinement draws around
 * sqrt(J_best / J_q), where J_best, the Gram form of a near-true candidate, is a difference of
 * large terms: there the new candidates, and then the force, agree to about 1e-10.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "supervisor_internal.h"
#include "random.h"

const char *const PARAMETER_ORDER[N_PAR] = {"M11", "D11", "M22", "D22", "M33", "D33", "M44", "D44"};
const int M_COL[4] = {0, 2, 4, 6};
const int D_COL[4] = {1, 3, 5, 7};
/* value references of the bounds, PARAMETER_ORDER: (min, max) */
static const int BOUND_VR[N_PAR][2] = {{VR_M11_min, VR_M11_max}, {VR_D11_min, VR_D11_max},
                                       {VR_M22_min, VR_M22_max}, {VR_D22_min, VR_D22_max},
                                       {VR_M33_min, VR_M33_max}, {VR_D33_min, VR_D33_max},
                                       {VR_M44_min, VR_M44_max}, {VR_D44_min, VR_D44_max}};

/* the size of I and q (doubles) */
static size_t integral_size(const Fixed *f)
{
    return f->cost_form ? 0 : (f->selection ? 8 : 2) * (size_t)f->n;
}

/* ------------------------------------------------------------------------------ arrays */

static void free_arrays(Instance *c, Sup *m)
{
    double **arrays[] = {&m->bank,   &m->Mh,     &m->Dh,    &m->a,     &m->b,     &m->I,
                         &m->q,      &m->I_new,  &m->q_new, &m->J,     &m->J_dof, &m->alt_bank,
                         &m->alt_Mh, &m->alt_Dh, &m->alt_a, &m->alt_b, &m->column};
    for (size_t k = 0; k < sizeof arrays / sizeof arrays[0]; k++) {
        fmu_free(c, *arrays[k]);
        *arrays[k] = NULL;
    }
    fmu_free(c, m->order);
    m->order = NULL;
}

/* Allocate the arrays of a bank of n (the bank itself included) for the modes of m->f.
 * 0: out of memory (logged). */
int alloc_arrays(Instance *c, Sup *m, size_t n)
{
    size_t ni = m->f.cost_form ? 0 : (m->f.selection ? 8 : 2) * n;
    size_t nw = m->f.cost_form ? 8 * n : ni;
    free_arrays(c, m);
    m->bank = fmu_calloc(c, n * N_PAR, sizeof(double));
    m->Mh = fmu_calloc(c, n * 4, sizeof(double));
    m->Dh = fmu_calloc(c, n * 4, sizeof(double));
    m->a = fmu_calloc(c, n * 4, sizeof(double));
    m->b = fmu_calloc(c, n * 4, sizeof(double));
    m->I = fmu_calloc(c, ni ? ni : 1, sizeof(double));
    m->q = fmu_calloc(c, ni ? ni : 1, sizeof(double));
    m->I_new = fmu_calloc(c, nw, sizeof(double));
    m->q_new = fmu_calloc(c, ni ? ni : 1, sizeof(double));
    m->J = fmu_calloc(c, n, sizeof(double));
    m->J_dof = fmu_calloc(c, m->f.selection ? 4 * n : 1, sizeof(double));
    if (m->f.refine_period > 0) {
        m->alt_bank = fmu_calloc(c, n * N_PAR, sizeof(double));
        m->alt_Mh = fmu_calloc(c, n * 4, sizeof(double));
        m->alt_Dh = fmu_calloc(c, n * 4, sizeof(double));
        m->alt_a = fmu_calloc(c, n * 4, sizeof(double));
        m->alt_b = fmu_calloc(c, n * 4, sizeof(double));
        m->column = fmu_calloc(c, n, sizeof(double));
        m->order = fmu_calloc(c, n, sizeof(struct Ranked));
        if (!m->alt_bank || !m->alt_Mh || !m->alt_Dh || !m->alt_a || !m->alt_b || !m->column
            || !m->order) {
            fmu_free(c, m->J); /* reported below */
            m->J = NULL;
        }
    }
    if (!m->bank || !m->Mh || !m->Dh || !m->a || !m->b || !m->I || !m->q || !m->I_new || !m->q_new
        || !m->J || !m->J_dof) {
        free_arrays(c, m);
        fmu_log(c, fmi2Error,
                "UnfalsifiedSupervisor: out of memory for a bank of %llu "
                "candidates",
                (unsigned long long)n);
        return 0;
    }
    return 1;
}

/* Mh, Dh and the channel coefficients a = 1/Mh, b = -Dh/Mh from the bank (BankArrays.of). */
static void bank_arrays(Sup *m)
{
    size_t n = (size_t)m->f.n;
    for (size_t i = 0; i < n; i++)
        for (int d = 0; d < 4; d++) {
            double M = m->bank[i * N_PAR + M_COL[d]], D = m->bank[i * N_PAR + D_COL[d]];
            m->Mh[i * 4 + d] = M;
            m->Dh[i * 4 + d] = D;
            m->a[i * 4 + d] = 1.0 / M;
            m->b[i * 4 + d] = -D / M;
        }
}

/* ------------------------------------------------------------------------ the numerics */

/* expm by scaling and squaring of a Taylor series (supervisor.expm), 3 x 3. */
static void expm3(const double a[3][3], double out[3][3])
{
    double norm = 0.0, x[3][3], result[3][3], term[3][3], tmp[3][3];
    int s = 0;
    for (int i = 0; i < 3; i++) {
        double row = fabs(a[i][0]) + fabs(a[i][1]) + fabs(a[i][2]);
        if (row > norm || i == 0)
            norm = row;
    }
    if (!(norm <= DBL_MAX)) { /* an overflowed matrix: no finite exponential (as expm) */
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                out[i][j] = NAN;
        return;
    }
    if (norm > 0.25) { /* here log2(norm / 0.25) < 1027: s is a defined int */
        double l = ceil(log2(norm / 0.25));
        s = l > 0 ? (int)l : 0;
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            x[i][j] = a[i][j] / ldexp(1.0, s);
            result[i][j] = term[i][j] = i == j ? 1.0 : 0.0;
        }
    for (int k = 1; k < 20; k++) {
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                tmp[i][j] =
                    (term[i][0] * x[0][j] + term[i][1] * x[1][j] + term[i][2] * x[2][j]) / k;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                term[i][j] = tmp[i][j];
                result[i][j] = result[i][j] + term[i][j];
            }
    }
    for (int r = 0; r < s; r++) {
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                tmp[i][j] = result[i][0] * result[0][j] + result[i][1] * result[1][j]
                            + result[i][2] * result[2][j];
        memcpy(result, tmp, sizeof tmp);
    }
    memcpy(out, result, sizeof result);
}

/* (Ad, Bd) of the filter over a step h (filter_matrices), cached for the last h. */
static void filter(Sup *m, double h)
{
    double aug[3][3] = {{0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}, {0.0, 0.0, 0.0}}, a[3][3], phi[3][3];
    if (m->have_filter && m->filter_h == h)
        return;
    aug[1][0] = -m->f.lambda2;
    aug[1][1] = -m->f.lambda1;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            a[i][j] = aug[i][j] * h;
    expm3((const double (*)[3])a, phi);
    m->Ad[0][0] = phi[0][0];
    m->Ad[0][1] = phi[0][1];
    m->Ad[1][0] = phi[1][0];
    m->Ad[1][1] = phi[1][1];
    m->Bd[0] = phi[0][2];
    m->Bd[1] = phi[1][2];
    m->filter_h = h;
    m->have_filter = 1;
}

/* computed torque (eq. 13) of candidate row i on the inputs, the damping on eta_d minus the
 * known current now (Supervisor._force) */
static void force_of(const Instance *c, const Sup *m, const double *Mh, const double *Dh,
                     double T[4])
{
    const double *v = c->real;
    double l1 = m->f.lambda1, l2 = m->f.lambda2;
    double rel[4];
    rel[0] = v[VR_x_dot] - v[VR_vc_x];
    rel[1] = v[VR_y_dot] - v[VR_vc_y];
    rel[2] = v[VR_z_dot] - v[VR_vc_z];
    rel[3] = v[VR_psi_dot];
    for (int d = 0; d < 4; d++) {
        double pos = v[VR_x + d], vel = v[VR_x_dot + d];
        double p_des = v[VR_x_des + d], v_des = v[VR_x_des_dot + d], a_des = v[VR_x_des_ddot + d];
        T[d] = Mh[d] * (a_des + l1 * (v_des - vel) + l2 * (p_des - pos))
               + Dh[d] * fabs(rel[d]) * rel[d];
    }
}

/* hysteresis_switch: to best only if J[current] > (1 + hysteresis) J[best] */
static int hysteresis_switch(int current, const double *J, double hysteresis, int best)
{
    return J[current] > (1.0 + hysteresis) * J[best] ? best : current;
}

#define ROUNDING 8.0
#define EPS 2.220446049250313e-16

/* Supervisor._floor: the rounding floor of J_cur > (1 + h) J_new with the Gram form */
static double rounding_floor(const Fixed *f, double s_cur, double ir_cur, double s_new,
                             double ir_new)
{
    double scale = ROUNDING * EPS * sqrt((double)(f->n_points + 1));
    return scale * (s_cur / (ir_cur + f->rho) + (1.0 + f->hysteresis) * s_new / (ir_new + f->rho));
}

/* Supervisor._switch_row: hysteresis switching among bank rows on the costs J (n) of the
 * DOFs d0..d1-1; with Gram matrices (G) a switch must also beat the rounding floor. */
static int switch_row(const Sup *m, const double G[4][16], int current, const double *J, int d0,
                      int d1, int best)
{
    const Fixed *f = &m->f;
    int new = hysteresis_switch(current, J, f->hysteresis, best);
    double sum[2][2] = {{0.0, 0.0}, {0.0, 0.0}}; /* per (cur, new): (S, Ir) */
    if (new == current || G == NULL)
        return new;
    for (int k = 0; k < 2; k++) {
        size_t i = (size_t)(k ? new : current);
        for (int d = d0; d < d1; d++) {
            double fo[3];
            candidate_forms(G[d], m->a[i * 4 + d], m->b[i * 4 + d], fo);
            sum[k][0] = sum[k][0] + fo[2];
            sum[k][1] = sum[k][1] + fo[1];
        }
    }
    return J[current] > (1.0 + f->hysteresis) * J[new]
                            + rounding_floor(f, sum[0][0], sum[0][1], sum[1][0], sum[1][1])
               ? new
               : current;
}

/* Supervisor._refine_due, at the current communication point c->time */
static int refine_due(const Instance *c, const Fixed *f)
{
    double P = f->refine_period;
    return P > 0 && f->started && c->time >= f->t_start + (f->n_refinements + 1) * P - 1e-9 * P;
}

/* exchange the committed bank arrays with the alternative ones */
static void swap_bank(Sup *m)
{
    double *t;
    t = m->bank, m->bank = m->alt_bank, m->alt_bank = t;
    t = m->Mh, m->Mh = m->alt_Mh, m->alt_Mh = t;
    t = m->Dh, m->Dh = m->alt_Dh, m->alt_Dh = t;
    t = m->a, m->a = m->alt_a, m->alt_a = t;
    t = m->b, m->b = m->alt_b, m->alt_b = t;
}

/* Supervisor._refine: the refined bank (number n_refinements) into the alternative arrays,
 * from the costs of the current bank (Ie, Ir per DOF; J and J_dof are used as scratch). */
static void refine_bank(Sup *m, const Pending *p, const double *Ie, const double *Ir)
{
    const Fixed *f = &m->f;
    size_t n = (size_t)f->n;
    memcpy(m->alt_bank, m->bank, n * N_PAR * sizeof(double));
    if (f->selection == 0) {
        static const int all[N_PAR] = {0, 1, 2, 3, 4, 5, 6, 7};
        joint_costs(f, Ie, Ir, p->IT, m->J);
        refine_unit(m, m->alt_bank, m->J, f->loop_rows[0], all, N_PAR, f->lo, f->hi, 0, 0, m->order,
                    m->column);
    } else {
        for (int d = 0; d < 4; d++) {
            int cols[2];
            double lo[2], hi[2], aIT = f->alpha * p->IT_dof[d];
            cols[0] = M_COL[d];
            cols[1] = D_COL[d];
            for (int k = 0; k < 2; k++) {
                lo[k] = f->lo[cols[k]];
                hi[k] = f->hi[cols[k]];
            }
            for (size_t i = 0; i < n; i++)
                m->J[i] = (Ie[d * n + i] + aIT) / (Ir[d * n + i] + f->rho);
            refine_unit(m, m->alt_bank, m->J, f->loop_rows[d], cols, 2, lo, hi, (unsigned)d, 1,
                        m->order, m->column);
        }
    }
    swap_bank(m);
    bank_arrays(m); /* Mh, Dh, a, b of the refined bank */
    swap_bank(m);
}

/* Supervisor._continuous: the box minimiser per DOF as the challenger, switched in under
 * hysteresis (rows -1 where a DOF runs a continuous candidate) */
static void continuous_select(const Sup *m, const Pending *p, int rows[4], double M[4], double D[4])
{
    const Fixed *f = &m->f;
    double ch[4][2], cur[4][3], nw[4][3], factor = 1.0 + f->hysteresis;
    int sw[4];
    for (int d = 0; d < 4; d++) {
        double A[3][3], B[3][3];
        int cm = M_COL[d], cd = D_COL[d];
        ratio_matrices(p->G[d], p->IT_dof[d], f->alpha, f->rho, A, B);
        box_minimum((const double (*)[3])A, (const double (*)[3])B, f->lo[cm], f->hi[cm], f->lo[cd],
                    f->hi[cd], &ch[d][0], &ch[d][1]);
        candidate_forms(p->G[d], 1.0 / f->loop_M[d], -f->loop_D[d] / f->loop_M[d], cur[d]);
        candidate_forms(p->G[d], 1.0 / ch[d][0], -ch[d][1] / ch[d][0], nw[d]);
    }
    if (f->selection) {
        for (int d = 0; d < 4; d++) {
            double aIT = f->alpha * p->IT_dof[d];
            double j_cur = (cur[d][0] + aIT) / (cur[d][1] + f->rho);
            double j_new = (nw[d][0] + aIT) / (nw[d][1] + f->rho);
            sw[d] = j_cur > factor * j_new
                    && j_cur > factor * j_new
                                   + rounding_floor(f, cur[d][2], cur[d][1], nw[d][2], nw[d][1]);
        }
    } else {
        double sums[2][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}}, j_cur, j_new;
        int on;
        for (int k = 0; k < 3; k++)
            for (int d = 0; d < 4; d++) {
                sums[0][k] = sums[0][k] + cur[d][k];
                sums[1][k] = sums[1][k] + nw[d][k];
            }
        j_cur = (sums[0][0] + f->alpha * p->IT) / (sums[0][1] + f->rho);
        j_new = (sums[1][0] + f->alpha * p->IT) / (sums[1][1] + f->rho);
        on = j_cur > factor * j_new
             && j_cur > factor * j_new
                            + rounding_floor(f, sums[0][2], sums[0][1], sums[1][2], sums[1][1]);
        for (int d = 0; d < 4; d++)
            sw[d] = on;
    }
    for (int d = 0; d < 4; d++) {
        rows[d] = sw[d] ? -1 : f->loop_rows[d];
        M[d] = sw[d] ? ch[d][0] : f->loop_M[d];
        D[d] = sw[d] ? ch[d][1] : f->loop_D[d];
    }
}

/* Gram mode (cost_form 1): the Gram matrices of the update, any candidate's integrals from
 * them into Ie, Ir (4 x n each), and a refinement when one is due (p->refined; the bank is
 * then the refined one until pending_modes swaps it back). */
static void pending_grams(const Instance *c, Sup *m, Pending *p, double half_h, double delta,
                          double *Ie, double *Ir)
{
    const Fixed *f = &m->f;
    const double *eta = c->real + VR_x;
    const double *F0 = p->Zs[0], *F1 = p->Zs[0] + 4, *F2 = p->Zs[0] + 8;
    for (int d = 0; d < 4; d++) {
        double g[4];
        g[0] = F0[d];
        g[1] = F1[d];
        g[2] = -F2[d];
        g[3] = eta[d];
        for (int j = 0; j < 4; j++)
            for (int k = 0; k < 4; k++) {
                double gg = g[j] * g[k];
                int at = 4 * j + k;
                p->gg[d][at] = gg;
                p->G[d][at] = f->started
                                  ? fading_integral(f->G[d][at], f->gg[d][at], gg, half_h, delta)
                                  : f->G[d][at];
            }
    }
    quadratic_forms(m, (const double (*)[16])p->G, Ie, Ir);
    if (refine_due(c, f)) {
        refine_bank(m, p, Ie, Ir);
        swap_bank(m); /* the rest of this update runs on the refined bank */
        quadratic_forms(m, (const double (*)[16])p->G, Ie, Ir);
        p->refined = 1;
    }
}

/* Per-DOF selection without Gram matrices: each candidate's own integrals, per DOF (I, q:
 * 2 x 4 x n), into Ie, Ir (4 x n each) and q_new. */
static void pending_dof_integrals(const Instance *c, Sup *m, const Pending *p, double half_h,
                                  double delta, double *Ie, double *Ir)
{
    const Fixed *f = &m->f;
    const double *eta = c->real + VR_x;
    const double *F0 = p->Zs[0], *F1 = p->Zs[0] + 4, *F2 = p->Zs[0] + 8;
    size_t n = (size_t)f->n;
    double *qe = m->q_new, *qr = m->q_new + 4 * n;
    const double *Ie0 = m->I, *Ir0 = m->I + 4 * n, *qe0 = m->q, *qr0 = m->q + 4 * n;
    for (int d = 0; d < 4; d++)
        for (size_t i = 0; i < n; i++) {
            size_t k = d * n + i;
            if (f->started) {
                double e = m->a[i * 4 + d] * F0[d] + m->b[i * 4 + d] * F1[d] - F2[d];
                double r = e + eta[d];
                qe[k] = e * e;
                qr[k] = r * r;
                Ie[k] = fading_integral(Ie0[k], qe0[k], qe[k], half_h, delta);
                Ir[k] = fading_integral(Ir0[k], qr0[k], qr[k], half_h, delta);
            } else {
                qe[k] = qe0[k];
                qr[k] = eta[d] * eta[d];
                Ie[k] = Ie0[k];
                Ir[k] = Ir0[k];
            }
        }
}

/* Supervisor._select: the candidate in the loop per DOF (p->rows, p->M, p->D) */
static void select_modes(const Sup *m, Pending *p)
{
    const Fixed *f = &m->f;
    size_t n = (size_t)f->n;
    const double (*G)[16] = f->cost_form ? (const double (*)[16])p->G : NULL;
    if (f->continuous) {
        if (!f->started) { /* no data yet: the first candidate stays */
            for (int d = 0; d < 4; d++) {
                p->rows[d] = f->loop_rows[d];
                p->M[d] = f->loop_M[d];
                p->D[d] = f->loop_D[d];
            }
        } else {
            continuous_select(m, p, p->rows, p->M, p->D);
        }
        return;
    }
    if (f->selection) {
        for (int d = 0; d < 4; d++) {
            const double *Jd = m->J_dof + d * n;
            p->rows[d] = switch_row(m, G, f->loop_rows[d], Jd, d, d + 1, (int)argmin(Jd, n));
        }
    } else {
        int r = switch_row(m, G, f->loop_rows[0], m->J, 0, 4, p->best);
        for (int d = 0; d < 4; d++)
            p->rows[d] = r;
    }
    for (int d = 0; d < 4; d++) {
        p->M[d] = m->Mh[(size_t)p->rows[d] * 4 + d];
        p->D[d] = m->Dh[(size_t)p->rows[d] * 4 + d];
    }
}

/* Supervisor._loop_cost: the cost and the fictitious error of the candidate in the loop */
static void loop_cost(const Sup *m, Pending *p, const double *Ie, const double *Ir)
{
    const Fixed *f = &m->f;
    const double *F0 = p->Zs[0], *F1 = p->Zs[0] + 4, *F2 = p->Zs[0] + 8;
    size_t n = (size_t)f->n;
    double e[4], sIe = 0.0, sIr = 0.0;
    if (f->selection == 0 && p->rows[0] >= 0) {
        p->J_loop = m->J[p->rows[0]];
    } else {
        for (int d = 0; d < 4; d++) {
            if (p->rows[d] >= 0) {
                sIe = sIe + Ie[d * n + (size_t)p->rows[d]];
                sIr = sIr + Ir[d * n + (size_t)p->rows[d]];
            } else {
                double fo[3];
                candidate_forms(p->G[d], 1.0 / p->M[d], -p->D[d] / p->M[d], fo);
                sIe = sIe + fo[0];
                sIr = sIr + fo[1];
            }
        }
        p->J_loop = (sIe + f->alpha * p->IT) / (sIr + f->rho);
    }
    for (int d = 0; d < 4; d++)
        e[d] = F0[d] / p->M[d] - (p->D[d] / p->M[d]) * F1[d] - F2[d];
    p->e_loop = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]);
}

/* Supervisor._pending_modes: per-DOF selection and/or the Gram matrices. */
static void pending_modes(const Instance *c, Sup *m, Pending *p, const double *force, double h,
                          double delta, double w_T)
{
    const Fixed *f = &m->f;
    size_t n = (size_t)f->n;
    double *Ie = m->I_new, *Ir = m->I_new + 4 * n; /* (4, n) each */
    const double half_h = 0.5 * h;
    p->refined = 0;
    for (int d = 0; d < 4; d++)
        p->IT_dof[d] = delta * f->IT_dof[d] + w_T * (force[d] * force[d]);
    if (f->cost_form)
        pending_grams(c, m, p, half_h, delta, Ie, Ir);
    else
        pending_dof_integrals(c, m, p, half_h, delta, Ie, Ir);
    joint_costs(f, Ie, Ir, p->IT, m->J);
    p->best = (int)argmin(m->J, n);
    if (f->selection)
        for (int d = 0; d < 4; d++) {
            double aIT = f->alpha * p->IT_dof[d];
            for (size_t i = 0; i < n; i++)
                m->J_dof[d * n + i] = (Ie[d * n + i] + aIT) / (Ir[d * n + i] + f->rho);
        }
    select_modes(m, p);
    loop_cost(m, p, Ie, Ir);
    p->changed = 0;
    for (int d = 0; d < 4; d++)
        p->changed |=
            p->rows[d] != f->loop_rows[d] || p->M[d] != f->loop_M[d] || p->D[d] != f->loop_D[d];
    p->selected = f->selection == 0 && p->rows[0] >= 0 ? p->rows[0] : -1;
    force_of(c, m, p->M, p->D, p->T);
    if (p->refined)
        swap_bank(m); /* the committed bank stays until the step commits */
}

/* The filter, int |T|^2 and the fading of a step h from the committed state (started): into
 * p->Zs, p->IT, force (the force applied over the interval), *delta and *w_T. */
static void advance_filter(const Instance *c, Sup *m, Pending *p, double h, double force[4],
                           double *delta, double *w_T)
{
    const Fixed *f = &m->f;
    const double *u = c->real;
    double ch[12], rel[4], ff;
    filter(m, h);
    for (int d = 0; d < 4; d++)
        force[d] = f->measured_force ? u[VR_Tx_applied + d] : f->T_prev[d];
    rel[0] = u[VR_x_dot] - f->vc_prev[0];
    rel[1] = u[VR_y_dot] - f->vc_prev[1];
    rel[2] = u[VR_z_dot] - f->vc_prev[2];
    rel[3] = u[VR_psi_dot];
    for (int d = 0; d < 4; d++) {
        ch[d] = force[d];
        ch[4 + d] = fabs(rel[d]) * rel[d];
        ch[8 + d] = u[VR_x_ddot + d];
    }
    /* Ad.dot(Zs) + Bd * channels; numpy's dot is BLAS, which on hardware with FMA (as
     * measured with the OpenBLAS of numpy's wheels) evaluates each 2-term product as
     * fma(Ad_i1, Zs_1j, Ad_i0 Zs_0j): the same here (fma is exact rounding on any host) */
    for (int j = 0; j < 12; j++) {
        p->Zs[0][j] = fma(m->Ad[0][1], f->Zs[1][j], m->Ad[0][0] * f->Zs[0][j]) + m->Bd[0] * ch[j];
        p->Zs[1][j] = fma(m->Ad[1][1], f->Zs[1][j], m->Ad[1][0] * f->Zs[0][j]) + m->Bd[1] * ch[j];
    }
    if (f->forgetting == 0.0) {
        *delta = 1.0;
        *w_T = h;
    } else {
        *delta = exp(-f->forgetting * h);
        *w_T = -expm1(-f->forgetting * h) / f->forgetting;
    }
    ff = force[0] * force[0];
    ff = ff + force[1] * force[1];
    ff = ff + force[2] * force[2];
    ff = ff + force[3] * force[3];
    if (*delta == 1.0)
        p->IT = f->IT + h * ff;
    else
        p->IT = *delta * f->IT + *w_T * ff;
}

/* Supervisor._pending_paper: the paper's joint cost, each candidate's own integrals (I, q:
 * 2 x n), the hysteresis switch and the selected candidate's force. */
static void pending_paper(const Instance *c, Sup *m, Pending *p, double h, double delta)
{
    const Fixed *f = &m->f;
    const double *eta = c->real + VR_x;
    size_t n = (size_t)f->n;
    const double *F0 = p->Zs[0], *F1 = p->Zs[0] + 4, *F2 = p->Zs[0] + 8;
    double *Ie = m->I_new, *Ir = m->I_new + n, *qe = m->q_new, *qr = m->q_new + n;
    const double *Ie0 = m->I, *Ir0 = m->I + n, *qe0 = m->q, *qr0 = m->q + n;
    double half_h = 0.5 * h, aIT = f->alpha * p->IT;
    double eta2 = eta[0] * eta[0];
    eta2 = eta2 + eta[1] * eta[1];
    eta2 = eta2 + eta[2] * eta[2];
    eta2 = eta2 + eta[3] * eta[3];
    for (size_t i = 0; i < n; i++) {
        if (f->started) {
            const double *a = m->a + 4 * i, *b = m->b + 4 * i;
            double se = 0.0, sr = 0.0;
            for (int d = 0; d < 4; d++) {
                double e = a[d] * F0[d] + b[d] * F1[d] + -1.0 * F2[d];
                double r = e + eta[d];
                se = d ? se + e * e : e * e;
                sr = d ? sr + r * r : r * r;
            }
            qe[i] = se;
            qr[i] = sr;
            Ie[i] = fading_integral(Ie0[i], qe0[i], se, half_h, delta);
            Ir[i] = fading_integral(Ir0[i], qr0[i], sr, half_h, delta);
        } else {
            qe[i] = qe0[i];
            qr[i] = eta2;
            Ie[i] = Ie0[i];
            Ir[i] = Ir0[i];
        }
        m->J[i] = (Ie[i] + aIT) / (Ir[i] + f->rho);
    }
    p->best = (int)argmin(m->J, n);
    p->selected = hysteresis_switch(f->selected, m->J, f->hysteresis, p->best);
    p->changed = p->selected != f->selected;
    force_of(c, m, m->Mh + 4 * (size_t)p->selected, m->Dh + 4 * (size_t)p->selected, p->T);
}

/* The update from the committed state to the current inputs (Supervisor._pending); the state
 * is not changed. */
static void pending(const Instance *c, Sup *m, Pending *p)
{
    const Fixed *f = &m->f;
    double force[4] = {0.0, 0.0, 0.0, 0.0};
    double h = 0.0, delta = 1.0, w_T = 0.0;
    p->refined = 0;
    if (f->started) {
        h = f->h_last;
        advance_filter(c, m, p, h, force, &delta, &w_T);
    } else { /* t0: r(0) = eta(0), r_d(0) = eta_d(0), all integrals zero */
        memcpy(p->Zs, f->Zs, sizeof p->Zs);
        p->IT = f->IT;
    }
    if (f->selection || f->cost_form)
        pending_modes(c, m, p, force, h, delta, w_T);
    else
        pending_paper(c, m, p, h, delta);
}

/* Write the outputs of a pending update (Supervisor._evaluate). */
static void write_outputs(Instance *c, Sup *m, const Pending *p)
{
    const Fixed *f = &m->f;
    int sel = p->selected;
    for (int d = 0; d < 4; d++)
        c->real[VR_Tx + d] = p->T[d];
    c->integer[VR_selected] = sel;
    c->real[VR_J_min] = m->J[p->best];
    c->integer[VR_n_switches] = f->n_switches + p->changed;
    if (f->selection || f->cost_form) {
        for (int d = 0; d < 4; d++) {
            c->real[VR_M11_hat + 2 * d] = p->M[d];
            c->real[VR_M11_hat + 2 * d + 1] = p->D[d];
            c->integer[VR_selected_x + d] = p->rows[d];
        }
        c->real[VR_J_selected] = p->J_loop;
        c->real[VR_e_fict_selected] = p->e_loop;
        return;
    }
    for (int k = 0; k < N_PAR; k++)
        c->real[VR_M11_hat + k] = m->bank[(size_t)sel * N_PAR + k];
    c->real[VR_J_selected] = m->J[sel];
    c->real[VR_e_fict_selected] = sqrt(m->q_new[sel]);
    for (int d = 0; d < 4; d++)
        c->integer[VR_selected_x + d] = sel;
}

/* ------------------------------------------------------------------------ the contract */

void *model_new(Instance *c) { return fmu_calloc(c, 1, sizeof(Sup)); }

void model_free(Instance *c)
{
    Sup *m = c->model;
    if (m == NULL)
        return;
    free_arrays(c, m);
    fmu_free(c, m);
    c->model = NULL;
}

/* The checked parameters into f (the bounds only where a mode or the drawn bank needs them). */
static void store_configuration(const Instance *c, Fixed *f, const double lo[N_PAR],
                                const double hi[N_PAR], int need_bounds)
{
    const double *r = c->real;
    const int *in = c->integer;
    f->lambda1 = r[VR_Lambda1];
    f->lambda2 = r[VR_Lambda2];
    f->alpha = r[VR_alpha];
    f->rho = r[VR_rho];
    f->hysteresis = r[VR_hysteresis];
    f->forgetting = r[VR_forgetting];
    f->measured_force = in[VR_measured_force];
    f->selection = in[VR_selection];
    f->cost_form = in[VR_cost_form];
    f->seed = in[VR_seed];
    f->continuous = in[VR_continuous];
    f->refine_period = r[VR_refine_period];
    f->refine_fraction = r[VR_refine_fraction];
    for (int p = 0; p < N_PAR; p++) {
        f->lo[p] = need_bounds ? lo[p] : 0.0;
        f->hi[p] = need_bounds ? hi[p] : 0.0;
    }
}

/* The bank: bank_file's, or drawn (draw_bank: lo + (hi - lo) * default_rng(seed).random((n,
 * 8)), row major), and its arrays.  0 on error (logged). */
static int make_bank(Instance *c, Sup *m, const char *bank_file, const double lo[N_PAR],
                     const double hi[N_PAR])
{
    if (bank_file[0] != '\0') {
        if (!load_bank(c, m, bank_file))
            return 0;
    } else {
        Rng rng;
        size_t n = (size_t)c->integer[VR_n_candidates];
        if (!alloc_arrays(c, m, n))
            return 0;
        m->f.n = (int)n;
        rng_seed_u64(&rng, (uint64_t)c->integer[VR_seed]);
        for (size_t i = 0; i < n; i++)
            for (int p = 0; p < N_PAR; p++)
                m->bank[i * N_PAR + p] = lo[p] + (hi[p] - lo[p]) * rng_random(&rng);
    }
    bank_arrays(m);
    return 1;
}

/* Supervisor._configure and _configure_modes: the parameters, checked by the rules of
 * auvcosim/model/rules.py (the generated checks.c: seed and the bounds only for the modes that
 * draw and for a bank drawn from the bounds, as the core), then the bank. */
static int configure(Instance *c, Sup *m)
{
    const double *r = c->real;
    const int *in = c->integer;
    Fixed *f = &m->f;
    const char *bank_file = c->string[VR_bank_file] ? c->string[VR_bank_file] : "";
    double lo[N_PAR], hi[N_PAR];
    if (!model_check_parameters(c, r, in, c->string))
        return 0;
    int need_bounds = r[VR_refine_period] > 0 || in[VR_continuous] || bank_file[0] == '\0';
    for (int p = 0; p < N_PAR; p++) {
        lo[p] = need_bounds ? r[BOUND_VR[p][0]] : 0.0;
        hi[p] = need_bounds ? r[BOUND_VR[p][1]] : 0.0;
    }
    store_configuration(c, f, lo, hi, need_bounds);
    m->have_filter = 0;
    return make_bank(c, m, bank_file, lo, hi);
}

/* Supervisor._reset_state */
static void reset_state(Sup *m)
{
    Fixed *f = &m->f;
    memset(f->Zs, 0, sizeof f->Zs);
    memset(m->I, 0, integral_size(f) * sizeof(double));
    memset(m->q, 0, integral_size(f) * sizeof(double));
    f->IT = 0.0;
    memset(f->T_prev, 0, sizeof f->T_prev);
    memset(f->vc_prev, 0, sizeof f->vc_prev);
    f->selected = 0;
    f->n_switches = 0;
    f->h_last = 0.0;
    f->started = 0;
    f->t_start = 0.0;
    for (int d = 0; d < 4; d++) {
        f->loop_rows[d] = 0;
        f->loop_M[d] = m->Mh[d];
        f->loop_D[d] = m->Dh[d];
        f->IT_dof[d] = 0.0;
    }
    memset(f->G, 0, sizeof f->G);
    memset(f->gg, 0, sizeof f->gg);
    f->n_points = 0;
    f->n_refinements = 0;
}

void model_outputs(Instance *c)
{
    Sup *m = c->model;
    if (m == NULL || !m->f.configured)
        return;
    pending(c, m, &m->pend);
    m->pend_valid = 1;
    write_outputs(c, m, &m->pend);
}

fmi2Status model_exit_initialization(Instance *c)
{
    Sup *m = c->model;
    m->f.configured = 0;
    m->pend_valid = 0;
    if (!configure(c, m))
        return fmi2Error;
    reset_state(m);
    m->f.configured = 1;
    model_outputs(c);
    return fmi2OK;
}

/* 1 if the error filter over a step h is finite; else 0, logged (Supervisor.check_step). */
static int finite_filter(Instance *c, Sup *m, double h)
{
    char b[3][40];
    filter(m, h);
    if (isfinite(m->Ad[0][0]) && isfinite(m->Ad[0][1]) && isfinite(m->Ad[1][0])
        && isfinite(m->Ad[1][1]) && isfinite(m->Bd[0]) && isfinite(m->Bd[1]))
        return 1;
    fmu_log(c, fmi2Discard,
            "UnfalsifiedSupervisor: the error filter over a step h = %s is not finite (Lambda1 = "
            "%s, Lambda2 = %s)",
            fmu_repr(b[0], h), fmu_repr(b[1], m->f.lambda1), fmu_repr(b[2], m->f.lambda2));
    return 0;
}

fmi2Status model_do_step(Instance *c, double h)
{
    Sup *m = c->model;
    Fixed *f = &m->f;
    Pending p;
    double *swap;
    if (!finite_filter(c, m, h))
        return fmi2Discard;
    if (!m->pend_valid)
        pending(c, m, &m->pend);
    p = m->pend;
    m->pend_valid = 0;
    write_outputs(c, m, &p);
    /* the step would commit a non-finite state: refuse it (the core's check of its outputs) */
    for (int vr = VR_Tx; vr <= VR_e_fict_selected; vr++)
        if (MODEL_VARS[vr].type == VAR_REAL && !isfinite(c->real[vr])) {
            fmu_log(c, fmi2Discard,
                    "UnfalsifiedSupervisor: non-finite %s at t = %.17g; the step "
                    "would commit a non-finite state (step rejected, state kept at t = %.17g)",
                    MODEL_VARS[vr].name, c->time, c->time);
            return fmi2Discard;
        }
    if (p.changed)
        f->n_switches++;
    f->selected = p.selected;
    if (f->selection || f->cost_form) {
        for (int d = 0; d < 4; d++) {
            f->loop_rows[d] = p.rows[d];
            f->loop_M[d] = p.M[d];
            f->loop_D[d] = p.D[d];
            f->IT_dof[d] = p.IT_dof[d];
        }
        if (f->cost_form) {
            memcpy(f->G, p.G, sizeof f->G);
            memcpy(f->gg, p.gg, sizeof f->gg);
        }
        if (p.refined) {
            swap_bank(m);
            f->n_refinements++;
        }
        f->n_points++;
    }
    if (!f->cost_form) {
        swap = m->I, m->I = m->I_new, m->I_new = swap;
        swap = m->q, m->q = m->q_new, m->q_new = swap;
    }
    memcpy(f->Zs, p.Zs, sizeof f->Zs);
    f->IT = p.IT;
    memcpy(f->T_prev, p.T, sizeof f->T_prev);
    f->vc_prev[0] = c->real[VR_vc_x];
    f->vc_prev[1] = c->real[VR_vc_y];
    f->vc_prev[2] = c->real[VR_vc_z];
    f->h_last = h;
    if (!f->started)
        f->t_start = c->time;
    f->started = 1;
    {
        /* the outputs at t + h for the inputs still set (the layer advances the time after
         * this call; a refinement due then is decided at t + h) */
        double t = c->time;
        c->time = t + h;
        model_outputs(c);
        c->time = t;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------- FMU state */

/* Fixed, then the bank (n x 8) and the committed integrals I and integrands q. */
static size_t state_size(const Fixed *f)
{
    size_t n = f->configured ? (size_t)f->n : 0;
    return sizeof(Fixed)
           + (n * N_PAR + (f->configured ? 2 * integral_size(f) : 0)) * sizeof(double);
}

size_t model_state_size(const Instance *c)
{
    const Sup *m = c->model;
    return state_size(&m->f);
}

void model_state_save(const Instance *c, unsigned char *buf)
{
    const Sup *m = c->model;
    size_t n = m->f.configured ? (size_t)m->f.n : 0, ni = integral_size(&m->f);
    memcpy(buf, &m->f, sizeof(Fixed));
    buf += sizeof(Fixed);
    if (n == 0)
        return;
    memcpy(buf, m->bank, n * N_PAR * sizeof(double));
    buf += n * N_PAR * sizeof(double);
    memcpy(buf, m->I, ni * sizeof(double));
    buf += ni * sizeof(double);
    memcpy(buf, m->q, ni * sizeof(double));
}

static int pos_finite(double v) { return isfinite(v) && v > 0; }
static int non_negative_finite(double v) { return isfinite(v) && v >= 0; }

/* The flags, counts, indices and configuration of a state's Fixed part in range and
 * consistent (the arrays its modes need exist; every row it names is in the bank). */
static int fixed_ok(const Fixed *f, int stepping)
{
    int row_lo;
    if ((f->configured & ~1) || (stepping && !f->configured))
        return 0;
    if (!f->configured)
        return 1;
    if (f->n < 1 || f->n > MAX_CANDIDATES || (f->selection & ~1) || (f->cost_form & ~1)
        || (f->continuous & ~1) || (f->measured_force & ~1) || (f->started & ~1))
        return 0;
    if (!(pos_finite(f->lambda1) && pos_finite(f->lambda2) && pos_finite(f->rho)
          && non_negative_finite(f->alpha) && non_negative_finite(f->hysteresis)
          && non_negative_finite(f->forgetting) && non_negative_finite(f->refine_period)
          && f->refine_fraction >= 0 && f->refine_fraction < 1 && non_negative_finite(f->h_last)
          && isfinite(f->t_start)))
        return 0;
    if ((f->refine_period > 0 || f->continuous) && !f->cost_form)
        return 0;
    for (int p = 0; p < N_PAR && (f->refine_period > 0 || f->continuous); p++)
        if (!(pos_finite(f->lo[p]) && pos_finite(f->hi[p]) && f->lo[p] <= f->hi[p]))
            return 0;
    if (f->n_switches < 0 || f->n_switches == INT_MAX || f->n_points < 0 || f->n_points == INT_MAX
        || f->n_refinements < 0 || f->n_refinements == INT_MAX)
        return 0;
    /* a continuous candidate in the loop is row -1; else the row is in the bank */
    row_lo = f->continuous ? -1 : 0;
    if (f->selected < (f->selection || f->continuous ? -1 : 0) || f->selected >= f->n)
        return 0;
    for (int d = 0; d < 4; d++)
        if (f->loop_rows[d] < row_lo || f->loop_rows[d] >= f->n || !pos_finite(f->loop_M[d])
            || !pos_finite(f->loop_D[d]))
            return 0;
    return 1;
}

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping)
{
    Sup *m = c->model;
    Fixed f;
    size_t n, ni;
    if (size < sizeof(Fixed)) {
        fmu_log(c, fmi2Error,
                "UnfalsifiedSupervisor: FMU state of %llu bytes rejected (too "
                "short)",
                (unsigned long long)size);
        return fmi2Error;
    }
    memcpy(&f, buf, sizeof f);
    if (!fixed_ok(&f, stepping)) {
        fmu_log(c, fmi2Error,
                "UnfalsifiedSupervisor: FMU state rejected (not a state of this "
                "model)");
        return fmi2Error;
    }
    if (size != state_size(&f)) {
        fmu_log(c, fmi2Error,
                "UnfalsifiedSupervisor: FMU state of %llu bytes rejected "
                "(expected %llu)",
                (unsigned long long)size, (unsigned long long)state_size(&f));
        return fmi2Error;
    }
    n = f.configured ? (size_t)f.n : 0;
    ni = integral_size(&f);
    buf += sizeof(Fixed);
    if (n > 0) {
        /* the arrays for the state's bank size and modes */
        Fixed keep = m->f;
        m->f = f;
        if (!alloc_arrays(c, m, n)) {
            m->f = keep;
            m->f.configured = 0;
            return fmi2Error;
        }
        memcpy(m->bank, buf, n * N_PAR * sizeof(double));
        buf += n * N_PAR * sizeof(double);
        memcpy(m->I, buf, ni * sizeof(double));
        buf += ni * sizeof(double);
        memcpy(m->q, buf, ni * sizeof(double));
    }
    m->f = f;
    m->have_filter = 0;
    m->pend_valid = 0;
    if (n > 0)
        bank_arrays(m);
    return fmi2OK;
}

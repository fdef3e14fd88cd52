/* AdaptiveController: the classical baseline, adaptive computed torque of Slotine and Li
 * (1987) per DOF, with projection onto the parameter bounds (direct feedthrough to T and s).
 *
 * The C twin of auvcosim/model/adaptive.py (read its docstring for the law and its signs):
 * the same checks, the same outputs, bit for bit.  Per DOF i, with the committed estimates
 * theta_hat = [m_hat, d_hat] and nu = eta_d - v_c (v_c = 0 for yaw),
 *     e = eta - eta_des,  e_d = eta_d - eta_des_d,
 *     s = e_d + Lambda e,  a_r = eta_des_dd - Lambda e_d,
 *     Y = [a_r, |nu| nu],  T = Y theta_hat - Kd s,
 * and the commit of a step h (forward Euler, then the projection onto the box):
 *     theta_hat_{k+1} = clip(theta_hat_k - h Gamma Y_k^T s_k, theta_min, theta_max).
 * Parameter order of theta: M11, D11, M22, D22, M33, D33, M44, D44 (the paper's eq. 36).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "variables.h"
#include "fmu.h"

#define N_DOF 4
#define N_PAR 8

static const char *const DOFS[N_DOF] = {"x", "y", "z", "psi"};
static const char *const PARAMS[N_PAR] = {"M11", "D11", "M22", "D22", "M33", "D33", "M44",
                                          "D44"};

typedef struct {
    int pos[N_DOF], vel[N_DOF], des[N_DOF], des_dot[N_DOF], des_ddot[N_DOF], vc[3];
    int T[N_DOF], hat[N_PAR], s[N_DOF];
    int Lambda, Kd[N_DOF], Gamma[N_PAR], lo[N_PAR], hi[N_PAR], hat0[N_PAR];
} Refs;

typedef struct {
    int configured;
    double theta[N_PAR];        /* the committed estimates */
    /* the parameter values the instance was configured from (a state loaded into another
     * instance takes its gains from them: the layer restores the variables after the model) */
    double par_real[N_VARS];
} AdaptiveState;

typedef struct {
    Refs vr;
    AdaptiveState s;
    double lam, Kd[N_DOF], Gamma[N_PAR], lo[N_PAR], hi[N_PAR];
} Adaptive;

/* ---------------------------------------------------------------------------------------- */

static int find_vr(Instance *c, const char *name)
{
    for (int i = 0; i < N_VARS; i++)
        if (strcmp(MODEL_VARS[i].name, name) == 0)
            return i;
    fmu_log(c, fmi2Fatal, "AdaptiveController: variable %s missing from variables.h", name);
    return -1;
}

/* v as the shortest decimal that reads back as v (like Python's repr). */
static const char *num(char *buf, double v)
{
    for (int p = 15; p <= 17; p++) {
        snprintf(buf, 32, "%.*g", p, v);
        if (strtod(buf, NULL) == v || v != v)
            break;
    }
    return buf;
}

static int check_finite(Instance *c, const char *name, double v)
{
    if (!isfinite(v)) {
        char b[32];
        fmu_log(c, fmi2Error, "parameter %s: %s is not finite", name, num(b, v));
        return 0;
    }
    return 1;
}

static int check_positive(Instance *c, const char *name, double v)
{
    char b[32];
    if (!check_finite(c, name, v))
        return 0;
    if (v <= 0.0) {
        fmu_log(c, fmi2Error, "parameter %s must be > 0, got %s", name, num(b, v));
        return 0;
    }
    return 1;
}

static int check_non_negative(Instance *c, const char *name, double v)
{
    char b[32];
    if (!check_finite(c, name, v))
        return 0;
    if (v < 0.0) {
        fmu_log(c, fmi2Error, "parameter %s must be >= 0, got %s", name, num(b, v));
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------------------------------- */

void *model_new(Instance *c)
{
    char name[64];
    Adaptive *m = fmu_calloc(c, 1, sizeof(Adaptive));
    if (m == NULL)
        return NULL;
    Refs *r = &m->vr;
    int ok = 1;
    for (int i = 0; i < N_DOF; i++) {
        const char *d = DOFS[i];
        ok &= (r->pos[i] = find_vr(c, d)) >= 0;
        snprintf(name, sizeof name, "%s_dot", d);
        ok &= (r->vel[i] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "%s_des", d);
        ok &= (r->des[i] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "%s_des_dot", d);
        ok &= (r->des_dot[i] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "%s_des_ddot", d);
        ok &= (r->des_ddot[i] = find_vr(c, name)) >= 0;
        if (i < 3) {
            snprintf(name, sizeof name, "vc_%s", d);
            ok &= (r->vc[i] = find_vr(c, name)) >= 0;
        }
        snprintf(name, sizeof name, "T%s", d);
        ok &= (r->T[i] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "s_%s", d);
        ok &= (r->s[i] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "Kd_%s", d);
        ok &= (r->Kd[i] = find_vr(c, name)) >= 0;
    }
    for (int j = 0; j < N_PAR; j++) {
        const char *q = PARAMS[j];
        snprintf(name, sizeof name, "%s_hat", q);
        ok &= (r->hat[j] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "Gamma_%s", q);
        ok &= (r->Gamma[j] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "%s_min", q);
        ok &= (r->lo[j] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "%s_max", q);
        ok &= (r->hi[j] = find_vr(c, name)) >= 0;
        snprintf(name, sizeof name, "%s_hat0", q);
        ok &= (r->hat0[j] = find_vr(c, name)) >= 0;
    }
    ok &= (r->Lambda = find_vr(c, "Lambda")) >= 0;
    if (!ok) {
        fmu_free(c, m);
        return NULL;
    }
    return m;
}

void model_free(Instance *c)
{
    fmu_free(c, c->model);
    c->model = NULL;
}

/* Check the parameters (the core's _configure, in its order); 0 on a bad one.  theta0: the
 * initial estimates. */
static int configure(Instance *c, Adaptive *m, const double *p, double *theta0)
{
    const Refs *r = &m->vr;
    char name[64], b1[32], b2[32], b3[32];
    if (!check_positive(c, "Lambda", p[r->Lambda]))
        return 0;
    m->lam = p[r->Lambda];
    for (int i = 0; i < N_DOF; i++) {
        snprintf(name, sizeof name, "Kd_%s", DOFS[i]);
        if (!check_positive(c, name, p[r->Kd[i]]))
            return 0;
        m->Kd[i] = p[r->Kd[i]];
    }
    for (int j = 0; j < N_PAR; j++) {
        snprintf(name, sizeof name, "Gamma_%s", PARAMS[j]);
        if (!check_non_negative(c, name, p[r->Gamma[j]]))
            return 0;
        m->Gamma[j] = p[r->Gamma[j]];
    }
    for (int j = 0; j < N_PAR; j++) {   /* check_bounds */
        const char *q = PARAMS[j];
        double lo = p[r->lo[j]], hi = p[r->hi[j]];
        snprintf(name, sizeof name, "%s_min", q);
        if (!check_positive(c, name, lo))
            return 0;
        snprintf(name, sizeof name, "%s_max", q);
        if (!check_positive(c, name, hi))
            return 0;
        if (lo > hi) {
            fmu_log(c, fmi2Error, "bounds of %s: %s_min = %s > %s_max = %s", q, q, num(b1, lo),
                    q, num(b2, hi));
            return 0;
        }
        m->lo[j] = lo;
        m->hi[j] = hi;
    }
    for (int j = 0; j < N_PAR; j++) {
        const char *q = PARAMS[j];
        double v = p[r->hat0[j]];
        snprintf(name, sizeof name, "%s_hat0", q);
        if (!check_finite(c, name, v))
            return 0;
        if (!(m->lo[j] <= v && v <= m->hi[j])) {
            fmu_log(c, fmi2Error, "parameter %s_hat0 = %s is outside its bounds [%s_min, "
                    "%s_max] = [%s, %s]", q, num(b1, v), q, q, num(b2, m->lo[j]),
                    num(b3, m->hi[j]));
            return 0;
        }
        theta0[j] = v;
    }
    return 1;
}

/* (T, s, Y) per DOF from the current inputs and the committed estimates (the core's _law). */
static void law(const Instance *c, const Adaptive *m, double *T, double *S, double Y[][2])
{
    const Refs *r = &m->vr;
    const double *v = c->real;
    const double lam = m->lam;
    const double *th = m->s.theta;
    for (int i = 0; i < N_DOF; i++) {
        double vel = v[r->vel[i]];
        double e = v[r->pos[i]] - v[r->des[i]], e_d = vel - v[r->des_dot[i]];
        double s = e_d + lam * e;
        double a_r = v[r->des_ddot[i]] - lam * e_d;
        double nu = vel - (i < 3 ? v[r->vc[i]] : 0.0);  /* relative to the known current */
        double y0 = a_r, y1 = fabs(nu) * nu;
        T[i] = th[2 * i] * y0 + th[2 * i + 1] * y1 - m->Kd[i] * s;
        S[i] = s;
        Y[i][0] = y0;
        Y[i][1] = y1;
    }
}

static void put_outputs(Instance *c, const Adaptive *m, const double *T, const double *S)
{
    for (int i = 0; i < N_DOF; i++) {
        c->real[m->vr.T[i]] = T[i];
        c->real[m->vr.s[i]] = S[i];
    }
    for (int j = 0; j < N_PAR; j++)
        c->real[m->vr.hat[j]] = m->s.theta[j];
}

fmi2Status model_exit_initialization(Instance *c)
{
    Adaptive *m = c->model;
    double theta0[N_PAR];
    if (!configure(c, m, c->real, theta0))
        return fmi2Error;
    memcpy(m->s.par_real, c->real, sizeof m->s.par_real);
    memcpy(m->s.theta, theta0, sizeof theta0);
    m->s.configured = 1;
    model_outputs(c);
    return fmi2OK;
}

void model_outputs(Instance *c)
{
    Adaptive *m = c->model;
    double T[N_DOF], S[N_DOF], Y[N_DOF][2];
    if (m == NULL || !m->s.configured)
        return;
    law(c, m, T, S, Y);
    put_outputs(c, m, T, S);
}

fmi2Status model_do_step(Instance *c, double h)
{
    static const char *const out_names[2 * N_DOF] = {"Tx", "Ty", "Tz", "Tpsi", "s_x", "s_y",
                                                     "s_z", "s_psi"};
    Adaptive *m = c->model;
    double T[N_DOF], S[N_DOF], Y[N_DOF][2];
    char b[32];
    law(c, m, T, S, Y);
    put_outputs(c, m, T, S);
    for (int i = 0; i < 2 * N_DOF; i++) {
        double v = i < N_DOF ? T[i] : S[i - N_DOF];
        if (!isfinite(v)) {
            fmu_log(c, fmi2Discard, "AdaptiveController: non-finite %s at t = %s; the step "
                    "would commit a non-finite state (step rejected)", out_names[i],
                    num(b, c->time));
            return fmi2Discard;
        }
    }
    for (int j = 0; j < N_PAR; j++) {
        int i = j / 2, k = j % 2;   /* DOF, and 0: mass, 1: damping */
        double q = m->s.theta[j] - h * m->Gamma[j] * Y[i][k] * S[i];
        /* Python's min(max(q, lo), hi) */
        q = m->lo[j] > q ? m->lo[j] : q;
        q = m->hi[j] < q ? m->hi[j] : q;
        m->s.theta[j] = q;
    }
    model_outputs(c);
    return fmi2OK;
}

size_t model_state_size(const Instance *c)
{
    (void)c;
    return sizeof(AdaptiveState);
}

void model_state_save(const Instance *c, unsigned char *buf)
{
    const Adaptive *m = c->model;
    memcpy(buf, &m->s, sizeof(AdaptiveState));
}

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size)
{
    Adaptive *m = c->model;
    AdaptiveState s;
    double theta0[N_PAR];
    if (size != sizeof(AdaptiveState)) {
        fmu_log(c, fmi2Error, "AdaptiveController: FMU state of %zu bytes rejected (expected "
                "%zu)", size, sizeof(AdaptiveState));
        return fmi2Error;
    }
    memcpy(&s, buf, sizeof s);
    /* the gains and bounds from the parameters of the state (the layer restores the variable
     * values, outputs included, after this call) */
    if (s.configured && !configure(c, m, s.par_real, theta0))
        return fmi2Error;
    m->s = s;
    return fmi2OK;
}

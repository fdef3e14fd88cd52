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

/* Value references (the generated variables.h), per DOF x y z psi and per parameter in the
 * order of theta. */
static const int VR_ETA[N_DOF] = {VR_x, VR_y, VR_z, VR_psi};
static const int VR_ETA_D[N_DOF] = {VR_x_dot, VR_y_dot, VR_z_dot, VR_psi_dot};
static const int VR_DES[N_DOF] = {VR_x_des, VR_y_des, VR_z_des, VR_psi_des};
static const int VR_DES_D[N_DOF] = {VR_x_des_dot, VR_y_des_dot, VR_z_des_dot, VR_psi_des_dot};
static const int VR_DES_DD[N_DOF] = {VR_x_des_ddot, VR_y_des_ddot, VR_z_des_ddot, VR_psi_des_ddot};
static const int VR_VC[3] = {VR_vc_x, VR_vc_y, VR_vc_z};
static const int VR_T[N_DOF] = {VR_Tx, VR_Ty, VR_Tz, VR_Tpsi};
static const int VR_S[N_DOF] = {VR_s_x, VR_s_y, VR_s_z, VR_s_psi};
static const int VR_KD[N_DOF] = {VR_Kd_x, VR_Kd_y, VR_Kd_z, VR_Kd_psi};
static const int VR_HAT[N_PAR] = {VR_M11_hat, VR_D11_hat, VR_M22_hat, VR_D22_hat,
                                  VR_M33_hat, VR_D33_hat, VR_M44_hat, VR_D44_hat};
static const int VR_GAMMA[N_PAR] = {VR_Gamma_M11, VR_Gamma_D11, VR_Gamma_M22, VR_Gamma_D22,
                                    VR_Gamma_M33, VR_Gamma_D33, VR_Gamma_M44, VR_Gamma_D44};
static const int VR_MIN[N_PAR] = {VR_M11_min, VR_D11_min, VR_M22_min, VR_D22_min,
                                  VR_M33_min, VR_D33_min, VR_M44_min, VR_D44_min};
static const int VR_MAX[N_PAR] = {VR_M11_max, VR_D11_max, VR_M22_max, VR_D22_max,
                                  VR_M33_max, VR_D33_max, VR_M44_max, VR_D44_max};
static const int VR_HAT0[N_PAR] = {VR_M11_hat0, VR_D11_hat0, VR_M22_hat0, VR_D22_hat0,
                                   VR_M33_hat0, VR_D33_hat0, VR_M44_hat0, VR_D44_hat0};
#define NAME(vr) (MODEL_VARS[vr].name)

typedef struct {
    int configured;
    double theta[N_PAR]; /* the committed estimates */
    /* the parameter values the instance was configured from (a state loaded into another
     * instance takes its gains from them: the layer restores the variables after the model) */
    double par_real[N_VARS];
} AdaptiveState;

typedef struct {
    AdaptiveState s;
    double lam, Kd[N_DOF], Gamma[N_PAR], lo[N_PAR], hi[N_PAR];
} Adaptive;

/* ---------------------------------------------------------------------------------------- */

/* ---------------------------------------------------------------------------------------- */

void *model_new(Instance *c) { return fmu_calloc(c, 1, sizeof(Adaptive)); }

void model_free(Instance *c)
{
    fmu_free(c, c->model);
    c->model = NULL;
}

/* Check the parameters (the core's _configure, in its order); 0 on a bad one.  theta0: the
 * initial estimates. */
static int configure(Instance *c, Adaptive *m, const double *p, double *theta0)
{
    /* the rules of auvcosim/model/rules.py, generated (checks.c; no Integer or String
     * parameters) */
    if (!model_check_parameters(c, p, c->integer, c->string))
        return 0;
    m->lam = p[VR_Lambda];
    for (int i = 0; i < N_DOF; i++)
        m->Kd[i] = p[VR_KD[i]];
    for (int j = 0; j < N_PAR; j++) {
        m->Gamma[j] = p[VR_GAMMA[j]];
        m->lo[j] = p[VR_MIN[j]];
        m->hi[j] = p[VR_MAX[j]];
        theta0[j] = p[VR_HAT0[j]];
    }
    return 1;
}

/* (T, s, Y) per DOF from the current inputs and the committed estimates (the core's _law). */
static void law(const Instance *c, const Adaptive *m, double *T, double *S, double Y[][2])
{
    const double *v = c->real;
    const double lam = m->lam;
    const double *th = m->s.theta;
    for (int i = 0; i < N_DOF; i++) {
        double vel = v[VR_ETA_D[i]];
        double e = v[VR_ETA[i]] - v[VR_DES[i]], e_d = vel - v[VR_DES_D[i]];
        double s = e_d + lam * e;
        double a_r = v[VR_DES_DD[i]] - lam * e_d;
        double nu = vel - (i < 3 ? v[VR_VC[i]] : 0.0); /* relative to the known current */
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
        c->real[VR_T[i]] = T[i];
        c->real[VR_S[i]] = S[i];
    }
    for (int j = 0; j < N_PAR; j++)
        c->real[VR_HAT[j]] = m->s.theta[j];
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
    Adaptive *m = c->model;
    double T[N_DOF], S[N_DOF], Y[N_DOF][2];
    char b[32];
    law(c, m, T, S, Y);
    put_outputs(c, m, T, S);
    for (int i = 0; i < 2 * N_DOF; i++) {
        double v = i < N_DOF ? T[i] : S[i - N_DOF];
        if (!isfinite(v)) {
            fmu_log(c, fmi2Discard,
                    "AdaptiveController: non-finite %s at t = %s; the step "
                    "would commit a non-finite state (step rejected)",
                    NAME(i < N_DOF ? VR_T[i] : VR_S[i - N_DOF]), fmu_repr(b, c->time));
            return fmi2Discard;
        }
    }
    for (int j = 0; j < N_PAR; j++) {
        int i = j / 2, k = j % 2; /* DOF, and 0: mass, 1: damping */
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

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping)
{
    Adaptive *m = c->model;
    AdaptiveState s;
    double theta0[N_PAR];
    if (size != sizeof(AdaptiveState)) {
        fmu_log(c, fmi2Error,
                "AdaptiveController: FMU state of %zu bytes rejected (expected "
                "%zu)",
                size, sizeof(AdaptiveState));
        return fmi2Error;
    }
    memcpy(&s, buf, sizeof s);
    if ((s.configured & ~1) || (stepping && !s.configured)) {
        fmu_log(c, fmi2Error,
                "AdaptiveController: FMU state rejected (configured = %d in a "
                "state %s initialization)",
                s.configured, stepping ? "after" : "before");
        return fmi2Error;
    }
    /* the gains and bounds from the parameters of the state (the layer restores the variable
     * values, outputs included, after this call) */
    if (s.configured && !configure(c, m, s.par_real, theta0))
        return fmi2Error;
    m->s = s;
    return fmi2OK;
}

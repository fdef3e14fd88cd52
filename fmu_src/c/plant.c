/* AuvPlant: the 4-DOF AUV of the paper's eq. 4, 35 and 36,
 *
 *     M eta_dd + D |eta_d - v_c| (eta_d - v_c) = sat(T) + T_E,
 *
 * with diagonal M = diag(M11, M22, M33, M44) and D = diag(D11, .., D44): four decoupled
 * second-order equations, eta = [x y z psi].  The same model as auvcosim/model/plant.py,
 * operation for operation (compile with -ffp-contract=off: bit-identical results):
 *
 * Co-Simulation: each communication step h is split into ceil(h / h_int) equal classical RK4
 * steps per DOF with sat(T) + T_E and the current v_c = [vc_x vc_y vc_z 0] held; more than
 * MAX_SUBSTEPS is refused (fmi2Discard naming h_int).  eta_dd is the acceleration at the end
 * of the step (no direct feedthrough), T*_applied the saturated force held over it.  With
 * change_time = t_c >= 0 the parameters are M11..D44 before t_c and M11_after..D44_after from
 * t_c on; a step containing t_c is integrated in two pieces [t, t_c] and [t_c, t + h].
 *
 * Model Exchange: the states are x = [eta, eta_d] (variables.h: STATE_VRS), the host
 * integrates x_dot = [eta_d, eta_dd]; eta_dd and T*_applied are those of the current
 * inputs (direct feedthrough of T, TE, vc); change_time is a time event.
 */
#include <math.h>
#include <string.h>

#include "variables.h"
#include "fmu.h"

#define NDOF 4

static const unsigned VR_T[NDOF] = {VR_Tx, VR_Ty, VR_Tz, VR_Tpsi};
static const unsigned VR_TE[NDOF] = {VR_TEx, VR_TEy, VR_TEz, VR_TEpsi};
static const unsigned VR_ETA[NDOF] = {VR_x, VR_y, VR_z, VR_psi};
static const unsigned VR_ETA_D[NDOF] = {VR_x_dot, VR_y_dot, VR_z_dot, VR_psi_dot};
static const unsigned VR_ETA_DD[NDOF] = {VR_x_ddot, VR_y_ddot, VR_z_ddot, VR_psi_ddot};
static const unsigned VR_T_APPLIED[NDOF] = {VR_Tx_applied, VR_Ty_applied, VR_Tz_applied,
                                            VR_Tpsi_applied};
static const unsigned VR_Mii[NDOF] = {VR_M11, VR_M22, VR_M33, VR_M44};
static const unsigned VR_Dii[NDOF] = {VR_D11, VR_D22, VR_D33, VR_D44};
static const unsigned VR_Mii_AFTER[NDOF] = {VR_M11_after, VR_M22_after, VR_M33_after, VR_M44_after};
static const unsigned VR_Dii_AFTER[NDOF] = {VR_D11_after, VR_D22_after, VR_D33_after, VR_D44_after};
static const unsigned VR_ETA0[NDOF] = {VR_x0, VR_y0, VR_z0, VR_psi0};
static const unsigned VR_ETA_D0[NDOF] = {VR_x_dot0, VR_y_dot0, VR_z_dot0, VR_psi_dot0};
static const unsigned VR_T_MAX[NDOF] = {VR_T_max_x, VR_T_max_y, VR_T_max_z, VR_T_max_psi};

typedef struct {
    double M[NDOF], D[NDOF];             /* before change_time */
    double M_after[NDOF], D_after[NDOF]; /* from change_time on */
    double T_max[NDOF];                  /* thruster limits (0: unlimited) */
    int saturates;
    double h_int;
    double change_time; /* < 0: never */
    int changed;        /* ME: the parameters are those after change_time */
} Plant;

void *model_new(Instance *c) { return fmu_calloc(c, 1, sizeof(Plant)); }

void model_free(Instance *c)
{
    fmu_free(c, c->model);
    c->model = NULL;
}

/* ---- the equations ---------------------------------------------------------------------- */

/* sat(T)_i = min(max(T_i, -T_max_i), T_max_i) where T_max_i > 0, T_i where it is 0 */
static double saturate(double tau, double tm)
{
    if (!(tm > 0.0))
        return tau;
    double s = tau;
    if (-tm > s)
        s = -tm; /* max(tau, -tm) */
    if (tm < s)
        s = tm; /* min(., tm) */
    return s;
}

/* n RK4 steps of one DOF: p_dot = v, v_dot = a(v) = T/M - (D/M) |v - vc| (v - vc)
 * (plant.py _rk4_dof: fm = f / m, dm = d / m) */
static void rk4_dof(double *pp, double *pv, double fm, double dm, double h, long n, double vc)
{
    double p = *pp, v = *pv;
    double h2 = 0.5 * h, h6 = h / 6.0;
    for (long k = 0; k < n; k++) {
        double r1 = v - vc;
        double a1 = fm - dm * fabs(r1) * r1;
        double v2 = v + h2 * a1;
        double r2 = v2 - vc;
        double a2 = fm - dm * fabs(r2) * r2;
        double v3 = v + h2 * a2;
        double r3 = v3 - vc;
        double a3 = fm - dm * fabs(r3) * r3;
        double v4 = v + h * a3;
        double r4 = v4 - vc;
        double a4 = fm - dm * fabs(r4) * r4;
        p = p + h6 * (v + 2.0 * (v2 + v3) + v4);
        v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4);
    }
    *pp = p;
    *pv = v;
}

/* eta_dd_i = (f_i - D_i |r| r) / M_i, r = eta_d_i - vc_i (plant.py acceleration) */
static double accel(double f, double v, double vc, double m, double d)
{
    double r = v - vc;
    return (f - d * fabs(r) * r) / m;
}

/* ceil(h / h_int) equal RK4 steps (at least 1), or 0 (with a log message naming h_int) when
 * that is more than MAX_SUBSTEPS (plant.py substeps) */
static long substeps(Instance *c, double h, double h_int)
{
    double ratio = h / h_int;
    if (!(ratio <= MAX_SUBSTEPS + 1e-9)) {
        fmu_log(c, fmi2Discard,
                "AuvPlant: parameter h_int = %g s splits a %g s step into %.3g "
                "RK4 steps, more than the limit of %d; use h_int >= %g s",
                h_int, h, ratio, MAX_SUBSTEPS, h / MAX_SUBSTEPS);
        return 0;
    }
    double n = ceil(ratio - 1e-9);
    return n < 1.0 ? 1 : (long)n;
}

/* the held inputs: the applied force T (saturated) and the current [vc_x vc_y vc_z 0] */
static void held_inputs(const Instance *c, const Plant *s, double T[NDOF], double vc[NDOF])
{
    for (int i = 0; i < NDOF; i++) {
        T[i] = c->real[VR_T[i]];
        if (s->saturates)
            T[i] = saturate(T[i], s->T_max[i]);
    }
    vc[0] = c->real[VR_vc_x];
    vc[1] = c->real[VR_vc_y];
    vc[2] = c->real[VR_vc_z];
    vc[3] = 0.0;
}

fmi2Status model_exit_initialization(Instance *c)
{
    Plant *s = c->model;
    /* the rules of auvcosim/model/rules.py, generated (checks.c) */
    if (!model_check_parameters(c, c->real, c->integer, c->string))
        return fmi2Error;
    for (int i = 0; i < NDOF; i++) {
        s->M[i] = c->real[VR_Mii[i]];
        s->D[i] = c->real[VR_Dii[i]];
        s->M_after[i] = c->real[VR_Mii_AFTER[i]];
        s->D_after[i] = c->real[VR_Dii_AFTER[i]];
        s->T_max[i] = c->real[VR_T_MAX[i]];
    }
    s->saturates = 0;
    for (int i = 0; i < NDOF; i++)
        if (s->T_max[i] != 0.0)
            s->saturates = 1;
    s->h_int = c->real[VR_h_int];
    s->change_time = c->real[VR_change_time];
    s->changed = s->change_time >= 0.0 && c->time >= s->change_time;
    /* the state at the start: eta0, eta_d0, the force-free acceleration (of the changed plant
     * if the change is at or before the start time), no force applied */
    const double *M = s->changed ? s->M_after : s->M;
    const double *D = s->changed ? s->D_after : s->D;
    for (int i = 0; i < NDOF; i++) {
        double v = c->real[VR_ETA_D0[i]];
        c->real[VR_ETA[i]] = c->real[VR_ETA0[i]];
        c->real[VR_ETA_D[i]] = v;
        c->real[VR_ETA_DD[i]] = (0.0 - D[i] * fabs(v - 0.0) * (v - 0.0)) / M[i];
        c->real[VR_T_APPLIED[i]] = 0.0;
    }
    if (c->type == fmi2ModelExchange)
        model_outputs(c);
    return fmi2OK;
}

static fmi2Status commit(Instance *c, double t, const double pos[NDOF], const double vel[NDOF],
                         const double acc[NDOF], const double T[NDOF])
{
    for (int i = 0; i < NDOF; i++) {
        if (!isfinite(pos[i]) || !isfinite(vel[i]) || !isfinite(acc[i])) {
            char b[32];
            fmu_log(c, fmi2Discard,
                    "AuvPlant: state became non-finite in the step from "
                    "t = %s (step rejected, state kept)",
                    fmu_repr(b, t));
            return fmi2Discard;
        }
    }
    for (int i = 0; i < NDOF; i++) {
        c->real[VR_ETA[i]] = pos[i];
        c->real[VR_ETA_D[i]] = vel[i];
        c->real[VR_ETA_DD[i]] = acc[i];
        c->real[VR_T_APPLIED[i]] = T[i];
    }
    return fmi2OK;
}

fmi2Status model_do_step(Instance *c, double h)
{
    const Plant *s = c->model;
    double t = c->time;
    double T[NDOF], vc[NDOF], f[NDOF], pos[NDOF], vel[NDOF], acc[NDOF];
    long n = substeps(c, h, s->h_int); /* the whole step is bounded as a plain one */
    if (n == 0)
        return fmi2Discard;
    held_inputs(c, s, T, vc);
    for (int i = 0; i < NDOF; i++) {
        f[i] = T[i] + c->real[VR_TE[i]];
        pos[i] = c->real[VR_ETA[i]];
        vel[i] = c->real[VR_ETA_D[i]];
    }
    double tc = s->change_time;
    if (!(tc >= 0.0 && t + h > tc + 1e-9 * h)) {
        for (int i = 0; i < NDOF; i++) {
            double m = s->M[i], d = s->D[i];
            rk4_dof(&pos[i], &vel[i], f[i] / m, d / m, h / (double)n, n, vc[i]);
            acc[i] = accel(f[i], vel[i], vc[i], m, d);
        }
        return commit(c, t, pos, vel, acc, T);
    }
    /* a step that ends after change_time: [t, t_c] with M, D and [t_c, t + h] with the
     * parameters after (only the latter once t_c has passed) */
    double lengths[2];
    const double *Ms[2], *Ds[2];
    int pieces;
    if (t >= tc - 1e-9 * h) {
        pieces = 1;
        lengths[0] = h;
        Ms[0] = s->M_after;
        Ds[0] = s->D_after;
    } else {
        pieces = 2;
        lengths[0] = tc - t;
        Ms[0] = s->M;
        Ds[0] = s->D;
        lengths[1] = t + h - tc;
        Ms[1] = s->M_after;
        Ds[1] = s->D_after;
    }
    for (int k = 0; k < pieces; k++) {
        long nk = substeps(c, lengths[k], s->h_int);
        if (nk == 0)
            return fmi2Discard;
        for (int i = 0; i < NDOF; i++)
            rk4_dof(&pos[i], &vel[i], f[i] / Ms[k][i], Ds[k][i] / Ms[k][i], lengths[k] / (double)nk,
                    nk, vc[i]);
    }
    for (int i = 0; i < NDOF; i++)
        acc[i] = accel(f[i], vel[i], vc[i], s->M_after[i], s->D_after[i]);
    return commit(c, t, pos, vel, acc, T);
}

/* Model Exchange: eta_dd and T*_applied of the current states and inputs (CS: the outputs
 * are those of the last step, nothing to do). */
void model_outputs(Instance *c)
{
    const Plant *s = c->model;
    double T[NDOF], vc[NDOF];
    if (c->type != fmi2ModelExchange)
        return;
    held_inputs(c, s, T, vc);
    const double *M = s->changed ? s->M_after : s->M;
    const double *D = s->changed ? s->D_after : s->D;
    for (int i = 0; i < NDOF; i++) {
        double f = T[i] + c->real[VR_TE[i]];
        c->real[VR_ETA_DD[i]] = accel(f, c->real[VR_ETA_D[i]], vc[i], M[i], D[i]);
        c->real[VR_T_APPLIED[i]] = T[i];
    }
}

size_t model_state_size(const Instance *c)
{
    (void)c;
    return sizeof(Plant);
}

void model_state_save(const Instance *c, unsigned char *buf)
{
    memcpy(buf, c->model, sizeof(Plant));
}

/* a state's flags are 0 or 1; stepping: the configuration is one that configure accepts
 * (h_int, M, D > 0 and finite; T_max >= 0) */
static int plant_state_ok(const Plant *p, int stepping)
{
    if ((p->saturates & ~1) || (p->changed & ~1))
        return 0;
    if (!stepping)
        return 1;
    if (!(isfinite(p->h_int) && p->h_int > 0) || isnan(p->change_time))
        return 0;
    for (int i = 0; i < NDOF; i++)
        if (!(isfinite(p->M[i]) && p->M[i] > 0 && isfinite(p->D[i]) && p->D[i] > 0
              && isfinite(p->M_after[i]) && p->M_after[i] > 0 && isfinite(p->D_after[i])
              && p->D_after[i] > 0 && p->T_max[i] >= 0))
            return 0;
    return 1;
}

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping)
{
    if (size != sizeof(Plant)) {
        fmu_log(c, fmi2Error, "AuvPlant: FMU state of %zu bytes, expected %zu", size,
                sizeof(Plant));
        return fmi2Error;
    }
    Plant p;
    memcpy(&p, buf, sizeof p);
    if (!plant_state_ok(&p, stepping)) {
        fmu_log(c, fmi2Error, "AuvPlant: FMU state rejected (a flag, h_int, M or D out of range)");
        return fmi2Error;
    }
    memcpy(c->model, &p, sizeof(Plant));
    return fmi2OK;
}

/* ---- Model Exchange: x = [eta, eta_d] ---------------------------------------------------- */

void model_get_states(const Instance *c, double *x)
{
    for (int i = 0; i < NDOF; i++) {
        x[i] = c->real[VR_ETA[i]];
        x[NDOF + i] = c->real[VR_ETA_D[i]];
    }
}

void model_set_states(Instance *c, const double *x)
{
    for (int i = 0; i < NDOF; i++) {
        c->real[VR_ETA[i]] = x[i];
        c->real[VR_ETA_D[i]] = x[NDOF + i];
    }
}

/* eta_dot = eta_d, eta_dd = T/M - (D/M) |eta_d - vc| (eta_d - vc): the acceleration in the
 * form and order of the Co-Simulation step's RK4 stages (rk4_dof), so that a host's RK4 with the
 * plant's h_int gives the CS plant's result bit for bit (the output x_ddot keeps the form of
 * plant.py's acceleration(), (f - D |r| r) / M, which can differ from this in the last bit). */
void model_derivatives(Instance *c, double *dx)
{
    const Plant *s = c->model;
    double T[NDOF], vc[NDOF];
    model_outputs(c);
    held_inputs(c, s, T, vc);
    const double *M = s->changed ? s->M_after : s->M;
    const double *D = s->changed ? s->D_after : s->D;
    for (int i = 0; i < NDOF; i++) {
        double v = c->real[VR_ETA_D[i]], r = v - vc[i];
        double fm = (T[i] + c->real[VR_TE[i]]) / M[i], dm = D[i] / M[i];
        dx[i] = v;
        dx[NDOF + i] = fm - dm * fabs(r) * r;
    }
}

double model_next_event_time(const Instance *c)
{
    const Plant *s = c->model;
    return (s->change_time >= 0.0 && !s->changed) ? s->change_time : -1.0;
}

void model_event_update(Instance *c)
{
    Plant *s = c->model;
    if (s->change_time >= 0.0 && c->time >= s->change_time - 1e-9 * fmax(1.0, fabs(s->change_time)))
        s->changed = 1;
}

/* Sensor: the vehicle's measurements between the plant and the controller, with noise,
 * quantisation, a delay in samples and dropouts (direct feedthrough).
 *
 * The C twin of auvcosim/model/sensor.py (read its docstring for the model): the same draws,
 * the same checks, the same outputs, bit for bit.  At each sample k, for each group g
 * (position, velocity, acceleration) and channel c of the group, with true input u_c(k):
 *   1. noise and quantisation: z_c(k) = Q_c(u_c(k) + sigma_c n_c(k)),
 *      Q_c(v) = q_c floor(v / q_c + 1/2) (q_c = 0: none);
 *   2. delay: m_c(k) = z_c(k - d_g), z_c(0) before d_g samples exist;
 *   3. dropout: with probability p_g the group's sample is lost and its outputs hold,
 *      y_c(k) = y_c(k - 1); else y_c(k) = m_c(k).  Sample 0 is never lost.
 * T*_applied: no noise, no quantisation, no dropout; delayed with the acceleration.
 * Draws per sample from default_rng(seed): 12 standard normals (output order), then 3 uniforms
 * (position, velocity, acceleration; lost when u < p_g), made when the previous sample is
 * committed.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "variables.h"
#include "fmu.h"
#include "random.h"

#define N_MEAS 12 /* measured channels */
#define N_OUT 16  /* outputs: the 12 channels and T*_applied */
#define N_GROUPS 3

/* Value references (the generated variables.h): inputs and outputs in the output order
 * (eta, eta_d, eta_dd, T*_applied), the parameters per channel and per group. */
static const int VR_IN[N_OUT] = {
    VR_x_true,          VR_y_true,          VR_z_true,          VR_psi_true,
    VR_x_dot_true,      VR_y_dot_true,      VR_z_dot_true,      VR_psi_dot_true,
    VR_x_ddot_true,     VR_y_ddot_true,     VR_z_ddot_true,     VR_psi_ddot_true,
    VR_Tx_applied_true, VR_Ty_applied_true, VR_Tz_applied_true, VR_Tpsi_applied_true};
static const int VR_OUT[N_OUT] = {VR_x,          VR_y,          VR_z,          VR_psi,
                                  VR_x_dot,      VR_y_dot,      VR_z_dot,      VR_psi_dot,
                                  VR_x_ddot,     VR_y_ddot,     VR_z_ddot,     VR_psi_ddot,
                                  VR_Tx_applied, VR_Ty_applied, VR_Tz_applied, VR_Tpsi_applied};
static const int VR_SIGMA[N_MEAS] = {VR_sigma_x,      VR_sigma_y,       VR_sigma_z,
                                     VR_sigma_psi,    VR_sigma_x_dot,   VR_sigma_y_dot,
                                     VR_sigma_z_dot,  VR_sigma_psi_dot, VR_sigma_x_ddot,
                                     VR_sigma_y_ddot, VR_sigma_z_ddot,  VR_sigma_psi_ddot};
static const int VR_QUANTUM[N_MEAS] = {VR_quantum_x,      VR_quantum_y,       VR_quantum_z,
                                       VR_quantum_psi,    VR_quantum_x_dot,   VR_quantum_y_dot,
                                       VR_quantum_z_dot,  VR_quantum_psi_dot, VR_quantum_x_ddot,
                                       VR_quantum_y_ddot, VR_quantum_z_ddot,  VR_quantum_psi_ddot};
static const int VR_DELAY[N_GROUPS] = {VR_delay_position, VR_delay_velocity, VR_delay_acceleration};
static const int VR_DROPOUT[N_GROUPS] = {VR_dropout_position, VR_dropout_velocity,
                                         VR_dropout_acceleration};
#define NAME(vr) (MODEL_VARS[vr].name)

/* The fixed-size part of the state (the ring of past samples follows it in an FMU state). */
typedef struct {
    int configured;
    int depth;                       /* rows of the ring: max(max(delay), 1) */
    int64_t k;                       /* the sample at the current time */
    double y_prev[N_OUT];            /* y(k - 1) */
    double draws[N_MEAS + N_GROUPS]; /* the draws of sample k */
    Rng rng;                         /* default_rng(seed) */
    /* the parameter values the instance was configured from (a state loaded into another
     * instance rebuilds from them: the layer restores the variables after the model) */
    double par_real[N_VARS];
    int par_int[N_VARS];
} SensorState;

typedef struct {
    SensorState s;
    double *ring; /* z(j) is row j % depth (N_OUT values a row) */
    double sigma[N_MEAS], quantum[N_MEAS], dropout[N_GROUPS];
    int delay[N_GROUPS], any_delay;
    int group[N_OUT]; /* the group of each output; T*_applied: acceleration */
} SensorModel;

/* ---------------------------------------------------------------------------------------- */

/* Q(v) = q floor(v / q + 1/2): v rounded half up to a multiple of q (q = 0: v). */
static double quantise(double v, double q)
{
    if (q == 0.0)
        return v;
    return q * floor(v / q + 0.5);
}

/* ---------------------------------------------------------------------------------------- */

void *model_new(Instance *c)
{
    SensorModel *m = fmu_calloc(c, 1, sizeof(SensorModel));
    if (m == NULL)
        return NULL;
    for (int i = 0; i < N_OUT; i++)
        m->group[i] = i < N_MEAS ? i / 4 : 2;
    return m;
}

void model_free(Instance *c)
{
    SensorModel *m = c->model;
    if (m == NULL)
        return;
    fmu_free(c, m->ring);
    fmu_free(c, m);
    c->model = NULL;
}

/* Check the parameters (the core's _configure) and allocate the ring; 0 on a bad one. */
static int configure(Instance *c, SensorModel *m, const double *p, const int *pint)
{
    /* the rules of auvcosim/model/rules.py, generated (checks.c) */
    if (!model_check_parameters(c, p, pint, c->string))
        return 0;
    for (int i = 0; i < N_MEAS; i++) {
        m->sigma[i] = p[VR_SIGMA[i]];
        m->quantum[i] = p[VR_QUANTUM[i]];
    }
    int depth = 1;
    m->any_delay = 0;
    for (int g = 0; g < N_GROUPS; g++) {
        int d = pint[VR_DELAY[g]];
        m->delay[g] = d;
        m->any_delay |= d != 0;
        if (d > depth)
            depth = d;
        m->dropout[g] = p[VR_DROPOUT[g]];
    }
    if (m->ring == NULL || m->s.depth != depth) {
        fmu_free(c, m->ring);
        m->ring = fmu_calloc(c, (size_t)depth * N_OUT, sizeof(double));
        if (m->ring == NULL) {
            fmu_log(c, fmi2Error, "Sensor: out of memory for a delay of %d samples", depth);
            return 0;
        }
    }
    m->s.depth = depth;
    return 1;
}

/* The draws of the next sample: 12 normals, then 3 uniforms. */
static void draw(SensorModel *m)
{
    for (int i = 0; i < N_MEAS; i++)
        m->s.draws[i] = rng_standard_normal(&m->s.rng);
    for (int g = 0; g < N_GROUPS; g++)
        m->s.draws[N_MEAS + g] = rng_random(&m->s.rng);
}

/* The core's _reset_state. */
static void reset_state(Instance *c, SensorModel *m)
{
    const uint32_t word = (uint32_t)c->integer[VR_seed];
    rng_seed_words(&m->s.rng, &word, 1);
    memset(m->ring, 0, (size_t)m->s.depth * N_OUT * sizeof(double));
    memset(m->s.y_prev, 0, sizeof m->s.y_prev);
    m->s.k = 0;
    draw(m);
    m->s.configured = 1;
}

/* z(k) (this sample's inputs with noise and quantisation) and y(k) (delayed, held where
 * dropped), the core's _measure. */
static void measure(const Instance *c, const SensorModel *m, double *z, double *y)
{
    const double *u = c->real;
    const double *n = m->s.draws;
    const int64_t k = m->s.k;
    const int64_t rows = m->s.depth;
    for (int i = 0; i < N_OUT; i++) {
        double v = u[VR_IN[i]];
        if (i < N_MEAS && (m->sigma[i] != 0.0 || m->quantum[i] != 0.0))
            v = quantise(v + m->sigma[i] * n[i], m->quantum[i]);
        z[i] = v;
    }
    const double *delayed[N_GROUPS];
    int lost[N_GROUPS];
    for (int g = 0; g < N_GROUPS; g++) {
        int64_t d = m->delay[g];
        if (d == 0)
            delayed[g] = z;
        else if (k >= d)
            delayed[g] = m->ring + ((k - d) % rows) * N_OUT;
        else /* z(0), the first sample (k = 0: this one) */
            delayed[g] = k ? m->ring : z;
        lost[g] = k > 0 && n[N_MEAS + g] < m->dropout[g];
    }
    for (int i = 0; i < N_OUT; i++) {
        int g = m->group[i];
        y[i] = lost[g] ? m->s.y_prev[i] : delayed[g][i];
    }
}

static void put_outputs(Instance *c, const double *y)
{
    for (int i = 0; i < N_OUT; i++)
        c->real[VR_OUT[i]] = y[i];
}

fmi2Status model_exit_initialization(Instance *c)
{
    SensorModel *m = c->model;
    if (!configure(c, m, c->real, c->integer))
        return fmi2Error;
    memcpy(m->s.par_real, c->real, sizeof m->s.par_real);
    memcpy(m->s.par_int, c->integer, sizeof m->s.par_int);
    reset_state(c, m);
    model_outputs(c);
    return fmi2OK;
}

void model_outputs(Instance *c)
{
    SensorModel *m = c->model;
    double z[N_OUT], y[N_OUT];
    if (m == NULL || !m->s.configured)
        return;
    measure(c, m, z, y);
    put_outputs(c, y);
}

fmi2Status model_do_step(Instance *c, double h)
{
    SensorModel *m = c->model;
    double z[N_OUT], y[N_OUT];
    char b[32];
    (void)h;
    measure(c, m, z, y);
    put_outputs(c, y);
    for (int i = 0; i < N_OUT; i++)
        if (!isfinite(y[i])) {
            fmu_log(c, fmi2Discard,
                    "Sensor: non-finite %s at t = %s; the step would commit a "
                    "non-finite state (step rejected)",
                    NAME(VR_OUT[i]), fmu_repr(b, c->time));
            return fmi2Discard;
        }
    if (m->any_delay)
        memcpy(m->ring + (m->s.k % m->s.depth) * N_OUT, z, sizeof z);
    memcpy(m->s.y_prev, y, sizeof y);
    m->s.k += 1;
    draw(m);
    model_outputs(c);
    return fmi2OK;
}

size_t model_state_size(const Instance *c)
{
    const SensorModel *m = c->model;
    size_t rows = m->s.configured ? (size_t)m->s.depth : 0;
    return sizeof(SensorState) + rows * N_OUT * sizeof(double);
}

void model_state_save(const Instance *c, unsigned char *buf)
{
    const SensorModel *m = c->model;
    memcpy(buf, &m->s, sizeof(SensorState));
    if (m->s.configured)
        memcpy(buf + sizeof(SensorState), m->ring, (size_t)m->s.depth * N_OUT * sizeof(double));
}

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping)
{
    SensorModel *m = c->model;
    SensorState s;
    if (size < sizeof(SensorState)) {
        fmu_log(c, fmi2Error, "Sensor: FMU state of %zu bytes rejected (too short)", size);
        return fmi2Error;
    }
    memcpy(&s, buf, sizeof s);
    if ((s.configured & ~1) || (stepping && !s.configured) || (s.rng.has_uint32 & ~1)
        || (s.configured && (s.depth < 1 || s.k < 0 || s.k == INT64_MAX))) {
        fmu_log(c, fmi2Error,
                "Sensor: FMU state rejected (configured = %d, ring of %d rows, "
                "sample %lld)",
                s.configured, s.depth, (long long)s.k);
        return fmi2Error;
    }
    size_t rows = s.configured ? (size_t)s.depth : 0;
    if (size != sizeof(SensorState) + rows * N_OUT * sizeof(double)) {
        fmu_log(c, fmi2Error, "Sensor: FMU state of %zu bytes rejected (expected %zu)", size,
                sizeof(SensorState) + rows * N_OUT * sizeof(double));
        return fmi2Error;
    }
    if (!s.configured) {
        m->s.configured = 0;
        return fmi2OK;
    }
    /* the ring follows from the parameters of the state (the layer restores the variable
     * values, outputs included, after this call) */
    if (!configure(c, m, s.par_real, s.par_int))
        return fmi2Error;
    if (m->s.depth != s.depth) {
        fmu_log(c, fmi2Error,
                "Sensor: FMU state with a ring of %d rows rejected (the delays "
                "give %d)",
                s.depth, m->s.depth);
        return fmi2Error;
    }
    m->s = s;
    memcpy(m->ring, buf + sizeof(SensorState), rows * N_OUT * sizeof(double));
    return fmi2OK;
}

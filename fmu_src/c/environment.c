/* Environment: the sea state, a Gauss-Markov water current and first-order wave forces of a
 * small body from a JONSWAP spectrum, at the vehicle's position (direct feedthrough).
 *
 * The C twin of auvcosim/model/environment.py (read its docstring for the model): the same
 * draws, the same checks, the same outputs, and every expression in the numpy core's order.
 *
 * Current (per axis, h the communication step, xi standard normal, x y z order):
 *     v_c(t0) = m + sigma xi_0,
 *     v_c(t_{k+1}) = m + phi (v_c(t_k) - m) + sigma sqrt(1 - phi^2) xi_k,  phi = exp(-h / tau),
 * the draws from default_rng([seed, 2]).
 * Waves: N sinusoids zeta = sum_j a_j cos(theta_j), theta_j = w_j t - k_j (x cos b + y sin b)
 * + p_j, k_j = w_j^2 / g, w_j uniform in the j-th of N equal bins of [w_lo, w_hi], p_j uniform
 * in [0, 2 pi) (default_rng([seed, 1]): N uniforms for w, then N for p), a_j = sqrt(2 S(w_j) dw)
 * with the JONSWAP spectrum S normalised so that m0 = Hs^2 / 16.
 * Forces: TEx = Mw11 cos(b) a_h, TEy = Mw22 sin(b) a_h, TEz = Mw33 a_v, TEpsi = 0 with
 *     a_h = -sum_j w_j^2 a_j e^{-k_j z} sin(theta_j),  a_v = sum_j w_j^2 a_j e^{-k_j z} cos(theta_j)
 * (z clipped at 0).  The sums run over j in ascending order.
 *
 * numpy computes the sums of the core with BLAS dot products and its own SIMD exp/sin/cos/pow,
 * so the waves agree with the core to rounding (not bit for bit); the current, drawn and
 * updated with the same operations, agrees bit for bit.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "variables.h"
#include "fmu.h"
#include "random.h"

#define G 9.81             /* gravity of the dispersion relation [m/s^2] */
#define NORM_POINTS 200000 /* midpoint rule of the JONSWAP normalisation */
#define PI 3.141592653589793

/* Value references (the generated variables.h). */
static const int VR_VC[3] = {VR_vc_x, VR_vc_y, VR_vc_z};
static const int VR_VC_MEAN[3] = {VR_vc_x_mean, VR_vc_y_mean, VR_vc_z_mean};
static const int VR_MW[3] = {VR_Mw11, VR_Mw22, VR_Mw33};
/* the outputs, in their order */
static const int VR_OUT[8] = {VR_vc_x, VR_vc_y, VR_vc_z, VR_TEx, VR_TEy, VR_TEz, VR_TEpsi, VR_zeta};
#define NAME(vr) (MODEL_VARS[vr].name)

/* What a configuration was made from (to rebuild the waves only when they change). */
typedef struct {
    double Hs, Tp, gamma, lo, hi, beta;
    int n, seed;
} WaveKey;

/* The state an FMU state saves (flat). */
typedef struct {
    int configured;
    double vc[3]; /* the current v_c(t_k) */
    Rng rng;      /* default_rng([seed, 2]) */
    /* the parameter values the instance was configured from (a state loaded into another
     * instance rebuilds its waves from them: the layer restores the variables after the
     * model) */
    double par_real[N_VARS];
    int par_int[N_VARS];
} EnvState;

typedef struct {
    EnvState s;
    /* parameters */
    double vc_mean[3], sigma, tau, Mw[3];
    /* the sinusoids (n of each; n = 0 without waves) */
    int n;
    double *omega, *k, *a, *phase, *w2a; /* one allocation (omega) */
    double cos_b, sin_b;
    WaveKey key;
    int have_key;
} Env;

/* ------------------------------------------------------------------------------ spectrum */

/* numpy's pairwise summation (np.add.reduce of a contiguous float64 array, started at 0). */
static double pairwise_sum(const double *a, size_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (size_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        size_t i;
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    size_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* A such that int_0^inf S dw = Hs^2 / 16: with x = w / w_p and u = exp(-5/4 x^-4) the
 * unnormalised m0 is Hs^2 / 16 * int_0^1 gamma^r(x(u)) du, by the midpoint rule on
 * NORM_POINTS points (the core's jonswap_normalisation).  buf: NORM_POINTS doubles. */
static double jonswap_normalisation(double gamma, double *buf)
{
    const size_t n = NORM_POINTS;
    for (size_t i = 0; i < n; i++) {
        double u = ((double)i + 0.5) / (double)n;
        double x = pow(-1.25 / log(u), 0.25);
        double s = x <= 1.0 ? 0.07 : 0.09;
        double d = x - 1.0;
        double r = exp(-(d * d) / (2.0 * (s * s)));
        buf[i] = pow(gamma, r);
    }
    double mean = (0.0 + pairwise_sum(buf, n)) / (double)n;
    return 1.0 / mean;
}

/* JONSWAP for Hs = 1 without A:
 * 5/16 w_p^4 w^-5 exp(-5/4 (w_p / w)^4) gamma^r, r = exp(-(w - w_p)^2 / (2 s^2 w_p^2)). */
static double jonswap_shape(double w, double Tp, double gamma)
{
    double wp = 2.0 * PI / Tp;
    if (!(w > 0.0))
        return 0.0;
    double s = w <= wp ? 0.07 : 0.09;
    double d = w - wp;
    double r = exp(-(d * d) / ((2.0 * (s * s)) * pow(wp, 2.0)));
    return 5.0 / 16.0 * pow(wp, 4.0) * pow(w, -5.0) * exp(-1.25 * pow(wp / w, 4.0)) * pow(gamma, r);
}

/* ---------------------------------------------------------------------------------------- */

void *model_new(Instance *c) { return fmu_calloc(c, 1, sizeof(Env)); }

static void free_waves(Instance *c, Env *m)
{
    fmu_free(c, m->omega);
    m->omega = m->k = m->a = m->phase = m->w2a = NULL;
    m->n = 0;
    m->have_key = 0;
}

void model_free(Instance *c)
{
    Env *m = c->model;
    if (m == NULL)
        return;
    free_waves(c, m);
    fmu_free(c, m);
    c->model = NULL;
}

/* The sinusoids of the checked parameters key (draw_waves); kept if drawn from the same
 * values already. */
static int draw_waves(Instance *c, Env *m, const WaveKey *kp)
{
    const WaveKey key = *kp;
    const double Hs = key.Hs, Tp = key.Tp, gamma = key.gamma, lo = key.lo, hi = key.hi;
    const double beta = key.beta;
    const int n = key.n, seed = key.seed;
    if (m->have_key && memcmp(&key, &m->key, sizeof key) == 0)
        return 1;
    free_waves(c, m);
    m->cos_b = cos(beta);
    m->sin_b = sin(beta);
    if (Hs != 0.0) {
        size_t nn = (size_t)n;
        /* first the normalisation's integrand, then the five arrays of the sinusoids */
        size_t cells = 5 * nn > NORM_POINTS ? 5 * nn : NORM_POINTS;
        double *buf = fmu_calloc(c, cells, sizeof(double));
        if (buf == NULL) {
            fmu_log(c, fmi2Error, "Environment: out of memory for n_waves = %d", n);
            return 0;
        }
        double A = jonswap_normalisation(gamma, buf);
        m->omega = buf;
        m->k = buf + nn;
        m->a = buf + 2 * nn;
        m->phase = buf + 3 * nn;
        m->w2a = buf + 4 * nn;
        m->n = n;
        double wp = 2.0 * PI / Tp;
        double w_lo = lo * wp, w_hi = hi * wp;
        double dw = (w_hi - w_lo) / n;
        Rng rng;
        const uint32_t words[2] = {(uint32_t)seed, 1u};
        rng_seed_words(&rng, words, 2);
        for (int j = 0; j < n; j++)
            m->omega[j] = w_lo + ((double)j + rng_random(&rng)) * dw;
        for (int j = 0; j < n; j++)
            m->phase[j] = 2.0 * PI * rng_random(&rng);
        double scale = pow(Hs, 2.0) * A; /* Hs^2 A */
        for (int j = 0; j < n; j++) {
            double w = m->omega[j];
            double S = scale * jonswap_shape(w, Tp, gamma);
            m->a[j] = sqrt(2.0 * S * dw);
            m->k[j] = (w * w) / G;
            m->w2a[j] = (w * w) * m->a[j];
        }
    }
    m->key = key;
    m->have_key = 1;
    return 1;
}

/* Check the parameters and set up everything they determine (not the random state): the
 * core's _configure.  0 on a bad parameter (logged). */
static int configure(Instance *c, Env *m, const double *p, const int *pint)
{
    /* the rules of auvcosim/model/rules.py, generated (checks.c) */
    if (!model_check_parameters(c, p, pint, c->string))
        return 0;
    for (int i = 0; i < 3; i++) {
        m->vc_mean[i] = p[VR_VC_MEAN[i]];
        m->Mw[i] = p[VR_MW[i]];
    }
    m->sigma = p[VR_current_sigma];
    m->tau = p[VR_current_tau];
    int seed = pint[VR_seed], n = pint[VR_n_waves];
    double Hs = p[VR_Hs], Tp = p[VR_Tp], gamma = p[VR_gamma];
    double lo = p[VR_wave_band_min], hi = p[VR_wave_band_max], beta = p[VR_wave_direction];

    WaveKey key = {Hs, Tp, gamma, lo, hi, beta, n, seed};
    return draw_waves(c, m, &key);
}

/* The core's _reset_state: v_c(t0) = m + sigma xi_0 from default_rng([seed, 2]). */
static void reset_state(Instance *c, Env *m)
{
    const uint32_t words[2] = {(uint32_t)c->integer[VR_seed], 2u};
    rng_seed_words(&m->s.rng, words, 2);
    for (int i = 0; i < 3; i++)
        m->s.vc[i] = m->vc_mean[i] + m->sigma * rng_standard_normal(&m->s.rng);
    m->s.configured = 1;
}

/* Outputs at time t from the state and the inputs x, y, z. */
static void outputs_at(Instance *c, const Env *m, double t)
{
    double *v = c->real;
    double x = v[VR_x], y = v[VR_y], z = v[VR_z];
    double a_h = 0.0, a_v = 0.0, zeta = 0.0;
    if (m->n > 0) {
        double X = x * m->cos_b + y * m->sin_b;
        double zc = 0.0 > z ? 0.0 : z; /* Python's max(z, 0.0) */
        double sh = 0.0, sv = 0.0, se = 0.0;
        for (int j = 0; j < m->n; j++) {
            double th = m->omega[j] * t - m->k[j] * X + m->phase[j];
            double amp = m->w2a[j] * exp(-m->k[j] * zc);
            double cj = cos(th);
            sh += amp * sin(th);
            sv += amp * cj;
            se += m->a[j] * cj;
        }
        a_h = -sh;
        a_v = sv;
        zeta = se;
    }
    for (int i = 0; i < 3; i++)
        v[VR_VC[i]] = m->s.vc[i];
    v[VR_TEx] = m->Mw[0] * m->cos_b * a_h;
    v[VR_TEy] = m->Mw[1] * m->sin_b * a_h;
    v[VR_TEz] = m->Mw[2] * a_v;
    v[VR_TEpsi] = 0.0;
    v[VR_zeta] = zeta;
}

fmi2Status model_exit_initialization(Instance *c)
{
    Env *m = c->model;
    if (!configure(c, m, c->real, c->integer))
        return fmi2Error;
    memcpy(m->s.par_real, c->real, sizeof m->s.par_real);
    memcpy(m->s.par_int, c->integer, sizeof m->s.par_int);
    reset_state(c, m);
    outputs_at(c, m, c->time);
    return fmi2OK;
}

void model_outputs(Instance *c)
{
    Env *m = c->model;
    if (m != NULL && m->s.configured)
        outputs_at(c, m, c->time);
}

fmi2Status model_do_step(Instance *c, double h)
{
    Env *m = c->model;
    /* what the step commits: the outputs at t (the layer has brought them up to date with
     * the inputs before this call) must be finite, as in the pythonfmu FMU */
    for (int i = 0; i < 8; i++)
        if (!isfinite(c->real[VR_OUT[i]])) {
            char b[32];
            fmu_log(c, fmi2Discard,
                    "Environment: non-finite %s at t = %s; the step would "
                    "commit a non-finite state (step rejected)",
                    NAME(VR_OUT[i]), fmu_repr(b, c->time));
            return fmi2Discard;
        }
    /* v_c(t + h) = m + phi (v_c - m) + sigma sqrt(1 - phi^2) xi */
    double phi = exp(-h / m->tau);
    double g = m->sigma * sqrt(1.0 - phi * phi);
    for (int i = 0; i < 3; i++) {
        double xi = rng_standard_normal(&m->s.rng);
        m->s.vc[i] = m->vc_mean[i] + phi * (m->s.vc[i] - m->vc_mean[i]) + g * xi;
    }
    outputs_at(c, m, c->time + h);
    return fmi2OK;
}

size_t model_state_size(const Instance *c)
{
    (void)c;
    return sizeof(EnvState);
}

void model_state_save(const Instance *c, unsigned char *buf)
{
    const Env *m = c->model;
    memcpy(buf, &m->s, sizeof(EnvState));
}

fmi2Status model_state_load(Instance *c, const unsigned char *buf, size_t size, int stepping)
{
    Env *m = c->model;
    EnvState s;
    if (size != sizeof(EnvState)) {
        fmu_log(c, fmi2Error, "Environment: FMU state of %zu bytes rejected (expected %zu)", size,
                sizeof(EnvState));
        return fmi2Error;
    }
    memcpy(&s, buf, sizeof s);
    if ((s.configured & ~1) || (stepping && !s.configured) || (s.rng.has_uint32 & ~1)) {
        fmu_log(c, fmi2Error,
                "Environment: FMU state rejected (configured = %d in a state %s "
                "initialization)",
                s.configured, stepping ? "after" : "before");
        return fmi2Error;
    }
    /* the waves follow from the parameters of the state (the layer restores the variable
     * values, outputs included, after this call) */
    if (s.configured && !configure(c, m, s.par_real, s.par_int))
        return fmi2Error;
    m->s = s;
    return fmi2OK;
}

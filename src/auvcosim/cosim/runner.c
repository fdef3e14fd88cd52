/* The compiled plan runner: replays the exchange plan of auvcosim.cosim.algorithm over FMI 2.0
 * units whose functions fmpy has already loaded (see auvcosim/cosim/runner.py).
 *
 * The plan is flat: every operation is four int32 (opcode, unit, a, b); a plan is a run of
 * operations; for each point k the caller gives the plan of the steps from k - 1 and the plan
 * of the exchange at k (ExchangePlanner works them out, once per phase).  The operations are
 * those of the Python loop, in its order, with its arithmetic:
 *
 *   STEP unit h       fmi2DoStep(t, h) with t = t0 + (k - 1) h_base (a Model Exchange unit:
 *                     RK4 over fmi2SetTime, fmi2SetContinuousStates, fmi2GetDerivatives in the
 *                     stage order of cosim/me.py)
 *   READ unit col     the unit's outputs (fmi2GetReal, then fmi2GetInteger, fmi2GetBoolean)
 *                     into columns col + position of this point's row
 *   SET  unit off n   fmi2SetReal of n inputs (value references set_vr[off..]) from columns
 *                     set_col[off..] of this point's row
 *   HOLD start stop   columns start..stop-1 copied from the previous row
 *
 * Every call is announced on the beacon before it is made (slot 1: 8 * unit + call, slot 2:
 * the step's start time) and slot 0 gets k when point k is complete, as the Python loop does,
 * so a supervising process names the unit, the call and the time of a crash or a hang.  A
 * status above fmi2Warning stops the replay; the caller raises the Python loop's error.
 *
 * Compiled without floating-point contraction (-ffp-contract=off): every product and sum is
 * rounded as numpy rounds it, so the rows equal the Python loop's bit for bit.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef int (*SetRealFn)(void *, const unsigned *, size_t, const double *);
typedef int (*GetRealFn)(void *, const unsigned *, size_t, double *);
typedef int (*GetIntFn)(void *, const unsigned *, size_t, int *);
typedef int (*DoStepFn)(void *, double, double, int);
typedef int (*SetTimeFn)(void *, double);
typedef int (*SetStatesFn)(void *, const double *, size_t);
typedef int (*GetDerivativesFn)(void *, double *, size_t);

enum { OP_STEP = 0, OP_READ = 1, OP_SET = 2, OP_HOLD = 3 };
/* the calls a failure names (runner.py: CALLS) */
enum {
    CALL_DO_STEP = 0, CALL_GET_REAL, CALL_GET_INTEGER, CALL_GET_BOOLEAN, CALL_SET_REAL,
    CALL_SET_TIME, CALL_SET_STATES, CALL_GET_DERIVATIVES
};
/* beacon: the call codes of auvcosim.cosim.sink.CALLS */
enum { BEACON_SET = 2, BEACON_GET = 3, BEACON_STEP = 4 };
#define OK_OR_WARNING 1

typedef struct {
    void *component;
    SetRealFn set_real;
    GetRealFn get_real;
    GetIntFn get_integer;
    GetIntFn get_boolean;
    DoStepFn do_step;
    SetTimeFn set_time;
    SetStatesFn set_states;
    GetDerivativesFn get_derivatives;
    double code; /* 8 * unit index, as on the beacon */
    int32_t n_real, n_int, n_bool;
    const unsigned *real_vr;
    const int32_t *real_pos;
    const unsigned *int_vr;
    const int32_t *int_pos;
    const unsigned *bool_vr;
    const int32_t *bool_pos;
    double *real_buf; /* n_real */
    int *int_buf;     /* max(n_int, n_bool) */
    /* Model Exchange (me != 0): fixed-step RK4, n_sub equal substeps per step */
    int32_t me, nx, n_sub;
    double *xs;   /* the states, nx */
    double *work; /* 6 nx: k1 k2 k3 k4, the stage state, the states being handed in */
    double held_t; /* the time the FMU holds */
    int32_t held_xs; /* 1 if the FMU holds xs (not a stage state) */
    double time;     /* the unit's time after its last step */
} Unit;

typedef struct {
    int32_t n_units;
    Unit *units;
    const int32_t *ops; /* 4 int32 per operation */
    const int32_t *plan_first; /* per plan: index of its first operation */
    const int32_t *plan_count; /* per plan: number of operations */
    const double *step_h;
    const unsigned *set_vr;
    const int32_t *set_col;
    double *set_buf;
    int32_t n_cols;
    double start, base_step;
    volatile double *beacon;
} Plan;

typedef struct {
    int32_t failed; /* 1: a call returned above fmi2Warning */
    int32_t unit;
    int32_t call;
    int32_t status;
    int32_t stepping; /* 1: in the steps from k - 1; 0: in the exchange at k */
    int32_t pad;
    int64_t k;     /* the point being computed */
    double call_t; /* Model Exchange: the time of the failed call */
} Outcome;

static int fail(Outcome *out, int32_t unit, int32_t call, int status, double t) {
    out->failed = 1;
    out->unit = unit;
    out->call = call;
    out->status = status;
    out->call_t = t;
    return status;
}

/* ------------------------------------------------------------------ Model Exchange (RK4) */

/* time and states into the FMU (me.py: MeUnit._put) */
static int me_put(Unit *u, int32_t ui, double t, const double *x, int32_t is_xs, Outcome *out) {
    int s = u->set_time(u->component, t);
    if (s > OK_OR_WARNING) return fail(out, ui, CALL_SET_TIME, s, t);
    double *in = u->work + 5 * u->nx;
    memcpy(in, x, (size_t)u->nx * sizeof(double));
    s = u->set_states(u->component, in, (size_t)u->nx);
    if (s > OK_OR_WARNING) return fail(out, ui, CALL_SET_STATES, s, t);
    u->held_t = t;
    u->held_xs = is_xs;
    return 0;
}

/* the derivatives at (t, x) into k (me.py: MeUnit._derivatives) */
static int me_derivatives(Unit *u, int32_t ui, double t, const double *x, int32_t is_xs,
                          double *k, Outcome *out) {
    if (!(is_xs && u->held_xs) || u->held_t != t) {
        if (me_put(u, ui, t, x, is_xs, out)) return 1;
    }
    int s = u->get_derivatives(u->component, k, (size_t)u->nx);
    if (s > OK_OR_WARNING) return fail(out, ui, CALL_GET_DERIVATIVES, s, t);
    return 0;
}

/* one classical RK4 step from (t, xs) into xs (me.py: MeUnit._rk4, same operations) */
static int me_rk4(Unit *u, int32_t ui, double t, double dt, Outcome *out) {
    const int32_t nx = u->nx;
    double *k1 = u->work, *k2 = k1 + nx, *k3 = k2 + nx, *k4 = k3 + nx, *xt = k4 + nx;
    double *x = u->xs;
    const double h2 = 0.5 * dt, h6 = dt / 6.0;
    if (me_derivatives(u, ui, t, x, 1, k1, out)) return 1;
    for (int32_t i = 0; i < nx; i++) xt[i] = x[i] + h2 * k1[i];
    if (me_derivatives(u, ui, t + h2, xt, 0, k2, out)) return 1;
    for (int32_t i = 0; i < nx; i++) xt[i] = x[i] + h2 * k2[i];
    if (me_derivatives(u, ui, t + h2, xt, 0, k3, out)) return 1;
    for (int32_t i = 0; i < nx; i++) xt[i] = x[i] + dt * k3[i];
    if (me_derivatives(u, ui, t + dt, xt, 0, k4, out)) return 1;
    for (int32_t i = 0; i < nx; i++) x[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    u->held_xs = 0; /* xs is a new state: the FMU holds the old one */
    return 0;
}

/* a step from t to t + h without events (me.py: MeUnit.do_step, _integrate_rk4) */
static int me_step(Unit *u, int32_t ui, double t, double h, Outcome *out) {
    const double end = t + h;
    const int32_t n = u->n_sub;
    const double dt = h / n;
    for (int32_t i = 0; i < n; i++) {
        double t_i = t + (double)i * dt;
        double t_next = i == n - 1 ? end : t + (double)(i + 1) * dt;
        if (me_rk4(u, ui, t_i, dt, out)) return 1;
        if (me_put(u, ui, t_next, u->xs, 1, out)) return 1;
    }
    if (u->held_t != end || !u->held_xs) {
        if (me_put(u, ui, end, u->xs, 1, out)) return 1;
    }
    u->time = end;
    return 0;
}

/* ------------------------------------------------------------------ the operations */

static int read_outputs(Unit *u, int32_t ui, double *row) {
    (void)ui;
    int s;
    if (u->n_real) {
        s = u->get_real(u->component, u->real_vr, (size_t)u->n_real, u->real_buf);
        if (s > OK_OR_WARNING) return CALL_GET_REAL * 16 + s;
        for (int32_t i = 0; i < u->n_real; i++) row[u->real_pos[i]] = u->real_buf[i];
    }
    if (u->n_int) {
        s = u->get_integer(u->component, u->int_vr, (size_t)u->n_int, u->int_buf);
        if (s > OK_OR_WARNING) return CALL_GET_INTEGER * 16 + s;
        for (int32_t i = 0; i < u->n_int; i++) row[u->int_pos[i]] = (double)u->int_buf[i];
    }
    if (u->n_bool) {
        s = u->get_boolean(u->component, u->bool_vr, (size_t)u->n_bool, u->int_buf);
        if (s > OK_OR_WARNING) return CALL_GET_BOOLEAN * 16 + s;
        for (int32_t i = 0; i < u->n_bool; i++) row[u->bool_pos[i]] = (double)u->int_buf[i];
    }
    return 0;
}

static int steps(const Plan *p, int32_t plan, int64_t k, Outcome *out) {
    const int32_t *op = p->ops + 4 * (int64_t)p->plan_first[plan];
    const double t = p->start + (double)(k - 1) * p->base_step;
    volatile double *beacon = p->beacon;
    for (int32_t j = 0; j < p->plan_count[plan]; j++, op += 4) {
        const int32_t ui = op[1];
        Unit *u = p->units + ui;
        const double h = p->step_h[op[2]];
        beacon[1] = u->code + BEACON_STEP;
        beacon[2] = t;
        if (u->me) {
            if (me_step(u, ui, t, h, out)) return 1;
            continue;
        }
        int s = u->do_step(u->component, t, h, 1);
        if (s > OK_OR_WARNING) return fail(out, ui, CALL_DO_STEP, s, t);
        u->time = t + h;
    }
    return 0;
}

static int exchange(const Plan *p, int32_t plan, double *row, const double *previous,
                    Outcome *out) {
    const int32_t *op = p->ops + 4 * (int64_t)p->plan_first[plan];
    volatile double *beacon = p->beacon;
    for (int32_t j = 0; j < p->plan_count[plan]; j++, op += 4) {
        const int32_t ui = op[1];
        Unit *u = p->units + ui;
        switch (op[0]) {
        case OP_HOLD:
            memcpy(row + op[2], previous + op[2], (size_t)(op[3] - op[2]) * sizeof(double));
            break;
        case OP_READ: {
            beacon[1] = u->code + BEACON_GET;
            int r = read_outputs(u, ui, row + op[2]);
            if (r) return fail(out, ui, r / 16, r % 16, 0.0);
            break;
        }
        case OP_SET: {
            const int32_t n = op[3];
            const int32_t *col = p->set_col + op[2];
            for (int32_t i = 0; i < n; i++) p->set_buf[i] = row[col[i]];
            beacon[1] = u->code + BEACON_SET;
            int s = u->set_real(u->component, p->set_vr + op[2], (size_t)n, p->set_buf);
            if (s > OK_OR_WARNING) return fail(out, ui, CALL_SET_REAL, s, 0.0);
            break;
        }
        default:
            return fail(out, ui, -1, 4, 0.0);
        }
    }
    return 0;
}

/* Points k_first..k_last: the steps from k - 1 (plan step_plan[k - k_first]), then the exchange
 * at k (plan exchange_plan[k - k_first]) into rows[k - k_first], the previous row being
 * `previous` for k_first and rows[k - 1 - k_first] after it.  Returns the last complete
 * point (k_first - 1 if none); out->failed says whether a call failed at out->k. */
int64_t auvcosim_replay(const Plan *p, int64_t k_first, int64_t k_last, double *rows,
                        const double *previous, const int32_t *step_plan,
                        const int32_t *exchange_plan, Outcome *out) {
    volatile double *beacon = p->beacon;
    out->failed = 0;
    for (int64_t k = k_first; k <= k_last; k++) {
        const int64_t i = k - k_first;
        double *row = rows + i * p->n_cols;
        out->k = k;
        out->stepping = 1;
        if (steps(p, step_plan[i], k, out)) return k - 1;
        out->stepping = 0;
        if (exchange(p, exchange_plan[i], row, i ? row - p->n_cols : previous, out))
            return k - 1;
        beacon[0] = (double)k;
    }
    return k_last;
}

/* ------------------------------------------------------------------ shortest digits (Ryu) */

/* The shortest decimal that reads back as the same double, the closest of them (Ulf Adams,
 * "Ryu: fast float-to-string conversion", PLDI 2018; written here from the paper's d2d): the
 * digits Python's repr prints (dtoa mode 0).  The tables of 5^i (125 bits, in two uint64) are
 * computed by the caller with exact integers (runner.py: ryu_tables). */
#define RYU_POW5_INV_BITCOUNT 125
#define RYU_POW5_BITCOUNT 125

typedef unsigned __int128 u128;

static const uint64_t *ryu_pow5_inv; /* 342 x 2 */
static const uint64_t *ryu_pow5;     /* 326 x 2 */

void auvcosim_ryu_tables(const uint64_t *pow5_inv, const uint64_t *pow5) {
    ryu_pow5_inv = pow5_inv;
    ryu_pow5 = pow5;
}

static int32_t pow5bits(int32_t e) { return (int32_t)(((uint32_t)e * 1217359u) >> 19) + 1; }
static uint32_t log10_pow2(int32_t e) { return ((uint32_t)e * 78913u) >> 18; }
static uint32_t log10_pow5(int32_t e) { return ((uint32_t)e * 732923u) >> 20; }

static uint32_t pow5_factor(uint64_t v) {
    uint32_t count = 0;
    while (v % 5 == 0) {
        v /= 5;
        count++;
    }
    return count;
}

static int multiple_of_pow5(uint64_t v, uint32_t p) { return pow5_factor(v) >= p; }
static int multiple_of_pow2(uint64_t v, uint32_t p) { return (v & ((1ull << p) - 1)) == 0; }

static uint64_t mul_shift(uint64_t m, const uint64_t *mul, int32_t j) {
    u128 b0 = (u128)m * mul[0];
    u128 b2 = (u128)m * mul[1];
    return (uint64_t)(((b0 >> 64) + b2) >> (j - 64));
}

/* digits (no trailing zeros) and exponent: value = digits * 10^exponent */
static void ryu_d2d(uint64_t mantissa, uint32_t exponent, uint64_t *digits, int32_t *exp10) {
    int32_t e2;
    uint64_t m2;
    if (exponent == 0) {
        e2 = 1 - 1023 - 52 - 2;
        m2 = mantissa;
    } else {
        e2 = (int32_t)exponent - 1023 - 52 - 2;
        m2 = (1ull << 52) | mantissa;
    }
    const int even = (m2 & 1) == 0, accept = even;
    const uint64_t mv = 4 * m2;
    const uint32_t mm_shift = mantissa != 0 || exponent <= 1;
    uint64_t vr, vp, vm;
    int32_t e10;
    int vm_tz = 0, vr_tz = 0;
    if (e2 >= 0) {
        const uint32_t q = log10_pow2(e2) - (e2 > 3);
        e10 = (int32_t)q;
        const int32_t k = RYU_POW5_INV_BITCOUNT + pow5bits((int32_t)q) - 1;
        const int32_t i = -e2 + (int32_t)q + k;
        const uint64_t *mul = ryu_pow5_inv + 2 * q;
        vr = mul_shift(4 * m2, mul, i);
        vp = mul_shift(4 * m2 + 2, mul, i);
        vm = mul_shift(4 * m2 - 1 - mm_shift, mul, i);
        if (q <= 21) {
            if (mv % 5 == 0) vr_tz = multiple_of_pow5(mv, q);
            else if (accept) vm_tz = multiple_of_pow5(mv - 1 - mm_shift, q);
            else vp -= (uint64_t)multiple_of_pow5(mv + 2, q);
        }
    } else {
        const uint32_t q = log10_pow5(-e2) - (-e2 > 1);
        e10 = (int32_t)q + e2;
        const int32_t i = -e2 - (int32_t)q;
        const int32_t k = pow5bits(i) - RYU_POW5_BITCOUNT;
        const int32_t j = (int32_t)q - k;
        const uint64_t *mul = ryu_pow5 + 2 * i;
        vr = mul_shift(4 * m2, mul, j);
        vp = mul_shift(4 * m2 + 2, mul, j);
        vm = mul_shift(4 * m2 - 1 - mm_shift, mul, j);
        if (q <= 1) {
            vr_tz = 1;
            if (accept) vm_tz = mm_shift == 1;
            else --vp;
        } else if (q < 63) {
            vr_tz = multiple_of_pow2(mv, q);
        }
    }
    int32_t removed = 0;
    uint8_t last = 0;
    uint64_t output;
    if (vm_tz || vr_tz) {
        while (vp / 10 > vm / 10) {
            vm_tz &= vm % 10 == 0;
            vr_tz &= last == 0;
            last = (uint8_t)(vr % 10);
            vr /= 10;
            vp /= 10;
            vm /= 10;
            removed++;
        }
        if (vm_tz) {
            while (vm % 10 == 0) {
                vr_tz &= last == 0;
                last = (uint8_t)(vr % 10);
                vr /= 10;
                vp /= 10;
                vm /= 10;
                removed++;
            }
        }
        if (vr_tz && last == 5 && vr % 2 == 0) last = 4; /* an exact tie: to even */
        output = vr + ((vr == vm && (!accept || !vm_tz)) || last >= 5);
    } else {
        int round_up = 0;
        if (vp / 100 > vm / 100) {
            round_up = vr % 100 >= 50;
            vr /= 100;
            vp /= 100;
            vm /= 100;
            removed += 2;
        }
        while (vp / 10 > vm / 10) {
            round_up = vr % 10 >= 5;
            vr /= 10;
            vp /= 10;
            vm /= 10;
            removed++;
        }
        output = vr + (vr == vm || round_up);
    }
    int32_t exp = e10 + removed;
    while (output >= 10 && output % 10 == 0) {
        output /= 10;
        exp++;
    }
    *digits = output;
    *exp10 = exp;
}

/* x as Python's repr writes it, into out (at least 25 bytes); returns the length */
static int repr_double(double x, char *out) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    const int sign = (int)(bits >> 63);
    const uint64_t mantissa = bits & ((1ull << 52) - 1);
    const uint32_t exponent = (uint32_t)((bits >> 52) & 0x7ff);
    char *p = out;
    if (exponent == 0x7ff) {
        if (mantissa) { /* repr never signs a nan */
            memcpy(out, "nan", 3);
            return 3;
        }
        if (sign) *p++ = '-';
        memcpy(p, "inf", 3);
        return (int)(p - out) + 3;
    }
    if (sign) *p++ = '-';
    if (exponent == 0 && mantissa == 0) {
        memcpy(p, "0.0", 3);
        return (int)(p - out) + 3;
    }
    uint64_t digits;
    int32_t e10;
    ryu_d2d(mantissa, exponent, &digits, &e10);
    char d[24];
    int n = 0;
    for (uint64_t v = digits; v; v /= 10) d[n++] = (char)('0' + v % 10);
    for (int i = 0; i < n / 2; i++) { /* most significant first */
        char t = d[i];
        d[i] = d[n - 1 - i];
        d[n - 1 - i] = t;
    }
    const int decpt = n + e10;
    if (decpt <= -4 || decpt > 16) { /* d.ddde+XX */
        *p++ = d[0];
        if (n > 1) {
            *p++ = '.';
            memcpy(p, d + 1, (size_t)(n - 1));
            p += n - 1;
        }
        int e = decpt - 1;
        *p++ = 'e';
        *p++ = e < 0 ? '-' : '+';
        if (e < 0) e = -e;
        if (e >= 100) *p++ = (char)('0' + e / 100);
        *p++ = (char)('0' + e / 10 % 10);
        *p++ = (char)('0' + e % 10);
    } else if (decpt <= 0) { /* 0.000ddd */
        *p++ = '0';
        *p++ = '.';
        for (int i = 0; i < -decpt; i++) *p++ = '0';
        memcpy(p, d, (size_t)n);
        p += n;
    } else if (decpt >= n) { /* ddd000.0 */
        memcpy(p, d, (size_t)n);
        p += n;
        for (int i = n; i < decpt; i++) *p++ = '0';
        *p++ = '.';
        *p++ = '0';
    } else { /* ddd.ddd */
        memcpy(p, d, (size_t)decpt);
        p += decpt;
        *p++ = '.';
        memcpy(p, d + decpt, (size_t)(n - decpt));
        p += n - decpt;
    }
    return (int)(p - out);
}

/* v as Python's repr(int(v)) writes it (v finite, |v| < 2^63): truncated toward zero. */
static int repr_integer(double v, char *out) {
    const long long i = (long long)v;
    unsigned long long u = i < 0 ? 0ULL - (unsigned long long)i : (unsigned long long)i;
    char d[24];
    int n = 0, k = 0;
    do {
        d[n++] = (char)('0' + u % 10);
        u /= 10;
    } while (u);
    if (i < 0) out[k++] = '-';
    while (n) out[k++] = d[--n];
    return k;
}

/* The CSV text of n_rows x n_cols doubles into out (capacity cap): each value as Python's
 * repr writes it, separated by commas, each row ending in \r\n; a column whose whole[c] is
 * set (an Integer or Boolean output) as repr(int(value)), a NaN there as nan.  Returns the
 * number of bytes, or -1 if out is too small (-2: the tables are not set). */
int64_t auvcosim_format_csv(const double *rows, int64_t n_rows, int32_t n_cols,
                            const unsigned char *whole, char *out, int64_t cap) {
    int64_t n = 0;
    if (ryu_pow5 == NULL) return -2;
    for (int64_t r = 0; r < n_rows; r++) {
        const double *row = rows + r * n_cols;
        if (n + (int64_t)n_cols * 26 + 2 > cap) return -1;
        for (int32_t c = 0; c < n_cols; c++) {
            const double v = row[c];
            const int integer = whole[c] && v == v && v > -9.2e18 && v < 9.2e18;
            n += integer ? repr_integer(v, out + n) : repr_double(v, out + n);
            out[n++] = c + 1 < n_cols ? ',' : '\r';
        }
        out[n++] = '\n';
    }
    return n;
}

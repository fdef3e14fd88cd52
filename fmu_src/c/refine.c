/* One refinement of one unit of the UnfalsifiedSupervisor's bank: the C twin of
 * auvcosim/model/refine.py (the worst candidates redrawn around the best, normals of
 * default_rng([seed, k, unit]) reflected into the bounds), with numpy's summation order and
 * remainder. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "supervisor_internal.h"
#include "random.h"

/* numpy's pairwise summation (pairwise_sum_DOUBLE) of x[0], x[s], ..., n terms */
static double pairwise_sum(const double *x, size_t n, size_t s)
{
    if (n < 8) {
        double res = 0.0;
        for (size_t i = 0; i < n; i++)
            res += x[i * s];
        return res;
    } else if (n <= 128) {
        double r[8], res;
        size_t i;
        for (int j = 0; j < 8; j++)
            r[j] = x[j * s];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += x[(i + j) * s];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += x[i * s];
        return res;
    } else {
        size_t n2 = n / 2;
        n2 -= n2 % 8;
        return pairwise_sum(x, n2, s) + pairwise_sum(x + n2 * s, n - n2, s);
    }
}

/* numpy's remainder (npy_divmod's modulus: the sign of the divisor) */
static double np_mod(double a, double b)
{
    double mod = fmod(a, b);
    if (b == 0.0)
        return mod;
    if (mod != 0.0) {
        if ((b < 0) != (mod < 0))
            mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

static double clip(double x, double lo, double hi)
{
    /* np.clip: minimum(maximum(x, lo), hi) (nan stays nan) */
    double y = (x >= lo || x != x) ? x : lo;
    return (y <= hi || y != y) ? y : hi;
}

static int worst_first(const void *pa, const void *pb)
{
    const Ranked *a = pa, *b = pb;
    if (a->cost > b->cost)
        return -1;
    if (a->cost < b->cost)
        return 1;
    return a->index > b->index ? -1 : a->index < b->index ? 1 : 0;
}

/* The bank's spread about the best (base): sqrt(mean((theta - theta_best)^2)) per column of
 * cols (k of them), summed as refine_unit says (pairwise); column: scratch for n. */
static void spread_about(const double *bank, size_t n, const int *cols, int k, const double *base,
                         int pairwise, double *column, double *spread)
{
    for (int p = 0; p < k; p++) {
        double s = 0.0;
        if (pairwise) {
            for (size_t i = 0; i < n; i++) {
                double dlt = bank[i * N_PAR + (size_t)cols[p]] - base[p];
                column[i] = dlt * dlt;
            }
            s = 0.0 + pairwise_sum(column, n, 1);
        } else {
            for (size_t i = 0; i < n; i++) {
                double dlt = bank[i * N_PAR + (size_t)cols[p]] - base[p];
                s = i ? s + dlt * dlt : dlt * dlt;
            }
        }
        spread[p] = sqrt(s / (double)n);
    }
}

/* np.min of the costs of the first count rows of order (nan propagates) */
static double min_cost(const double *J, const Ranked *order, size_t count)
{
    double j_q = J[order[0].index];
    for (size_t r = 1; r < count; r++) {
        double v = J[order[r].index];
        if (v != v || j_q != j_q)
            j_q = NAN;
        else if (v < j_q)
            j_q = v;
    }
    return j_q;
}

/* refine.refine of one unit: the k columns cols[] of the bank (n x 8, row major) with costs J
 * (n), keep (a row never replaced, or -1), the bounds lo, hi (of those columns), draws from
 * default_rng([seed, number, unit]).  pairwise: the bank's spread is summed as numpy sums a
 * column that is contiguous (the per-DOF pairs: numpy's bank[:, cols] is column major),
 * else row after row.  order, column: scratch for n. */
void refine_unit(Sup *m, double *bank, const double *J, int keep, const int *cols, int k,
                 const double *lo, const double *hi, unsigned unit, int pairwise, Ranked *order,
                 double *column)
{
    const Fixed *f = &m->f;
    size_t n = (size_t)f->n, best = argmin(J, n), n_protected = 1, count, replaced = 0;
    double j_best = J[best], j_q, shrink, spread[N_PAR], sigma[N_PAR], base[N_PAR];
    Rng rng;
    uint32_t words[3];
    if (keep >= 0 && (size_t)keep != best)
        n_protected = 2;
    count = (size_t)floor(f->refine_fraction * (double)n);
    if (count > n - n_protected)
        count = n - n_protected;
    if (count == 0 || n <= n_protected)
        return;
    for (size_t i = 0; i < n; i++) {
        order[i].cost = J[i];
        order[i].index = i;
    }
    qsort(order, n, sizeof(Ranked), worst_first);
    for (int p = 0; p < k; p++)
        base[p] = bank[best * N_PAR + (size_t)cols[p]];
    spread_about(bank, n, cols, k, base, pairwise, column, spread);
    for (size_t r = 0; r < n && replaced < count; r++) {
        size_t i = order[r].index;
        if (i == best || (keep >= 0 && i == (size_t)keep))
            continue;
        order[replaced++].index = i; /* the replaced rows, in order (r >= replaced) */
    }
    j_q = min_cost(J, order, count);
    shrink = (j_q > 0 && isfinite(j_q)) ? sqrt(j_best / j_q) : 1.0;
    if (!(shrink < 1.0) && shrink == shrink)
        shrink = 1.0; /* min(shrink, 1.0) */
    for (int p = 0; p < k; p++) {
        double width = hi[p] - lo[p];
        sigma[p] = clip(shrink * spread[p], 1e-9 * width, 0.5 * width);
    }
    words[0] = (uint32_t)f->seed;
    words[1] = (uint32_t)f->n_refinements;
    words[2] = unit;
    rng_seed_words(&rng, words, 3);
    for (size_t r = 0; r < count; r++) {
        size_t i = order[r].index;
        for (int p = 0; p < k; p++) {
            double z = rng_standard_normal(&rng);
            double theta = base[p] + sigma[p] * z;
            double w = hi[p] - lo[p], out;
            if (w > 0) {
                double rm = np_mod(theta - lo[p], 2.0 * w);
                out = lo[p] + w - fabs(rm - w);
            } else {
                out = lo[p];
            }
            bank[i * N_PAR + (size_t)cols[p]] = clip(out, lo[p], hi[p]);
        }
    }
}

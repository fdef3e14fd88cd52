/* numpy's default_rng, bit for bit: PCG64 seeded through SeedSequence, Generator.random()
 * and Generator.standard_normal() (the ziggurat of numpy's distributions.c).  No globals: a
 * generator is a value the caller owns (and an FMU state saves it as bytes). */
#ifndef AUVCOSIM_RANDOM_H
#define AUVCOSIM_RANDOM_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    uint64_t state_hi, state_lo; /* 128-bit LCG state */
    uint64_t inc_hi, inc_lo;     /* 128-bit increment (odd) */
    int has_uint32;              /* numpy's buffered half of a 64-bit draw */
    uint32_t uinteger;
} Rng;

/* np.random.default_rng(entropy) for entropy = [w0, w1, ...] (each 0 <= w < 2^32, e.g. a
 * non-negative seed that fits 32 bits, or [seed, k, d]); numpy splits a larger integer into
 * 32-bit words, least significant first, and so does rng_seed_u64. */
void rng_seed_words(Rng *rng, const uint32_t *entropy, size_t n);
void rng_seed_u64(Rng *rng, uint64_t seed);
uint64_t rng_next64(Rng *rng);
double rng_random(Rng *rng);          /* Generator.random() */
double rng_standard_normal(Rng *rng); /* Generator.standard_normal() */

#endif

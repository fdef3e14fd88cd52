"""fmu_src/c/random.c against numpy itself, bit for bit: SeedSequence -> PCG64 state,
Generator.random(), Generator.standard_normal() (ziggurat, tail and wedge paths included).

random.c is compiled here with gcc (``-O2 -ffp-contract=off -Wall -Wextra -Werror``) into a
shared library loaded with ctypes, together with a two-function shim that fills arrays (so a
draw costs no ctypes call).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

C_DIR = REPO / "fmu_src" / "c"

SHIM = r"""
#include "random.h"
void fill_random(Rng *g, double *out, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = rng_random(g);
}
void fill_normal(Rng *g, double *out, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = rng_standard_normal(g);
}
/* kinds[i] = 0: random(), 1: standard_normal() */
void fill_mixed(Rng *g, const int *kinds, double *out, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = kinds[i] ? rng_standard_normal(g) : rng_random(g);
}
"""


class Rng(ctypes.Structure):
    _fields_ = [("state_hi", ctypes.c_uint64), ("state_lo", ctypes.c_uint64),
                ("inc_hi", ctypes.c_uint64), ("inc_lo", ctypes.c_uint64),
                ("has_uint32", ctypes.c_int), ("uinteger", ctypes.c_uint32)]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    folder = tmp_path_factory.mktemp("random_c")
    (folder / "shim.c").write_text(SHIM)
    so = folder / "librandom.so"
    proc = subprocess.run(
        ["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-shared",
         "-fPIC", "-I", str(C_DIR), str(C_DIR / "random.c"), str(folder / "shim.c"), "-o",
         str(so), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lib = ctypes.CDLL(str(so))
    P = ctypes.POINTER
    lib.rng_seed_words.argtypes = [P(Rng), P(ctypes.c_uint32), ctypes.c_size_t]
    lib.rng_seed_u64.argtypes = [P(Rng), ctypes.c_uint64]
    lib.rng_next64.argtypes = [P(Rng)]
    lib.rng_next64.restype = ctypes.c_uint64
    for name in ("fill_random", "fill_normal"):
        getattr(lib, name).argtypes = [P(Rng), P(ctypes.c_double), ctypes.c_size_t]
    lib.fill_mixed.argtypes = [P(Rng), P(ctypes.c_int), P(ctypes.c_double), ctypes.c_size_t]
    return lib


def seeded(lib, entropy) -> Rng:
    g = Rng()
    if isinstance(entropy, int):
        lib.rng_seed_u64(ctypes.byref(g), entropy)
    else:
        words = (ctypes.c_uint32 * len(entropy))(*entropy)
        lib.rng_seed_words(ctypes.byref(g), words, len(entropy))
    return g


def draw(lib, g: Rng, n: int, fill: str = "fill_random") -> np.ndarray:
    out = np.empty(n)
    getattr(lib, fill)(ctypes.byref(g), out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), n)
    return out


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool((a.view(np.uint64) == b.view(np.uint64)).all())


def test_seeded_state_is_numpys_pcg64_state(lib):
    """The 128-bit LCG state and increment after seeding equal numpy's, for small, 32-bit,
    large and list seeds (SeedSequence mixing and pcg64_set_seed)."""
    for entropy in (0, 1, 5, 2**32 - 1, 2**32, 2**63 + 12345, 2**64 - 1, [7, 0, 3],
                    [0], [1, 2, 3, 4, 5, 6], [2**32 - 1] * 9):
        g = seeded(lib, entropy)
        ref = np.random.PCG64(entropy).state["state"]
        assert (g.state_hi << 64 | g.state_lo) == ref["state"], entropy
        assert (g.inc_hi << 64 | g.inc_lo) == ref["inc"], entropy
        assert g.has_uint32 == 0


def test_next64_is_numpys_raw_stream(lib):
    g = seeded(lib, 42)
    ref = np.random.PCG64(42).random_raw(500)
    assert [lib.rng_next64(ctypes.byref(g)) for _ in range(500)] == ref.tolist()


@pytest.mark.parametrize("n", [1, 20, 1000])
def test_random_equals_numpy_for_seeds_0_to_200(lib, n):
    for seed in range(201):
        ours = draw(lib, seeded(lib, seed), n)
        assert same_bits(ours, np.random.default_rng(seed).random(n)), seed


def test_random_word_lists(lib):
    """default_rng([seed, k, d]): the entropy lists the refinement draws from."""
    for seed in (0, 1, 2, 3, 4, 77, 2**31):
        for k in range(4):
            for d in range(5):
                ours = draw(lib, seeded(lib, [seed, k, d]), 50)
                assert same_bits(ours, np.random.default_rng([seed, k, d]).random(50)), \
                    (seed, k, d)


def test_random_large_seeds(lib):
    """Seeds of 2^32 and more are two 32-bit words, least significant first (numpy's split)."""
    for seed in (2**32, 2**32 + 1, 2**40 + 5, 2**63, 2**64 - 1):
        assert same_bits(draw(lib, seeded(lib, seed), 100),
                         np.random.default_rng(seed).random(100)), seed
    # and the same as the word list numpy would build
    assert same_bits(draw(lib, seeded(lib, [5, 1]), 30),
                     np.random.default_rng(2**32 + 5).random(30))


def test_standard_normal_including_tail_and_wedges(lib):
    """10^5 normals equal numpy's bit for bit; the draw visits the tail (|x| > r) and the
    rejection wedges (checked on numpy's raw stream: more words used than draws)."""
    n = 100_000
    ours = draw(lib, seeded(lib, 123), n, "fill_normal")
    ref = np.random.default_rng(123).standard_normal(n)
    assert same_bits(ours, ref)
    r = 3.6541528853610088
    assert (np.abs(ref) > r).sum() >= 5  # the tail path (idx 0) was taken
    # the rejection path consumed extra words: after n normals the stream is further than n
    bg = np.random.PCG64(123)
    np.random.Generator(bg).standard_normal(n)
    advanced = np.random.PCG64(123)
    advanced.advance(n)
    assert bg.state["state"]["state"] != advanced.state["state"]["state"]


@pytest.mark.parametrize("seed", [0, 9, 2**33 + 1])
def test_interleaved_random_and_normal(lib, seed):
    kinds = np.random.default_rng(1000 + seed).integers(0, 2, 20_000).astype(np.intc)
    out = np.empty(len(kinds))
    g = seeded(lib, seed)
    lib.fill_mixed(ctypes.byref(g), kinds.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
                   out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), len(kinds))
    rng = np.random.default_rng(seed)
    ref = np.array([rng.standard_normal() if k else rng.random() for k in kinds.tolist()])
    assert same_bits(out, ref)


def test_ziggurat_tables_are_what_the_generator_writes():
    """random.c's tables are the generator's output (numpy's tables, checked against the
    published recurrence to the tolerance the script states)."""
    proc = subprocess.run([sys.executable, str(C_DIR / "gen_ziggurat.py"), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr

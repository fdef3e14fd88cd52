"""Refinement of the bank: the worst candidates redrawn around the best (numpy only).

One refinement of one *unit* (the whole bank rows under joint selection; one DOF's ``(M, D)``
pairs under per-DOF selection), with ``n`` candidates ``theta_i`` (rows of ``params``), their
costs ``J_i`` and the bounds ``[lo, hi]``:

1. ``m = floor(fraction n)`` candidates are replaced: those with the largest costs, never the
   best (``argmin J``, lowest index on ties) nor the candidate in the loop (ties of cost are
   broken towards the higher index).
2. The spread shrinks as the costs separate:
   ``sigma_p = sqrt(J_best / J_q) * s_p``, where ``J_q`` is the smallest cost among those
   replaced and ``s_p = sqrt(mean_i (theta_ip - theta_best,p)^2)`` the bank's spread about the
   best in parameter ``p``; ``sigma_p`` is kept within ``[1e-9, 0.5] (hi_p - lo_p)``. Near a
   minimum the cost excess is quadratic in the distance, so ``sqrt(J_best / J_q)`` estimates how
   much closer to the optimum the best is than the replaced ones: costs that do not discriminate
   (``J_q ~ J_best``) keep the draws wide; a best far below the rest draws close to it.
3. The new candidates are ``theta_best + sigma * z`` with ``z`` standard normal from
   ``numpy.random.default_rng([seed, k, unit])`` (``k``: the refinement's number from 0, ``unit``:
   0 joint, or the DOF 0..3), reflected into the bounds (``lo + w - |((theta - lo) mod 2w) - w|``
   with ``w = hi - lo``: a mirror at each bound, any distance), so they never leave the box and
   the same seed gives the same banks.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SPREAD_LIMITS", "reflect", "refine"]

#: ``sigma`` as fractions of the bound widths: ``(smallest, largest)``.
SPREAD_LIMITS = (1e-9, 0.5)


def reflect(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``theta`` mirrored at the bounds until inside ``[lo, hi]`` (any distance)."""
    w = hi - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.mod(theta - lo, 2.0 * w)
    out: np.ndarray = np.clip(np.where(w > 0, lo + w - np.abs(r - w), lo), lo, hi)
    return out


def refine(params: np.ndarray, costs: np.ndarray, keep: tuple[int, ...], fraction: float,
           lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray]:
    """One refinement (module docstring): ``(new params, replaced row indices)``.

    ``params`` (n, k), ``costs`` (n,), ``keep``: rows never replaced (the candidate in the loop;
    the best is always kept), ``lo``, ``hi`` (k,).
    """
    n = len(params)
    best = int(np.argmin(costs))
    protected = {best, *keep}
    m = min(math.floor(fraction * n), n - len(protected))
    if m <= 0:
        return params, np.zeros(0, dtype=np.intp)
    order = np.lexsort((-np.arange(n), -costs))  # worst first; ties: higher index first
    replaced = np.array([i for i in order.tolist() if i not in protected][:m], dtype=np.intp)
    j_best, j_q = float(costs[best]), float(np.min(costs[replaced]))
    shrink = math.sqrt(j_best / j_q) if j_q > 0 and math.isfinite(j_q) else 1.0
    width = hi - lo
    spread = np.sqrt(np.mean((params - params[best]) ** 2, axis=0))
    sigma = np.clip(min(shrink, 1.0) * spread, SPREAD_LIMITS[0] * width,
                    SPREAD_LIMITS[1] * width)
    new = params.copy()
    new[replaced] = reflect(params[best] + sigma * rng.standard_normal((m, params.shape[1])),
                            lo, hi)
    return new, replaced

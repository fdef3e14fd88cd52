"""The unfalsified supervisor: candidate bank, fictitious references, costs, hysteresis switching.

For every candidate ``i`` with parameters ``(Mh_i, Dh_i)`` the fictitious reference ``r_i`` of the
paper's eq. 20 (with ``r(0) = eta(0)``, ``r_d(0) = eta_d(0)``) is

    r_dd + L1 r_d + L2 r = Mh^-1 (T - Dh |eta_d| eta_d) + L1 eta_d + L2 eta.

Its fictitious error ``e = r - eta`` obeys ``e_dd + L1 e_d + L2 e = w`` with the filtered equation
error ``w = Mh^-1 (T - Dh |eta_d| eta_d) - eta_dd``, zero for a candidate equal to the plant. The
supervisor pairs the force it applied over the last interval with the acceleration measured at
its end (computed by the plant with that force), holds ``w`` over the interval and propagates
``(e, e_d)`` with the exact zero-order-hold discretisation, so the true candidate's fictitious
error is zero (to rounding) at any step size. The cost is the paper's eq. 31,

    J_i(t) = (int |e_i|^2 + alpha int |T|^2) / (int |r_i|^2 + rho),

(trapezoidal integrals; ``T`` is held over each interval), and the candidate in the loop changes
to ``argmin J`` only when ``J_current > (1 + hysteresis) min J`` (Hespanha's hysteresis switching).

A water current ``v_c`` known to the supervisor (inputs ``vc_x vc_y vc_z``, e.g. from an
ADCP; 0 by default, i.e. unknown) replaces ``eta_d`` by ``eta_d - v_c`` in the damping terms of
``w`` and of the force, as in the plant. In ``w`` it is the current read at the interval's start
(the one the plant held over the interval, as it holds every input), in the force the current
now. A current that the plant sees and the supervisor does not adds
``M^-1 D (|eta_d - v_c| (eta_d - v_c) - |eta_d| eta_d)`` to the true candidate's ``w``, as any
unknown disturbance ``T_E`` adds ``-M^-1 T_E``: then no candidate has a zero fictitious error
and the premise holds only approximately.

The bank is filtered as a whole: ``w_i = Mh_i^-1 T - (Mh_i^-1 Dh_i) |eta_d| eta_d - eta_dd`` is
linear in the candidate's coefficients, and so (the filter being linear and shared) is ``e_i``:

    e_i = Mh_i^-1 F[T] - (Mh_i^-1 Dh_i) F[|eta_d| eta_d] - F[eta_dd],

where ``F`` is the error filter applied per DOF. Three filtered 4-vectors serve every candidate;
per step the bank costs one (n, 4) combination and the cost integrals.

Beyond the paper
----------------
Parameters ``selection``, ``forgetting``, ``cost_form``, ``refine_period``, ``refine_fraction``
and ``continuous``; their defaults (0, 0, 0, 0, -, 0) are the paper's supervisor above, bit for
bit. Below, ``t_k`` is a communication point, ``h = t_k - t_{k-1}``, ``d`` a DOF, and a
candidate's coefficients per DOF are ``a = 1/M``, ``b = -D/M``, so that
``e_d = a F[T]_d + b F[|v|v]_d - F[eta_dd]_d`` and ``r_d = e_d + eta_d``.

*Per-DOF costs.* ``Ie_id``, ``Ir_id`` and ``IT_d`` are the integrals of ``e_id^2``, ``r_id^2`` and
``T_d^2`` of one DOF. The joint cost (the paper's) and the cost of DOF ``d`` are

    J_i = (sum_d Ie_id + alpha IT) / (sum_d Ir_id + rho),   IT = int |T|^2,
    J_id = (Ie_id + alpha IT_d) / (Ir_id + rho).

The plant is diagonal, so ``e_id`` depends on DOF ``d``'s ``(M_dd, D_dd)`` only: per-DOF costs
rank each DOF's parameters on their own, a search of ``n^4`` combinations at the price of ``n``.

*Fading memory* (``forgetting = lambda`` in 1/s). Every integral of eq. 31 weighs its integrand
by ``exp(-lambda (t - s))``: with ``delta = exp(-lambda h)``

    I_k = delta I_{k-1} + (h/2) (delta q_{k-1} + q_k)       (q: |e_i|^2, |r_i|^2, per DOF or not)
    IT_k = delta IT_{k-1} + w_T |T_{k-1}|^2,   w_T = (1 - delta) / lambda   (h if lambda = 0)

(the trapezoid rule on the weighted integrand, and the held force integrated exactly), that is
``I_k = sum_j w_kj q_j`` with the trapezoid weights times ``exp(-lambda (t_k - t_j))``;
:mod:`auvcosim.model.costs` holds the arithmetic. ``rho`` is not weighted. Numerator and
denominator of the ratio forget at the same rate, so ``J`` compares candidates on the last
``~1/lambda`` seconds of data, and ``rho`` weighs more against the shorter integrals.

*Cost forms.* ``cost_form = 0``: every candidate keeps its own integrals (``(2, n)`` numbers
joint: ``|e_i|^2`` summed over the DOFs, then integrated, as above; ``(2, n, 4)`` per DOF).
``cost_form = 1``: per DOF the Gram matrix ``G_d = int g_d g_d^T`` (the same fading trapezoid)
of ``g_d = [F[T]_d, F[|v|v]_d, -F[eta_dd]_d, eta_d]`` (``g = [0, 0, 0, eta(0)]`` at the start),
and for any candidate

    Ie = a^2 G00 + 2ab G01 + b^2 G11 + 2a G02 + 2b G12 + G22,
    Ir = Ie + 2 (a G03 + b G13 + G23) + G33.

The state is 4 x 4 x 4 numbers whatever the bank size: the cost per step is one rank-one update
and n quadratic forms, none of which carries a history, so a candidate drawn now (refinement)
or anywhere in the box (``continuous``) has its whole-history cost at once. The cost per step no
longer grows with the integrals the bank keeps (none); it still evaluates n forms for the argmin.
For the true candidate ``Ie`` is a difference of large terms: its rounding is measured in
``tests/model/test_supervisor_modes.py`` against ``eps * sum |terms|``; ``Ie`` is clipped at 0.

*Selection.* ``selection = 0``: joint, as the paper; output ``selected`` is the bank row.
``selection = 1``: per DOF; for each DOF separately ``best_d = argmin_i J_id`` (lowest index on
ties) and the DOF's candidate in the loop becomes ``best_d`` only when
``J_{sel_d, d} > (1 + hysteresis) J_{best_d, d}``: hysteresis per DOF, each DOF keeps its
candidate until its own cost is beaten by the margin; the loop then uses DOF ``d``'s
``(M_dd, D_dd)`` of bank row ``sel_d`` (outputs ``selected_x .. selected_psi``; ``selected`` is
-1). A DOF without excitation (equal costs) keeps its candidate.

*Rounding floor* (``cost_form = 1`` only; the paper's integrals are sums of squares and need
none). A switch from ``cur`` to ``new`` also needs
``J_cur > (1 + hysteresis) J_new + ROUNDING eps sqrt(k + 1) (S_cur / (Ir_cur + rho)
+ (1 + hysteresis) S_new / (Ir_new + rho))``, with ``S`` the sum of the absolute terms of
``Ie`` (over the DOFs compared), ``k`` the points so far and ``ROUNDING = 8``: costs closer than
the Gram form's rounding are not told apart (measured, the true candidate's ``Ie`` stays below
``0.35 eps sqrt(k + 1) S``). Without it, at ``alpha = 0`` a loop near the truth switches on
rounding every few steps.

*Continuous* (``continuous = 1``, needs ``cost_form = 1``). The challenger of DOF ``d`` is the
minimiser ``(M*, D*)`` of ``J_d`` over the box ``[M_dd_min, M_dd_max] x [D_dd_min, D_dd_max]``
(:func:`auvcosim.model.boxmin.box_minimum`: exact, interior generalized eigenvector or edge
roots). Per DOF, DOF ``d`` switches to its challenger when ``J_d(loop) > (1 + hysteresis) J_d*``;
joint, all DOFs switch to the vector of challengers when the joint cost of the loop's
candidate exceeds ``(1 + hysteresis)`` times that vector's joint cost. The first candidate in
the loop is bank row 0; ``selected_d`` is -1 once DOF ``d`` runs a continuous candidate.

*Refinement* (``refine_period = P > 0``, needs ``cost_form = 1``). At the first communication
point ``t_k >= t_0 + (m + 1) P`` (m refinements so far; at most one per point) the worst
``refine_fraction`` of each unit (the bank rows, joint; each DOF's pairs, per DOF) is redrawn
around the unit's best by the rule of :mod:`auvcosim.model.refine` (never the best nor the
candidate in the loop; draws from ``default_rng([seed, m, unit])``, reflected into the
bounds). Their costs follow from the Gram matrices at once, then the switching rule runs on
the new bank.

*Outputs.* ``*_hat``: the parameters in the loop; ``J_selected``: the joint cost of the
candidate in the loop; ``J_min``: the smallest joint cost in the bank; ``n_switches``: the
points at which the candidate in the loop changed (in any DOF); ``e_fict_selected``: the norm
of its fictitious error.
"""

from __future__ import annotations

import array
import csv
import io
import math
import os
import re
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .boxmin import minimise
from .core import Core
from .costs import (
    candidate_forms,
    fading,
    fading_integral,
    gram_update,
    gram_vectors,
    monomials,
    quadratic_forms,
    ratio_matrices,
)
from .errors import ParameterError, StepError
from .parameters import D_COLUMNS, M_COLUMNS, PARAMETER_ORDER
from .refine import refine
from .rules import MAX_CANDIDATES, check_bounds
from .variables import SUPERVISOR

__all__ = [
    "draw_bank",
    "load_bank",
    "write_bank",
    "filter_matrices",
    "expm",
    "hysteresis_switch",
    "BankArrays",
    "Modes",
    "PendingUpdate",
    "Supervisor",
    "MAX_CANDIDATES",
    "MAX_BANK_BYTES",
]


def draw_bank(bounds: dict[str, tuple[float, float]], n: int, seed: int) -> np.ndarray:
    """``n`` candidates (rows, ``PARAMETER_ORDER`` columns) uniform in ``bounds``."""
    bounds = check_bounds(bounds)
    lo = np.array([bounds[p][0] for p in PARAMETER_ORDER])
    hi = np.array([bounds[p][1] for p in PARAMETER_ORDER])
    rng = np.random.default_rng(seed)
    bank: np.ndarray = lo + (hi - lo) * rng.random((n, len(PARAMETER_ORDER)))
    return bank


#: Largest bank file read (bytes): room for :data:`MAX_CANDIDATES` rows of full-precision floats.
MAX_BANK_BYTES = 256 * 2**20


def _read_bank_bytes(path: Path) -> bytearray:
    """The bytes of the bank file ``path``, opened once: refused unless a regular file (the
    open descriptor's ``fstat``; opened non-blocking, so a FIFO without a writer never blocks),
    read with the cap :data:`MAX_BANK_BYTES` whatever its size claims."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ParameterError(f"bank_file {path}: cannot read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ParameterError(f"bank_file {path}: is a folder, not a CSV file")
        if not stat.S_ISREG(st.st_mode):
            raise ParameterError(f"bank_file {path}: not a regular file (a device, FIFO or "
                                 "socket)")
        if st.st_size > MAX_BANK_BYTES:
            raise ParameterError(f"bank_file {path}: {st.st_size} bytes, more than the limit of "
                                 f"{MAX_BANK_BYTES}")
        data = bytearray(st.st_size + 1)  # a file grown since the fstat: read on, up to the cap
        n = 0
        with io.FileIO(fd, "rb", closefd=False) as f:
            while True:
                if n == len(data):
                    if n > MAX_BANK_BYTES:
                        raise ParameterError(f"bank_file {path}: {n} bytes, more than the "
                                             f"limit of {MAX_BANK_BYTES}")
                    data.extend(bytes(min(len(data), MAX_BANK_BYTES + 1 - n)))
                got = f.readinto(memoryview(data)[n:])
                if not got:
                    del data[n:]
                    return data
                n += got
    except OSError as exc:
        raise ParameterError(f"bank_file {path}: cannot read ({exc.strerror})") from None
    finally:
        os.close(fd)


#: One line with its ending (\r\n, \r or \n), as ``io.StringIO(newline="")`` splits them; lines
#: are taken one at a time (a StringIO would hold the text again, four bytes a character).
_LINE = re.compile(r"[^\r\n]*(?:\r\n|\r|\n|$)")


def load_bank(path: str | Path) -> np.ndarray:
    """Read a bank CSV (header ``M11,D11,M22,D22,M33,D33,M44,D44``); errors name file and line.

    The file is a regular file of UTF-8 text, with or without a byte-order mark, of at most
    :data:`MAX_BANK_BYTES` bytes and :data:`MAX_CANDIDATES` candidate rows. The rows are
    checked as they are read (blank ones skipped; a line number counts the rows before it that
    are not blank), so a file of too many rows is refused at the first row over the limit and
    memory stays within a small multiple of the file's size. ``fmu_src/c/bank.c`` is the C
    twin, message for message.
    """
    path = Path(path)
    raw = _read_bank_bytes(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"bank_file {path}: not UTF-8 text (byte {exc.start})") from None
    nul = raw.find(b"\0")
    if nul >= 0:
        bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
        raise ParameterError(f"bank_file {path}: not a CSV file (a NUL byte at {nul - bom})")
    del raw
    lines = (m.group() for m in _LINE.finditer(text) if m.group())  # as StringIO(newline="")
    rows = (r for r in csv.reader(lines) if any(c.strip() for c in r))
    first = next(rows, None)
    if first is None:
        raise ParameterError(f"bank_file {path}: empty")
    header = [c.strip() for c in first]
    if sorted(header) != sorted(PARAMETER_ORDER):
        raise ParameterError(
            f"bank_file {path}: header must be {','.join(PARAMETER_ORDER)}, got {','.join(header)}"
        )
    cols = [header.index(p) for p in PARAMETER_ORDER]
    bank = array.array("d")
    for lineno, row in enumerate(rows, start=2):
        if lineno - 1 > MAX_CANDIDATES:
            raise ParameterError(f"bank_file {path}: more than {MAX_CANDIDATES} candidate rows "
                                 "(the limit of n_candidates)")
        if len(row) != len(header):
            raise ParameterError(f"bank_file {path}, line {lineno}: expected {len(header)} values")
        try:
            values = [float(row[c]) for c in cols]
        except ValueError:
            raise ParameterError(f"bank_file {path}, line {lineno}: not a number") from None
        for p, v in zip(PARAMETER_ORDER, values, strict=True):
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"bank_file {path}, line {lineno}: {p} = {v} must be > 0")
        bank.extend(values)
    if not bank:
        raise ParameterError(f"bank_file {path}: no candidate rows")
    out: np.ndarray = np.frombuffer(bank, dtype=float).reshape(-1, len(PARAMETER_ORDER)).copy()
    return out


def write_bank(path: str | Path, bank: np.ndarray) -> None:
    """Write a bank in the CSV format that :func:`load_bank` reads."""
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(PARAMETER_ORDER)
        w.writerows([[repr(float(v)) for v in row] for row in bank])


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (numpy only)."""
    a = np.asarray(a, dtype=float)
    norm = np.max(np.sum(np.abs(a), axis=1))
    if not math.isfinite(norm):  # an overflowed matrix: no finite exponential (C: expm3)
        return np.full(a.shape, math.nan)
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    x = a / 2.0**s
    result = np.eye(len(a))
    term = np.eye(len(a))
    for k in range(1, 20):
        term = term @ x / k
        result = result + term
    for _ in range(s):
        result = result @ result
    return result


def filter_matrices(lambda1: float, lambda2: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation ``(Ad, Bd)`` of ``e_dd + L1 e_d + L2 e = w`` over a step ``h``."""
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0], aug[1, 1], aug[1, 2] = -lambda2, -lambda1, 1.0
    with np.errstate(over="ignore"):  # an overflow gives a non-finite filter: check_step's
        phi = expm(aug * h)
    return phi[:2, :2], phi[:2, 2]


def hysteresis_switch(current: int, costs: np.ndarray, hysteresis: float,
                      best: int | None = None) -> int:
    """The candidate in the loop after one look at ``costs``.

    Switch to ``argmin costs`` (lowest index on ties; ``best`` if the caller has it) only if
    ``costs[current] > (1 + hysteresis) * min(costs)``.
    """
    costs = np.asarray(costs)
    if best is None:
        best = int(costs.argmin())
    if costs.item(current) > (1.0 + hysteresis) * costs.item(best):
        return best
    return current


@dataclass(frozen=True)
class BankArrays:
    """A bank and what the step needs of it (rebuilt when a refinement changes the bank)."""

    #: the candidates, (n, 8) in ``PARAMETER_ORDER``
    bank: np.ndarray
    #: ``Mh``, ``Dh`` per DOF, (n, 4)
    Mh: np.ndarray
    Dh: np.ndarray
    #: coefficients of the channels ``T, |eta_d| eta_d, eta_dd`` in ``w_i``: (3, n, 4)
    coefficients: np.ndarray
    #: :func:`~auvcosim.model.costs.monomials` of every candidate, (24, n) (cost_form 1)
    mono: np.ndarray
    #: ``a = 1/Mh``, ``b = -Dh/Mh`` DOF-major, (2, 4, n)
    ab: np.ndarray
    #: per candidate ``(Mh, Dh)`` as float lists (the force) and the bank row (the outputs)
    gains: list[tuple[list[float], list[float]]]
    rows: list[list[float]]

    @classmethod
    def of(cls, bank: np.ndarray, gram: bool) -> BankArrays:
        """The arrays of ``bank``; the monomials only for the Gram form (``gram``)."""
        Mh = np.ascontiguousarray(bank[:, M_COLUMNS])
        Dh = np.ascontiguousarray(bank[:, D_COLUMNS])
        a, b = 1.0 / Mh, -Dh / Mh
        return cls(bank=bank, Mh=Mh, Dh=Dh,
                   coefficients=np.stack([a, b, -np.ones_like(Mh)]),
                   mono=monomials(a, b) if gram else np.zeros((24, 0)),
                   ab=np.ascontiguousarray(np.stack([a.T, b.T])),
                   gains=list(zip(Mh.tolist(), Dh.tolist(), strict=True)), rows=bank.tolist())


@dataclass(frozen=True, slots=True)
class Modes:
    """What a ``do_step`` commits beyond the paper's supervisor (:class:`PendingUpdate`)."""

    #: ``int T_d^2`` per DOF, (4,)
    IT_dof: np.ndarray
    #: cost_form 1: the Gram matrices ``G_d`` and ``g_d g_d^T`` at this point, (4, 4, 4)
    G: np.ndarray | None
    gg: np.ndarray | None
    #: per DOF: ``Ie_id``, ``Ir_id`` (4, n) and, selection 1, the costs ``J_id`` (4, n)
    Ie: np.ndarray
    Ir: np.ndarray
    J_dof: np.ndarray | None
    #: the candidate in the loop: per DOF its bank row (-1: continuous) and ``Mh``, ``Dh``
    rows: tuple[int, ...]
    M: tuple[float, ...]
    D: tuple[float, ...]
    #: its joint cost and fictitious error (4,)
    J_loop: float
    e_loop: np.ndarray
    #: the bank after a refinement at this point (``None``: unchanged)
    refined: BankArrays | None


@dataclass(frozen=True, slots=True)
class PendingUpdate:
    """What the supervisor's next ``do_step`` commits: its update from the committed state to
    the current inputs. ``n`` is the bank size."""

    #: filter states ``[F; F_dot]`` of the shared channels ``T, |eta_d| eta_d, eta_dd``, (2, 12)
    Zs: np.ndarray
    #: every candidate's fictitious error ``e_i = r_i - eta``, (n, 4); zero at the start
    #: (``None`` with cost_form 1: see :meth:`errors`)
    E: np.ndarray | None
    #: ``[int |e_i|^2; int |r_i|^2]`` (trapezoidal), (2, n) joint or (2, 4, n) per DOF
    #: (``None`` with cost_form 1: ``modes.Ie``, ``modes.Ir``)
    I: np.ndarray | None
    #: ``[|e_i|^2; |r_i|^2]`` at this point, the shape of ``I`` (``None`` with cost_form 1)
    q: np.ndarray | None
    #: ``int |T|^2``
    IT: float
    #: every candidate's cost of eq. 31 (joint), (n,)
    J: np.ndarray
    #: ``argmin J`` (lowest index on ties)
    best: int
    #: the bank row in the loop after hysteresis switching (joint; -1 if no single row is)
    selected: int
    #: its computed-torque force (eq. 13), (4,)
    T: np.ndarray
    #: beyond the paper's supervisor (``None``: the paper's, see the module docstring)
    modes: Modes | None = None
    #: the channels' coefficients of the bank at this point, (3, n, 4), and the measured eta
    coefficients: np.ndarray | None = None
    eta: np.ndarray | None = None

    @property
    def J_min(self) -> float:
        """The smallest cost in the bank."""
        return float(self.J.item(self.best))

    def errors(self) -> np.ndarray:
        """Every candidate's fictitious error ``e_i``, (n, 4)."""
        if self.E is not None:
            return self.E
        assert self.coefficients is not None
        E: np.ndarray = np.einsum("kij,kj->ij", self.coefficients, self.Zs[0].reshape(3, 4))
        return E

    @property
    def E_loop(self) -> np.ndarray:
        """The fictitious error of the candidate in the loop, (4,)."""
        if self.modes is None:
            row: np.ndarray = self.errors()[self.selected]
            return row
        return self.modes.e_loop

    @property
    def e2(self) -> np.ndarray:
        """``|e_i|^2`` (n,)."""
        if self.q is not None and self.q.ndim == 2:
            row: np.ndarray = self.q[0]
            return row
        E = self.errors()
        out: np.ndarray = np.einsum("ij,ij->i", E, E)
        return out

    @property
    def r2(self) -> np.ndarray:
        """``|r_i|^2`` (n,)."""
        if self.q is not None and self.q.ndim == 2:
            row: np.ndarray = self.q[1]
            return row
        assert self.eta is not None
        R = self.errors() + self.eta
        out: np.ndarray = np.einsum("ij,ij->i", R, R)
        return out

    @property
    def Ir(self) -> np.ndarray:
        """``int |r_i|^2`` (n,)."""
        if self.modes is not None:
            out: np.ndarray = self.modes.Ir.sum(axis=0)
            return out
        assert self.I is not None
        row: np.ndarray = self.I[1]
        return row


#: The rounding floor of a Gram-form comparison, in ``eps sqrt(k + 1) sum |terms|`` (the
#: measured rounding of a true candidate's ``int e^2`` stays below 0.35 of that unit).
ROUNDING = 8.0
_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True, slots=True)
class _Costs:
    """The costs of one point that the switching rules read."""

    Ie: np.ndarray  # (4, n)
    Ir: np.ndarray  # (4, n)
    J: np.ndarray  # joint, (n,)
    J_dof: np.ndarray | None  # per DOF, (4, n)
    Gl: list[list[list[float]]] | None  # the Gram matrices as nested lists (cost_form 1)
    IT: float
    IT_dof: list[float]


class Supervisor(Core):
    """Supervisor core. Inputs: measured ``eta, eta_d, eta_dd`` and the reference with its two
    derivatives; outputs: ``T``, ``selected``, the estimates, costs and the selected candidate's
    fictitious error. ``T`` depends directly on the inputs (direct feedthrough).

    State is committed at each ``do_step(t, h)`` with the inputs of time ``t``; ``outputs()``
    evaluate the update pending since the last commit without changing the state. The paper's
    supervisor (the default parameters) runs :meth:`_pending_paper`; any other mode of the
    module docstring :meth:`_pending_modes`.
    """

    #: the filter last found finite by :meth:`check_step` (a cache entry of ``_filter``)
    _checked_filter: tuple[np.ndarray, np.ndarray] | None = None

    interface = SUPERVISOR
    pending: PendingUpdate | None
    _state_fields = (
        "Zs", "_I", "IT", "_q", "T_prev", "selected", "n_switches",
        "h_last", "started", "switch_times", "vc_prev",
        "IT_dof", "G", "gg", "loop_rows", "loop_M", "loop_D", "bank", "n_refinements",
        "t_start", "n_points",
    )

    def _configure(self, p: dict[str, Any]) -> None:
        self.lambda1: float = p["Lambda1"]
        self.lambda2: float = p["Lambda2"]
        self.alpha: float = p["alpha"]
        self.rho: float = p["rho"]
        self.hysteresis: float = p["hysteresis"]
        self.measured_force = bool(p["measured_force"])
        self._configure_modes(p)
        if p["bank_file"]:
            bank = load_bank(p["bank_file"])
        else:
            bounds = {q: (p[f"{q}_min"], p[f"{q}_max"]) for q in PARAMETER_ORDER}
            bank = draw_bank(bounds, p["n_candidates"], p["seed"])
        self._initial = BankArrays.of(bank, gram=bool(self.cost_form))
        self._set_arrays(self._initial)
        self._filters: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._fadings: dict[float, tuple[float, float]] = {}

    def _configure_modes(self, p: dict[str, Any]) -> None:
        """The parameters beyond the paper (module docstring)."""
        self.selection: int = p["selection"]
        self.cost_form: int = p["cost_form"]
        self.continuous: int = p["continuous"]
        self.forgetting: float = p["forgetting"]
        self.refine_period: float = p["refine_period"]
        self.refine_fraction: float = p["refine_fraction"]
        self._paper = not (self.selection or self.cost_form)
        if self.refine_period > 0 or self.continuous:
            self.seed = p["seed"]
            self._lo = np.array([p[f"{q}_min"] for q in PARAMETER_ORDER])
            self._hi = np.array([p[f"{q}_max"] for q in PARAMETER_ORDER])
            # per DOF ((M_min, D_min), (M_max, D_max))
            self._box = tuple([(float(x[m]), float(x[d])) for m, d in
                               zip(M_COLUMNS, D_COLUMNS, strict=True)]
                              for x in (self._lo, self._hi))

    def _set_arrays(self, arrays: BankArrays) -> None:
        self._arrays = arrays
        self.bank = arrays.bank
        self.Mh, self.Dh, self.coefficients = arrays.Mh, arrays.Dh, arrays.coefficients
        self._gains, self._rows = arrays.gains, arrays.rows

    @property
    def n(self) -> int:
        return len(self.bank)

    def _reset_state(self) -> None:
        self._set_arrays(self._initial)
        n = self.n
        self.Zs = np.zeros((2, 12))  # filter states of the shared channels T, |v| v, eta_dd
        # kept stacked, (2, n) joint or (2, 4, n) per DOF, so one operation updates both rows
        shape = (2, 0) if self.cost_form else (2, 4, n) if self.selection else (2, n)
        self._I = np.zeros(shape)  # [int |e_i|^2; int |r_i|^2]
        self.IT = 0.0
        self._q = np.zeros(shape)  # [|e_i|^2; |r_i|^2]
        self.T_prev = np.zeros(4)
        self.vc_prev = (0.0, 0.0, 0.0)  # the known current read at the last point
        self.selected = 0
        self.n_switches = 0
        self.h_last = 0.0
        self.started = False
        self.switch_times: tuple[float, ...] = ()
        self.pending = None
        self.IT_dof = np.zeros(4)
        self.G = np.zeros((4, 4, 4))
        self.gg = np.zeros((4, 4, 4))
        self.loop_rows: tuple[int, ...] = (0, 0, 0, 0)
        self.loop_M: tuple[float, ...] = tuple(self._gains[0][0])
        self.loop_D: tuple[float, ...] = tuple(self._gains[0][1])
        self.n_refinements = 0
        self.t_start = 0.0
        self.n_points = 0

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self._set_arrays(BankArrays.of(self.bank, gram=bool(self.cost_form)))

    def check_step(self, t: float, h: float) -> None:
        """:meth:`Core.check_step`, and a step whose error filter is not finite (``Lambda2 h``
        or ``Lambda1 h`` overflowing) is refused, as the C supervisor refuses it."""
        super().check_step(t, h)
        f = self._filter(h)
        if f is self._checked_filter:
            return
        if not (np.isfinite(f[0]).all() and np.isfinite(f[1]).all()):
            raise StepError(f"UnfalsifiedSupervisor: the error filter over a step h = {h} is not "
                            f"finite (Lambda1 = {self.lambda1}, Lambda2 = {self.lambda2})")
        self._checked_filter = f

    def _filter(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        f = self._filters.get(h)
        if f is None:
            if len(self._filters) >= 16:  # a variable-step master: keep the cache bounded
                self._filters.clear()
            Ad, Bd = filter_matrices(self.lambda1, self.lambda2, h)
            f = self._filters[h] = (Ad, Bd[:, None])
        return f

    def _fading(self, h: float) -> tuple[float, float]:
        f = self._fadings.get(h)
        if f is None:
            if len(self._fadings) >= 16:
                self._fadings.clear()
            f = self._fadings[h] = fading(self.forgetting, h)
        return f

    def _pending(self) -> PendingUpdate:
        """The update from the committed state to the current inputs (state is not changed).

        ``Zs = [F; F_dot]`` (2, 12) holds the filter states of the three shared channels
        ``T, |eta_d| eta_d, eta_dd`` (4 each).
        """
        u = self.u
        eta = u[0:4]
        v = u.tolist()
        force = [0.0] * 4
        h, delta, w_T = 0.0, 1.0, 0.0
        if self.started:
            h = self.h_last
            Ad, Bd = self._filter(h)
            # the force applied over the interval: measured at the plant, or our own last output
            force = v[24:28] if self.measured_force else self.T_prev.tolist()
            # the shared channels T (held over the interval), |eta_d| eta_d, eta_dd (eta_d
            # relative to the known current held over the interval, read at its start: the
            # current the plant's acceleration was computed with)
            channels = np.array(force + [abs(r) * r for r in _relative(v, self.vc_prev)]
                                + v[8:12])
            Zs = Ad.dot(self.Zs) + Bd * channels
            delta, w_T = self._fading(h)
            if delta == 1.0:
                IT = self.IT + h * sum(f * f for f in force)
            else:
                IT = delta * self.IT + w_T * sum(f * f for f in force)
        else:  # t0: r(0) = eta(0), r_d(0) = eta_d(0), all integrals zero
            Zs = self.Zs
            IT = self.IT
        if self._paper:
            return self._pending_paper(Zs, eta, v, h, delta, IT)
        IT_dof = delta * self.IT_dof + w_T * np.square(force)
        return self._pending_modes(Zs, eta, v, (h, delta), IT, IT_dof)

    def _pending_paper(self, Zs: np.ndarray, eta: np.ndarray, v: list[float], h: float,
                       delta: float, IT: float) -> PendingUpdate:
        """The paper's supervisor: joint selection on each candidate's own integrals."""
        n = self.n
        if self.started:
            # [e_i; r_i = e_i + eta], (2, n, 4), with
            # e_i = Mh_i^-1 F[T] - (Dh_i / Mh_i) F[|eta_d| eta_d] - F[eta_dd]
            ER = np.empty((2, n, 4))
            np.einsum("kij,kj->ij", self.coefficients, Zs[0].reshape(3, 4), out=ER[0])
            np.add(ER[0], eta, out=ER[1])
            q = np.einsum("kij,kij->ki", ER, ER)  # [|e_i|^2; |r_i|^2]
            I = fading_integral(self._I, self._q, q, h, delta)  # trapezoidal integrals of both
        else:
            ER = np.zeros((1, n, 4))
            q = np.stack([self._q[0], np.full(n, float(eta @ eta))])
            I = self._I
        J = (I[0] + self.alpha * IT) / (I[1] + self.rho)
        best = int(J.argmin())
        selected = hysteresis_switch(self.selected, J, self.hysteresis, best)
        T = np.array(self._force(*self._gains[selected], v))
        return PendingUpdate(Zs=Zs, E=ER[0], I=I, q=q, IT=IT, J=J, best=best,
                             selected=selected, T=T)

    def _pending_modes(self, Zs: np.ndarray, eta: np.ndarray, v: list[float],
                       step: tuple[float, float], IT: float, IT_dof: np.ndarray
                       ) -> PendingUpdate:
        """Per-DOF selection, Gram matrices, refinement, continuous (module docstring)."""
        h, delta = step
        arrays, refined = self._arrays, None
        F = Zs[0].reshape(3, 4)
        E = q = I = G = gg = Gl = None
        if self.cost_form:  # the Gram matrices, and any candidate's integrals from them
            g = gram_vectors(F, eta)
            if self.started:
                G, gg = gram_update(self.G, self.gg, g, h, delta)
            else:
                G, gg = self.G, g[:, :, None] * g[:, None, :]
            Ie, Ir = quadratic_forms(arrays.mono, G)
            if self._refine_due():
                arrays = refined = self._refine(arrays, Ie, Ir, IT, IT_dof)
                Ie, Ir = quadratic_forms(arrays.mono, G)
            Gl = G.tolist()
        else:  # each candidate's own integrals, per DOF
            if self.started:  # e_i, DOF-major (4, n)
                ET = arrays.ab[0] * F[0][:, None] + arrays.ab[1] * F[1][:, None] \
                    - F[2][:, None]
                R = ET + eta[:, None]
                q = np.stack([ET * ET, R * R])
                I = fading_integral(self._I, self._q, q, h, delta)
                E = ET.T
            else:
                E = np.zeros((self.n, 4))
                q = np.stack([self._q[0], np.repeat((eta * eta)[:, None], self.n, axis=1)])
                I = self._I
            Ie, Ir = I[0], I[1]
        J = (Ie.sum(axis=0) + self.alpha * IT) / (Ir.sum(axis=0) + self.rho)
        best = int(J.argmin())
        J_dof = (Ie + self.alpha * IT_dof[:, None]) / (Ir + self.rho) if self.selection else None
        costs = _Costs(Ie=Ie, Ir=Ir, J=J, J_dof=J_dof, Gl=Gl, IT=IT, IT_dof=IT_dof.tolist())
        rows, M, D = self._select(arrays, costs, best)
        Fl = F.tolist()
        e_loop = [f0 / m - (d / m) * f1 - f2
                  for m, d, f0, f1, f2 in zip(M, D, Fl[0], Fl[1], Fl[2], strict=True)]
        modes = Modes(IT_dof=IT_dof, G=G, gg=gg, Ie=Ie, Ir=Ir, J_dof=J_dof, rows=rows, M=M, D=D,
                      J_loop=self._loop_cost(rows, M, D, costs), e_loop=np.array(e_loop),
                      refined=refined)
        selected = rows[0] if self.selection == 0 and rows[0] >= 0 else -1
        T = np.array(self._force(list(M), list(D), v))
        return PendingUpdate(Zs=Zs, E=E, I=I, q=q, IT=IT, J=J, best=best, selected=selected,
                             T=T, modes=modes, coefficients=arrays.coefficients,
                             eta=eta.copy())

    def _select(self, arrays: BankArrays, c: _Costs, best: int
                ) -> tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...]]:
        """The candidate in the loop after hysteresis switching: per DOF its bank row (-1:
        continuous), ``Mh`` and ``Dh``."""
        if self.continuous:
            if c.Gl is None or not self.started:  # no data yet: the first candidate stays
                return self.loop_rows, self.loop_M, self.loop_D
            return self._continuous(c)
        if c.J_dof is not None:  # per DOF: hysteresis on each DOF's own costs
            rows = tuple(self._switch_row(r, c.J_dof[d], c, arrays, (d,))
                         for d, r in enumerate(self.loop_rows))
        else:
            rows = (self._switch_row(self.loop_rows[0], c.J, c, arrays, range(4), best),) * 4
        idx = np.array(rows)
        return (rows, tuple(arrays.Mh[idx, range(4)].tolist()),
                tuple(arrays.Dh[idx, range(4)].tolist()))

    def _switch_row(self, current: int, J: np.ndarray, c: _Costs, arrays: BankArrays,
                    dofs: Sequence[int], best: int | None = None) -> int:
        """Hysteresis switching among bank rows on the costs ``J`` (of the DOFs ``dofs``); with
        Gram matrices a switch must also beat the rounding floor (:meth:`_floor`)."""
        new = hysteresis_switch(current, J, self.hysteresis, best)
        if new == current or c.Gl is None:
            return new
        forms = [[candidate_forms(c.Gl[d], arrays.coefficients.item(0, i, d),
                                  arrays.coefficients.item(1, i, d)) for d in dofs]
                 for i in (current, new)]
        floor = self._floor([(sum(f[2] for f in fs), sum(f[1] for f in fs)) for fs in forms])
        return new if J.item(current) > (1.0 + self.hysteresis) * J.item(new) + floor \
            else current

    def _floor(self, pair: Sequence[tuple[float, float]]) -> float:
        """The rounding floor of the test ``J_cur > (1 + h) J_new``: ``ROUNDING eps
        sqrt(k + 1) (S_cur / (Ir_cur + rho) + (1 + h) S_new / (Ir_new + rho))`` for the
        candidates' ``(S, Ir)`` (``S``: the sum of the absolute terms of ``int e^2``, ``k``:
        the points so far). Two costs closer than the Gram form's rounding are not told apart
        (without it, ``alpha = 0`` and a candidate near the truth would switch on rounding)."""
        (s_cur, ir_cur), (s_new, ir_new) = pair
        scale = ROUNDING * _EPS * math.sqrt(self.n_points + 1)
        return scale * (s_cur / (ir_cur + self.rho)
                        + (1.0 + self.hysteresis) * s_new / (ir_new + self.rho))

    def _continuous(self, c: _Costs
                    ) -> tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...]]:
        """The box minimiser per DOF as the challenger, switched in under hysteresis."""
        assert c.Gl is not None
        lo, hi = self._box
        challenger = [minimise(*ratio_matrices(c.Gl[d], c.IT_dof[d], self.alpha, self.rho),
                               lo[d][0], hi[d][0], lo[d][1], hi[d][1]) for d in range(4)]
        cur = [candidate_forms(c.Gl[d], 1.0 / m, -dd / m)
               for d, (m, dd) in enumerate(zip(self.loop_M, self.loop_D, strict=True))]
        new = [candidate_forms(c.Gl[d], 1.0 / m, -dd / m) for d, (m, dd) in enumerate(challenger)]
        factor = 1.0 + self.hysteresis
        if self.selection:
            switch = []
            for d in range(4):
                j_cur, j_new = ((f[0] + self.alpha * c.IT_dof[d]) / (f[1] + self.rho)
                                for f in (cur[d], new[d]))
                switch.append(j_cur > factor * j_new
                              and j_cur > factor * j_new + self._floor(
                                  [(cur[d][2], cur[d][1]), (new[d][2], new[d][1])]))
        else:
            sums = [[sum(f[k] for f in fs) for k in range(3)] for fs in (cur, new)]
            j_cur, j_new = ((s[0] + self.alpha * c.IT) / (s[1] + self.rho) for s in sums)
            on = j_cur > factor * j_new and j_cur > factor * j_new + self._floor(
                [(sums[0][2], sums[0][1]), (sums[1][2], sums[1][1])])
            switch = [on] * 4
        pick = list(zip(switch, self.loop_rows, self.loop_M, self.loop_D, challenger,
                        strict=True))
        return (tuple(-1 if s else r for s, r, *_ in pick),
                tuple(ch[0] if s else m for s, _, m, _, ch in pick),
                tuple(ch[1] if s else d for s, _, _, d, ch in pick))

    def _loop_cost(self, rows: tuple[int, ...], M: tuple[float, ...], D: tuple[float, ...],
                   c: _Costs) -> float:
        """The joint cost of the candidate in the loop (the bank's numbers for a bank row, the
        Gram matrices' for a continuous candidate)."""
        if self.selection == 0 and rows[0] >= 0:
            return float(c.J.item(rows[0]))
        Ie = Ir = 0.0
        for d, (r, m, dd) in enumerate(zip(rows, M, D, strict=True)):
            if r >= 0:
                Ie, Ir = Ie + c.Ie.item(d, r), Ir + c.Ir.item(d, r)
            else:
                assert c.Gl is not None
                fe, fr, _ = candidate_forms(c.Gl[d], 1.0 / m, -dd / m)
                Ie, Ir = Ie + fe, Ir + fr
        return (Ie + self.alpha * c.IT) / (Ir + self.rho)

    def _refine_due(self) -> bool:
        P = self.refine_period
        return P > 0 and self.started and \
            self.time >= self.t_start + (self.n_refinements + 1) * P - 1e-9 * P

    def _refine(self, arrays: BankArrays, Ie: np.ndarray, Ir: np.ndarray, IT: float,
                IT_dof: np.ndarray) -> BankArrays:
        """The bank after refinement number ``n_refinements`` (:mod:`auvcosim.model.refine`)."""
        bank = arrays.bank.copy()
        k = self.n_refinements
        if self.selection == 0:
            J = (Ie.sum(axis=0) + self.alpha * IT) / (Ir.sum(axis=0) + self.rho)
            keep = tuple(r for r in self.loop_rows[:1] if r >= 0)
            bank, _ = refine(bank, J, keep, self.refine_fraction, self._lo, self._hi,
                             np.random.default_rng([self.seed, k, 0]))
        else:
            for d in range(4):
                cols = [M_COLUMNS[d], D_COLUMNS[d]]
                Jd = (Ie[d] + self.alpha * IT_dof[d]) / (Ir[d] + self.rho)
                keep = tuple(r for r in self.loop_rows[d:d + 1] if r >= 0)
                bank[:, cols], _ = refine(bank[:, cols], Jd, keep, self.refine_fraction,
                                          self._lo[cols], self._hi[cols],
                                          np.random.default_rng([self.seed, k, d]))
        return BankArrays.of(bank, gram=True)

    def _force(self, Mh: list[float], Dh: list[float], v: list[float]) -> list[float]:
        """:func:`~auvcosim.model.controller.computed_torque` (eq. 13) of one candidate on the
        inputs ``v`` as floats: ``Mh (eta_des_dd + L1 e_d + L2 e) + Dh |nu| nu``, the same
        operations in the same order (a 4-vector is faster on floats than in numpy); the
        damping term on the velocity relative to the known current now, ``nu = eta_d - v_c``."""
        l1, l2 = self.lambda1, self.lambda2
        return [m * (a_des + l1 * (v_des - vel) + l2 * (p_des - pos)) + d * abs(r) * r
                for m, d, pos, vel, r, p_des, v_des, a_des in zip(
                    Mh, Dh, v[0:4], v[4:8], _relative(v, v[28:31]), v[12:16], v[16:20], v[20:24],
                    strict=True)]

    def _evaluate(self) -> np.ndarray:
        p = self.pending = self._pending()
        m = p.modes
        if m is None:
            sel = p.selected
            n_sw = self.n_switches + (sel != self.selected)
            e_sel = math.sqrt(p.q.item(0, sel))  # type: ignore[union-attr]
            return np.array(p.T.tolist() + [sel] + self._rows[sel]
                            + [p.J.item(sel), p.J_min, n_sw, e_sel] + [sel] * 4)
        n_sw = self.n_switches + self._changed(m)
        hats = [x for md in zip(m.M, m.D, strict=True) for x in md]  # M11, D11, M22, ...
        e_loop = math.sqrt(float(m.e_loop @ m.e_loop))
        return np.array(p.T.tolist() + [p.selected] + hats
                        + [m.J_loop, p.J_min, n_sw, e_loop] + list(m.rows))

    def _changed(self, m: Modes) -> bool:
        return m.rows != self.loop_rows or m.M != self.loop_M or m.D != self.loop_D

    def _step(self, t: float, h: float) -> None:
        if self._y is None:
            self.outputs()
        p = self.pending
        assert p is not None  # outputs() made it
        m = p.modes
        if m is None:
            if p.selected != self.selected:
                self.n_switches += 1
                self.switch_times = (*self.switch_times, t)
                self.selected = p.selected
            self._I, self._q = p.I, p.q  # type: ignore[assignment]
        else:
            if self._changed(m):
                self.n_switches += 1
                self.switch_times = (*self.switch_times, t)
            self.selected = p.selected
            self.loop_rows, self.loop_M, self.loop_D = m.rows, m.M, m.D
            self.IT_dof = m.IT_dof
            if m.G is not None and m.gg is not None:
                self.G, self.gg = m.G, m.gg
            else:
                self._I, self._q = p.I, p.q  # type: ignore[assignment]
            if m.refined is not None:
                self._set_arrays(m.refined)
                self.n_refinements += 1
            self.n_points += 1
        self.Zs = p.Zs
        self.IT = p.IT
        self.T_prev = p.T
        self.vc_prev = tuple(self.u[28:31].tolist())
        self.h_last = h
        if not self.started:
            self.t_start = t
        self.started = True
        self.pending = None


def _relative(v: list[float], current: Sequence[float]) -> list[float]:
    """``eta_d - v_c`` from the supervisor's inputs as floats and a current ``(x, y, z)`` (yaw
    has none; with no current ``x - 0.0`` is ``x`` exactly, the paper's operations)."""
    return [v[4] - current[0], v[5] - current[1], v[6] - current[2], v[7]]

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

The bank is filtered as a whole: ``w_i = Mh_i^-1 T - (Mh_i^-1 Dh_i) |eta_d| eta_d - eta_dd`` is
linear in the candidate's coefficients, and so (the filter being linear and shared) is ``e_i``:

    e_i = Mh_i^-1 F[T] - (Mh_i^-1 Dh_i) F[|eta_d| eta_d] - F[eta_dd],

where ``F`` is the error filter applied per DOF. Three filtered 4-vectors serve every candidate;
per step the bank costs one (n, 4) combination and the cost integrals.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .core import Core
from .parameters import (
    D_COLUMNS,
    M_COLUMNS,
    PARAMETER_ORDER,
    ParameterError,
    check_bounds,
    check_finite,
    check_positive,
    check_whole,
)
from .variables import SUPERVISOR

__all__ = [
    "draw_bank",
    "load_bank",
    "write_bank",
    "filter_matrices",
    "expm",
    "hysteresis_switch",
    "PendingUpdate",
    "Supervisor",
]



#: Largest bank drawn from the bounds (about 0.5 GB of working arrays).
MAX_CANDIDATES = 1_000_000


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


def load_bank(path: str | Path) -> np.ndarray:
    """Read a bank CSV (header ``M11,D11,M22,D22,M33,D33,M44,D44``); errors name file and line.

    The file is UTF-8 text, with or without a byte-order mark, of at most
    :data:`MAX_BANK_BYTES` bytes and :data:`MAX_CANDIDATES` candidate rows.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise ParameterError(f"bank_file {path}: is a folder, not a CSV file")
        size = path.stat().st_size
        if size > MAX_BANK_BYTES:
            raise ParameterError(f"bank_file {path}: {size} bytes, more than the limit of "
                                 f"{MAX_BANK_BYTES}")
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise ParameterError(f"bank_file {path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"bank_file {path}: not UTF-8 text (byte {exc.start})") from None
    rows = list(csv.reader(io.StringIO(text, newline="")))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if len(rows) - 1 > MAX_CANDIDATES:
        raise ParameterError(f"bank_file {path}: {len(rows) - 1} candidate rows, more than the "
                             f"limit of {MAX_CANDIDATES} (n_candidates)")
    if not rows:
        raise ParameterError(f"bank_file {path}: empty")
    header = [c.strip() for c in rows[0]]
    if sorted(header) != sorted(PARAMETER_ORDER):
        raise ParameterError(
            f"bank_file {path}: header must be {','.join(PARAMETER_ORDER)}, got {','.join(header)}"
        )
    cols = [header.index(p) for p in PARAMETER_ORDER]
    bank = []
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ParameterError(f"bank_file {path}, line {lineno}: expected {len(header)} values")
        try:
            values = [float(row[c]) for c in cols]
        except ValueError:
            raise ParameterError(f"bank_file {path}, line {lineno}: not a number") from None
        for p, v in zip(PARAMETER_ORDER, values, strict=True):
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"bank_file {path}, line {lineno}: {p} = {v} must be > 0")
        bank.append(values)
    if not bank:
        raise ParameterError(f"bank_file {path}: no candidate rows")
    return np.array(bank)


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


@dataclass(frozen=True, slots=True)
class PendingUpdate:
    """What the supervisor's next ``do_step`` commits: its update from the committed state to
    the current inputs. ``n`` is the bank size."""

    #: filter states ``[F; F_dot]`` of the shared channels ``T, |eta_d| eta_d, eta_dd``, (2, 12)
    Zs: np.ndarray
    #: every candidate's fictitious error ``e_i = r_i - eta``, (n, 4); zero at the start
    E: np.ndarray
    #: ``[int |e_i|^2; int |r_i|^2]`` (trapezoidal), (2, n)
    I: np.ndarray
    #: ``[|e_i|^2; |r_i|^2]`` at this point, (2, n)
    q: np.ndarray
    #: ``int |T|^2``
    IT: float
    #: every candidate's cost of eq. 31, (n,)
    J: np.ndarray
    #: ``argmin J`` (lowest index on ties)
    best: int
    #: the candidate in the loop after hysteresis switching
    selected: int
    #: its computed-torque force (eq. 13), (4,)
    T: np.ndarray

    @property
    def J_min(self) -> float:
        """The smallest cost in the bank."""
        return float(self.J.item(self.best))

    @property
    def e2(self) -> np.ndarray:
        """``|e_i|^2`` (n,)."""
        row: np.ndarray = self.q[0]
        return row

    @property
    def r2(self) -> np.ndarray:
        """``|r_i|^2`` (n,)."""
        row: np.ndarray = self.q[1]
        return row

    @property
    def Ir(self) -> np.ndarray:
        """``int |r_i|^2`` (n,)."""
        row: np.ndarray = self.I[1]
        return row


class Supervisor(Core):
    """Supervisor core. Inputs: measured ``eta, eta_d, eta_dd`` and the reference with its two
    derivatives; outputs: ``T``, ``selected``, the estimates, costs and the selected candidate's
    fictitious error. ``T`` depends directly on the inputs (direct feedthrough).

    State is committed at each ``do_step(t, h)`` with the inputs of time ``t``; ``outputs()``
    evaluate the update pending since the last commit without changing the state.
    """

    interface = SUPERVISOR
    pending: PendingUpdate | None
    _state_fields = (
        "Zs", "_I", "IT", "_q", "T_prev", "selected", "n_switches",
        "h_last", "started", "switch_times",
    )

    def _configure(self, p: dict[str, Any]) -> None:
        self.lambda1 = check_positive("Lambda1", p["Lambda1"])
        self.lambda2 = check_positive("Lambda2", p["Lambda2"])
        self.alpha = check_finite("alpha", p["alpha"])
        if self.alpha < 0:
            raise ParameterError(f"parameter alpha must be >= 0, got {self.alpha}")
        self.rho = check_positive("rho", p["rho"])
        self.hysteresis = check_finite("hysteresis", p["hysteresis"])
        if self.hysteresis < 0:
            raise ParameterError(f"parameter hysteresis must be >= 0, got {self.hysteresis}")
        if p["measured_force"] not in (0, 1):
            raise ParameterError(f"parameter measured_force must be 0 or 1, got "
                                 f"{p['measured_force']!r}")
        self.measured_force = bool(p["measured_force"])
        bank_file = str(p["bank_file"] or "")
        if bank_file:
            bank = load_bank(bank_file)
        else:
            n = check_whole("n_candidates", p["n_candidates"], 1, MAX_CANDIDATES)
            seed = check_whole("seed", p["seed"], 0)
            bounds = {q: (p[f"{q}_min"], p[f"{q}_max"]) for q in PARAMETER_ORDER}
            bank = draw_bank(bounds, n, seed)
        self.bank = bank
        self.Mh = np.ascontiguousarray(bank[:, M_COLUMNS])
        self.Dh = np.ascontiguousarray(bank[:, D_COLUMNS])
        # coefficients of the channels T, |eta_d| eta_d, eta_dd in w_i: (3, n, 4)
        self.coefficients = np.stack([1.0 / self.Mh, -self.Dh / self.Mh, -np.ones_like(self.Mh)])
        self._filters: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        # per candidate, as floats: (Mh, Dh) for the force, the bank row for the outputs
        self._gains = list(zip(self.Mh.tolist(), self.Dh.tolist(), strict=True))
        self._rows = bank.tolist()

    @property
    def n(self) -> int:
        return len(self.bank)

    def _reset_state(self) -> None:
        n = self.n
        self.Zs = np.zeros((2, 12))  # filter states of the shared channels T, |v| v, eta_dd
        # kept stacked, (2, n), so one operation updates both rows
        self._I = np.zeros((2, n))  # [int |e_i|^2; int |r_i|^2]
        self.IT = 0.0
        self._q = np.zeros((2, n))  # [|e_i|^2; |r_i|^2]
        self.T_prev = np.zeros(4)
        self.selected = 0
        self.n_switches = 0
        self.h_last = 0.0
        self.started = False
        self.switch_times: tuple[float, ...] = ()
        self.pending = None

    def _filter(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        f = self._filters.get(h)
        if f is None:
            if len(self._filters) >= 16:  # a variable-step master: keep the cache bounded
                self._filters.clear()
            Ad, Bd = filter_matrices(self.lambda1, self.lambda2, h)
            f = self._filters[h] = (Ad, Bd[:, None])
        return f

    def _pending(self) -> PendingUpdate:
        """The update from the committed state to the current inputs (state is not changed).

        ``Zs = [F; F_dot]`` (2, 12) holds the filter states of the three shared channels
        ``T, |eta_d| eta_d, eta_dd`` (4 each).
        """
        u = self.u
        eta = u[0:4]
        v = u.tolist()
        n = self.n
        if self.started:
            h = self.h_last
            Ad, Bd = self._filter(h)
            # the force applied over the interval: measured at the plant, or our own last output
            force = v[24:28] if self.measured_force else self.T_prev.tolist()
            # the shared channels T (held over the interval), |eta_d| eta_d, eta_dd
            channels = np.array(force + [abs(x) * x for x in v[4:8]] + v[8:12])
            Zs = Ad.dot(self.Zs) + Bd * channels
            # [e_i; r_i = e_i + eta], (2, n, 4), with
            # e_i = Mh_i^-1 F[T] - (Dh_i / Mh_i) F[|eta_d| eta_d] - F[eta_dd]
            ER = np.empty((2, n, 4))
            np.einsum("kij,kj->ij", self.coefficients, Zs[0].reshape(3, 4), out=ER[0])
            np.add(ER[0], eta, out=ER[1])
            q = np.einsum("kij,kij->ki", ER, ER)  # [|e_i|^2; |r_i|^2]
            I = self._I + (0.5 * h) * (self._q + q)  # trapezoidal integrals of both
            IT = self.IT + h * sum(f * f for f in force)
        else:  # t0: r(0) = eta(0), r_d(0) = eta_d(0), all integrals zero
            Zs = self.Zs
            ER = np.zeros((1, n, 4))
            q = np.stack([self._q[0], np.full(n, float(eta @ eta))])
            I, IT = self._I, self.IT
        J = (I[0] + self.alpha * IT) / (I[1] + self.rho)
        best = int(J.argmin())
        selected = hysteresis_switch(self.selected, J, self.hysteresis, best)
        T = np.array(self._force(selected, v))
        return PendingUpdate(Zs=Zs, E=ER[0], I=I, q=q, IT=IT, J=J, best=best,
                             selected=selected, T=T)

    def _force(self, selected: int, v: list[float]) -> list[float]:
        """:func:`~auvcosim.model.controller.computed_torque` (eq. 13) of one candidate on the
        inputs ``v`` as floats: ``Mh (eta_des_dd + L1 e_d + L2 e) + Dh |eta_d| eta_d``, the same
        operations in the same order (a 4-vector is faster on floats than in numpy)."""
        l1, l2 = self.lambda1, self.lambda2
        Mh, Dh = self._gains[selected]
        return [m * (a_des + l1 * (v_des - vel) + l2 * (p_des - pos)) + d * abs(vel) * vel
                for m, d, pos, vel, p_des, v_des, a_des in zip(
                    Mh, Dh, v[0:4], v[4:8], v[12:16], v[16:20], v[20:24], strict=True)]

    def _evaluate(self) -> np.ndarray:
        p = self.pending = self._pending()
        sel = p.selected
        n_sw = self.n_switches + (sel != self.selected)
        e_sel = math.sqrt(p.q.item(0, sel))
        return np.array(p.T.tolist() + [sel] + self._rows[sel]
                        + [p.J.item(sel), p.J_min, n_sw, e_sel])

    def _step(self, t: float, h: float) -> None:
        if self._y is None:
            self.outputs()
        p = self.pending
        assert p is not None  # outputs() made it
        if p.selected != self.selected:
            self.n_switches += 1
            self.switch_times = (*self.switch_times, t)
            self.selected = p.selected
        self.Zs = p.Zs
        self._I, self.IT, self._q = p.I, p.IT, p.q
        self.T_prev = p.T
        self.h_last = h
        self.started = True
        self.pending = None

"""``auvcosim verify``: the paper's stability argument as numbers, next to what the loop did.

:func:`verify` reads the system (``.ssp``, ``.ssd`` or folder) with its parameter sets and
``--set`` overrides, analyses the error dynamics ``A_C`` of the paper's eq. 19 from the gains
*before* simulating, runs the closed loop with the native engine (recording every candidate's
cost through the co-simulation observer), evaluates chi, the ultimate bounds, frozen-time
linearizations and the paper's claims with :mod:`auvcosim.analysis.stability`, and writes
``DIR/verification.json`` and a self-contained ``DIR/index.html``.

Exit codes (returned, the CLI passes them on):

* ``0``: verified: ``A_C`` is Hurwitz, ``P > 0`` solves the Lyapunov equation (relative residual
  below 1e-9, agrees with scipy), the simulation completed and every *proven* bound held on the
  simulated tail. Claims of the paper that do not hold are findings in the report, not failures.
* ``1``: verification failed (the report is still written): ``A_C`` not Hurwitz (e.g. a gain
  ``<= 0``; then nothing is simulated, the supervisor itself refuses such gains), the Lyapunov
  check failed, the run failed, or a proven bound was violated. A one-line reason goes to stderr.
* ``2``: bad input: raised as :class:`auvcosim.errors.InputError` (missing system, unknown
  ``--set`` name, a non-numeric gain, a ``Q`` that is not positive definite, ...).

Where the parts live (this module reads the input, runs the sections in order, collects their
failures and writes the files):

* :mod:`auvcosim.analysis.verify_records`: the records the sections share: :class:`Setup` (the
  gains, the true plant, ``T_E``, ``Q``), :class:`~auvcosim.analysis.verify_records.RunColumns`
  (the simulated columns), :class:`Verification` and the exit codes;
* :mod:`auvcosim.analysis.verify_sections`: pure section functions of the stability argument:
  ``A_C`` (eq. 19), the Lyapunov equation (eq. 27), the tail, chi and its bound (eq. 23, 29),
  the peak-to-peak gain and the ultimate bounds (eq. 28-30), the kept series;
* :mod:`auvcosim.analysis.verify_claims`: pure section functions of the loop: frozen-time
  linearizations (Lemma 2), the costs of eq. 31 (Lemma 4) and the paper's claims;
* :mod:`auvcosim.analysis.verify_figures`: one function per figure;
* :mod:`auvcosim.analysis.verify_html`: one function per section of the page;
* :mod:`auvcosim.analysis.bank`: the observer that records every candidate's cost.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__, packaged
from ..errors import RunFailure, RunInterrupted, SettingError, SystemDescriptionError
from ..files import write_atomic
from ..model.parameters import PARAMETER_ORDER, check_finite
from ..model.variables import DOF, ENVIRONMENT, PLANT, SUPERVISOR, TRAJECTORY
from ..results.summary import write_json
from ..simulation import (
    RunOptions,
    apply_parameter_sets,
    parse_assignments,
    simulate,
    split_settings,
)
from ..ssp.read import load_system
from ..ssp.system import SystemSpec
from . import stability as stab
from .bank import BankRecorder
from .certified import Reference
from .claims import PAPER_CONVERGENCE_TIME
from .verify_certified import LoopInputs, certified_section, disturbance_from
from .verify_claims import (
    Costs,
    Linearization,
    claims_section,
    costs_section,
    linearization_section,
    s_zeta_radius,
)
from .verify_figures import figures
from .verify_html import page
from .verify_records import (
    EXIT_FAILED,
    EXIT_OK,
    Components,
    RunColumns,
    Setup,
    Simulation,
    Verification,
    run_columns,
)
from .verify_sections import (
    LYAPUNOV_RTOL,
    Chi,
    Envelope,
    ErrorDynamics,
    Gain,
    Lyapunov,
    Signals,
    bounds_section,
    chi_section,
    error_dynamics_section,
    error_signals,
    gain_section,
    lyapunov_section,
    series_section,
    tail_section,
)

__all__ = [
    "EXIT_OK",
    "EXIT_FAILED",
    "LYAPUNOV_RTOL",
    "PAPER_CONVERGENCE_TIME",
    "Verification",
    "VerifyOptions",
    "run_verification",
    "write_report",
    "verify",
]

#: Sections a failed run's partial data may leave unanalysable: dropped from the report then.
_UNANALYSABLE = ("chi", "bounds", "linearization", "claims")
_NOT_SIMULATED = {"simulated": False,
                  "reason": "A_C is not Hurwitz: nothing to simulate (the supervisor refuses "
                            "gains <= 0)"}


@dataclass(frozen=True)
class VerifyOptions:
    """How :func:`run_verification` analyses and simulates a system (``auvcosim verify``'s
    options, one field each).

    Attributes
    ----------
    settings : iterable of str or mapping
        ``COMPONENT.NAME=VALUE`` overrides (as ``--set``).
    parameter_sets : mapping, optional
        Component -> ``.ssv`` file applied on top of the SSD's bindings.
    q_diag, q_scale
        The Lyapunov weight ``Q`` (see :func:`auvcosim.analysis.stability.weight_matrix`; default
        identity).
    stop_time : float, optional
        Simulated time (default: the SSD's stop time).
    tail_start : float, optional
        Start of the tail on which ultimate bounds are tested (default: see
        :func:`auvcosim.analysis.verify_sections.tail_section`).
    te_bound, current_bound : float, str or sequence, optional
        Bounds for the certified section: ``|T_E - T_E0| <= te_bound`` per DOF (N; 1 or 4
        values) and ``|v_c - mean| <= current_bound`` (m/s; 1 or 3 values). By default they are
        read from the Environment's parameters (waves: the sum of the components' amplitudes;
        current: :data:`~auvcosim.analysis.verify_certified.N_SIGMA` standard deviations).
    """

    settings: Iterable[str] | Mapping[str, Mapping[str, object]] = ()
    parameter_sets: Mapping[str, str | Path] | None = None
    q_diag: Any = None
    q_scale: float = 1.0
    stop_time: float | None = None
    tail_start: float | None = None
    te_bound: Any = None
    current_bound: Any = None


# ------------------------------------------------------------------------------- inputs


def _component(spec: SystemSpec, model: str, role: str) -> str:
    names = [n for n, c in spec.components.items() if c.model == model]
    if not names:
        raise SystemDescriptionError(f"{spec.path}: no {role} component (model {model})")
    return names[0]


def _check_time(name: str, value: Any) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SettingError(f"{name} {value!r}: not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise SettingError(f"{name} {value!r}: must be a finite time > 0")
    return v


def _bound_vector(name: str, value: Any, n: int) -> np.ndarray | None:
    """``--te-bound`` / ``--current-bound``: one value (every DOF) or ``n``, each finite >= 0."""
    if value is None:
        return None
    parts = value if isinstance(value, (list, tuple, np.ndarray)) else str(value).split(",")
    try:
        out = np.array([float(x) for x in parts], dtype=float)
    except (TypeError, ValueError):
        raise SettingError(f"{name} {value!r}: not a number or comma-separated numbers") from None
    if out.size == 1:
        out = np.full(n, out[0])
    if out.size != n or not np.all(np.isfinite(out)) or np.any(out < 0):
        raise SettingError(f"{name} {value!r}: give 1 or {n} finite values >= 0")
    return out


def _setup(spec: SystemSpec, options: VerifyOptions) -> Setup:
    """The gains, the true plant, ``T_E``, ``Q`` and the times, checked (``InputError``)."""
    settings = options.settings
    overrides = settings if isinstance(settings, Mapping) else parse_assignments(settings)
    typed = split_settings(spec, overrides)
    names = Components(plant=_component(spec, PLANT.model, "plant"),
                       supervisor=_component(spec, SUPERVISOR.model, "supervisor"),
                       trajectory=_component(spec, TRAJECTORY.model, "trajectory"))
    sup_defaults, plant_defaults = SUPERVISOR.defaults(), PLANT.defaults()
    sup_set: Mapping[str, Any] = typed[names.supervisor]
    plant_set: Mapping[str, Any] = typed[names.plant]
    sup = {**sup_defaults, **{k: v for k, v in sup_set.items() if k in sup_defaults}}
    plant_all = {**plant_defaults, **{k: v for k, v in plant_set.items() if k in plant_defaults}}
    plant = {p: check_finite(p, plant_all[p]) for p in PARAMETER_ORDER}
    if check_finite("change_time", plant_all["change_time"]) >= 0:
        raise SettingError(f"component {names.plant}: change_time = {plant_all['change_time']} "
                           "(a changing plant): verify analyses one plant; simulate a changing "
                           "plant with 'auvcosim simulate' (or leave change_time negative)")
    t_e = np.array([check_finite(f"TE{d}", plant_set.get(f"TE{d}", 0.0)) for d in DOF])
    l1 = check_finite("Lambda1", sup["Lambda1"])
    l2 = check_finite("Lambda2", sup["Lambda2"])
    Q = stab.weight_matrix(options.q_diag, options.q_scale)
    stop = _check_time("stop time", options.stop_time)
    tail = _check_time("tail start", options.tail_start)
    run_end = stop if stop is not None else spec.stop_time
    if tail is not None and tail >= run_end:
        raise SettingError(f"tail start {tail:g}: must be before the end of the run "
                           f"({run_end:g} s)")
    traj_defaults = TRAJECTORY.defaults()
    traj = {**traj_defaults, **{k: v for k, v in typed[names.trajectory].items()
                                if k in traj_defaults}}
    env_names = [n for n, c in spec.components.items() if c.model == ENVIRONMENT.model]
    env = None
    if env_names:
        env_defaults = ENVIRONMENT.defaults()
        env = {**env_defaults, **{k: v for k, v in typed[env_names[0]].items()
                                  if k in env_defaults}}
    connected = {(c.dst, c.dst_var) for c in spec.connections}
    te_conn = any((names.plant, f"TE{d}") in connected for d in DOF)
    vc_conn = any((names.plant, f"vc_{d}") in connected for d in ("x", "y", "z"))
    return Setup(components=names, overrides=overrides, plant=plant, t_e=t_e, lambda1=l1,
                 lambda2=l2, Q=Q, supervisor=sup, stop_time=stop, tail_start=tail,
                 plant_inputs={**plant_all, **dict(plant_set)}, trajectory=traj,
                 environment=env, te_bound=_bound_vector("--te-bound", options.te_bound, 4),
                 current_bound=_bound_vector("--current-bound", options.current_bound, 3),
                 te_connected=te_conn, current_connected=vc_conn)


def _header(spec: SystemSpec, system: str | Path, setup: Setup,
            parameter_sets: Mapping[str, str | Path] | None) -> dict[str, Any]:
    """The report's first keys: version, system, settings, exit codes, parameters."""
    return {
        "auvcosim_version": __version__,
        "system": str(getattr(spec, "origin", None) or system),
        "settings": [f"{c}.{k}={v}" for c, kv in setup.overrides.items() for k, v in kv.items()],
        "parameter_sets": {k: str(v) for k, v in (parameter_sets or {}).items()},
        "exit_codes": {"0": "verified", "1": "verification failed (reason in 'failures')",
                       "2": "bad input (no report)"},
        "parameters": setup.parameters_json(),
    }


# ------------------------------------------------------------------------------ running


def _simulate(spec: SystemSpec, setup: Setup) -> Simulation:
    """The closed loop on the native engine with every candidate's cost recorded (a failed
    run keeps its partial result)."""
    rec = BankRecorder(setup.components.supervisor)
    try:
        result = simulate(spec, RunOptions(engine="native", settings=setup.overrides,
                                           stop_time=setup.stop_time), observer=rec)
    except RunInterrupted:
        raise  # SIGINT or SIGTERM: no verdict, no report (the command exits 130 or 143)
    except RunFailure as exc:
        return Simulation(result=exc.result, recorder=rec, failure=str(exc))
    return Simulation(result=result, recorder=rec)


@dataclass(frozen=True)
class _Analysis:
    """The data sections of a run: ``parts`` (report key -> JSON-ready section, in report
    order), their ``failures``, the arrays for the figures and the error that stopped the
    analysis of a failed run's partial data (``None``: complete)."""

    parts: dict[str, Any]
    failures: list[str]
    arrays: dict[str, Any]
    error: Exception | None = None


def _analyse(setup: Setup, ac: ErrorDynamics, ly: Lyapunov, sim: Simulation) -> _Analysis:
    """Run the data sections in report order, collecting each one's JSON and failures."""
    parts: dict[str, Any] = {}
    failures: list[str] = []
    try:
        run = run_columns(sim.result.data, setup.components, sim.recorder)
        signals = error_signals(run, setup)
        tail = tail_section(run.t, run.switch_times(), ac.decay_rate, setup.tail_start)
        cert = _certified(setup, run, signals, tail, sim)
        parts["certified"] = cert.report
        failures += cert.failures
        chi = chi_section(run, setup, signals, tail)
        parts["chi"] = chi.to_json()
        gain = gain_section(ac)
        parts["peak_to_peak_gain"] = gain.to_json()
        bounds = bounds_section(signals=signals, tail=tail, chi=chi, gain=gain, lyapunov=ly,
                                error_dynamics=ac)
        parts["bounds"] = bounds.to_json()
        failures += bounds.failures
        lin = linearization_section(run, setup, ac, chi)
        parts["linearization"] = lin.to_json()
        costs = costs_section(run, signals,
                              refined=float(setup.supervisor["refine_period"]) > 0)
        parts["costs"] = costs.to_json()
        claims = claims_section(run, signals, tail, lin, costs, s_zeta_radius(ly, chi.gamma))
        parts["claims"] = claims.to_json()
        parts["bank"] = run.bank
        parts["series"] = series_section(run, signals, chi).to_json()
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        kept = {k: v for k, v in parts.items() if k not in _UNANALYSABLE}
        return _Analysis(parts=kept, failures=failures, arrays={}, error=exc)
    return _Analysis(parts=parts, failures=failures,
                     arrays=_arrays(run, signals, chi, gain, bounds.envelope, lin, costs))


def _certified(setup: Setup, run: RunColumns, signals: Signals, tail: Any,
               sim: Simulation) -> Any:
    """The certified section (:mod:`auvcosim.analysis.verify_certified`)."""
    r = sim.result
    tr = setup.trajectory
    ref = Reference(radius=float(tr["radius"]), omega=float(tr["omega"]),
                    x_center=float(tr["x_center"]), y_center=float(tr["y_center"]),
                    depth=float(tr["depth"]), heading=float(tr["heading"]))
    dist = disturbance_from(setup, setup.environment, setup.te_bound, setup.current_bound,
                            setup.te_connected, setup.current_connected)
    steps = {k: float(v) for k, v in r.steps.items()}
    h = float(steps.get(setup.components.supervisor, r.base_step))
    sat = any(float(setup.plant_inputs.get(f"T_max_{d}", 0.0)) > 0 for d in DOF)
    env = [n for n in r.data.dtype.names if n.endswith(".vc_x") and not n.startswith(
        setup.components.plant + ".")]
    current = None
    if env and setup.current_connected:
        comp = env[0].rsplit(".", 1)[0]
        current = np.column_stack([np.asarray(r.data[f"{comp}.vc_{d}"], dtype=float)
                                   for d in ("x", "y", "z")])
    return certified_section(setup, run, signals, tail,
                             LoopInputs(h=h, algorithm=r.algorithm, steps=steps, reference=ref,
                                        dist=dist, saturates=sat, current=current))


def _arrays(run: RunColumns, signals: Signals, chi: Chi, gain: Gain, envelope: Envelope,
            lin: Linearization, costs: Costs) -> dict[str, Any]:
    """What the figures and the tests read besides the report."""
    return {
        "t": run.t, "zeta_norm": signals.zeta_norm, "e": signals.e, "e_norm": signals.e_norm,
        "w_norm": signals.w_norm, "bound_sel": chi.bound_selected, "bound_box": chi.bound_box,
        "J": run.costs.J, "selected": run.selected, "envelope_t": envelope.t,
        "envelope": envelope.envelope, "lin": lin.checks, "r_err": costs.r_err,
        "gain_t": gain.t, "gain_sigma": gain.sigma,
    }


def _finalize(report: Mapping[str, Any], failures: list[str], *, result: object = None,
              arrays: dict[str, Any] | None = None, analysed: bool = True) -> Verification:
    """The :class:`Verification` with ``failures`` and ``exit_code`` last in its report (the
    report's code is 1 also when there was no data to analyse, ``analysed=False``)."""
    code = EXIT_FAILED if failures or not analysed else EXIT_OK
    return Verification(report={**report, "failures": failures, "exit_code": code},
                        arrays=arrays or {}, result=result, failures=failures)


def run_verification(system: str | Path | None = None,
                     options: VerifyOptions | None = None) -> Verification:
    """Analyse and simulate; return a :class:`Verification` (nothing is written).

    Parameters
    ----------
    system : str or Path, optional
        ``.ssp`` archive, ``.ssd`` file or a folder with ``SystemStructure.ssd`` (default: the
        packaged system, :func:`auvcosim.packaged.system`).
    options : VerifyOptions, optional
        The overrides, parameter sets, ``Q``, times and disturbance bounds (default:
        ``VerifyOptions()``).

    Raises
    ------
    auvcosim.errors.InputError
        Bad input (exit code 2 in the CLI).
    """
    if system is None:
        system = packaged.system()
    spec = load_system(system)
    try:
        return _run(spec, system, options or VerifyOptions())
    finally:
        tmp = getattr(spec, "_tmp", None)  # an extracted .ssp archive
        if tmp is not None:
            tmp.cleanup()


def _run(spec: SystemSpec, system: str | Path, options: VerifyOptions) -> Verification:
    """A_C and Lyapunov first; simulate only a Hurwitz A_C; then the data sections."""
    spec = apply_parameter_sets(spec, options.parameter_sets)
    setup = _setup(spec, options)
    ac = error_dynamics_section(setup.lambda1, setup.lambda2)
    ly = lyapunov_section(ac.A, setup.Q, setup.lambda1, setup.lambda2)
    report = {**_header(spec, system, setup, options.parameter_sets),
              "error_dynamics": ac.to_json(), "lyapunov": ly.to_json()}
    if not ac.hurwitz:
        return _finalize({**report, "simulation": dict(_NOT_SIMULATED)},
                         ac.failures + ly.failures)
    sim = _simulate(spec, setup)
    report["simulation"] = sim.to_json()
    failures = ly.failures + sim.failures
    if not sim.analysable:
        n = len(sim.result.data) if sim.result is not None else 0
        failures.append(f"the run has {n} recorded points: too short to analyse (at least 3 "
                        "are needed); simulate longer")
        return _finalize(report, failures, result=sim.result, analysed=False)
    analysis = _analyse(setup, ac, ly, sim)
    if analysis.error is not None and sim.failure is None:
        raise analysis.error
    # a failed run's partial data may not be analysable: the failure says why
    return _finalize({**report, **analysis.parts}, failures + analysis.failures,
                     result=sim.result, arrays=analysis.arrays)


# -------------------------------------------------------------------------------- output


def write_report(v: Verification, output_dir: Path) -> tuple[Path, Path]:
    """Write ``verification.json`` and ``index.html`` into ``output_dir``; return both paths."""
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    j = out / "verification.json"
    write_json(v.report, j, indent=1)
    h = out / "index.html"
    write_atomic(h, page(v.report, v.failures, figures(v.report, v.arrays)))
    return j, h


def verify(system: str | Path | None = None, options: VerifyOptions | None = None, *,
           output_dir: Path = Path("build/verify")) -> int:
    """Run :func:`run_verification`, write the report and return the exit code (0 or 1).

    Bad input raises :class:`auvcosim.errors.InputError` (the CLI's exit code 2). On a failed
    verification a one-line reason is printed to stderr; otherwise one summary line to stdout.
    """
    v = run_verification(system, options)
    j, h = write_report(v, output_dir)
    if v.failures:
        print(f"auvcosim verify: verification failed: {v.failures[0]}"
              + (f" (+{len(v.failures) - 1} more)" if len(v.failures) > 1 else "")
              + f"; report in {h}", file=sys.stderr)
    else:
        held = [e for e in v.report["bounds"]["entries"] if e["valid"]]
        max_re = v.report["error_dynamics"]["max_real_part"]
        cond = v.report["lyapunov"]["condition_number"]
        cert = v.report.get("certified", {})
        s1 = (cert.get("statements") or [{}])[0]
        note = ""
        if s1.get("status") == "certified":
            note = f"certified tail bound on ||zeta|| {s1['zeta_norm_tail']:.4g}; "
        elif s1:
            note = "no certified bound for the candidate in the loop; "
        print(f"auvcosim verify: A_C Hurwitz (max Re {max_re:.4g}), P > 0 (cond {cond:.4g}), "
              f"{sum(bool(e['held']) for e in held)}/{len(held)} proven bounds held; {note}"
              f"wrote {h} and {j}")
    return v.exit_code

"""The study's design: which controllers run on which scenarios, with which seeds.

**Controllers** (:data:`CONTROLLERS`), each a parameter set of the variant's controller:

* ``paper``: the paper's supervisor with the working defaults (the variant's own binding:
  20 candidates, seed 1, ``alpha = 1e-14``);
* ``best``: the best supervisor mode of "Beyond the paper", continuous minimisation over the
  box with per-DOF selection (:data:`BEST_MODE`: ``alpha = 0`` and ``forgetting = 3 /s``;
  README "The study" gives the measurement behind the choice);
* ``baseline``: the Slotine-Li adaptive controller (the ``<scenario>_baseline`` variants);
* ``ideal``: the computed torque with the plant's true parameters (a bank of one row, the
  nominal plant; in the ``payload`` scenario it keeps the parameters from before the change,
  as any fixed-parameter controller would);
* ``worst``: the computed torque with the *worst bank candidate*, defined as the row of the
  paper's bank (the supervisor's defaults: 20 candidates drawn with seed 1 in the bounds of
  Tables 1 and 2) farthest from the nominal plant in the normalised distance
  ``||(theta_i - theta) / (theta_max - theta_min)||`` (:func:`worst_candidate`): the
  candidate a supervisor that cannot tell candidates apart could be stuck with;
* ``baseline_true``: the baseline's control law with the true parameters and no adaptation
  (``Gamma = 0``, the estimates start at the nominal plant): what the Slotine-Li law does
  without adapting, the baseline's counterpart of ``ideal``. It separates what the baseline owes
  to its feedback structure (``Kd s``) from what it owes to adaptation.

**Scenarios**: every variant of :data:`auvcosim.scenarios.SCENARIOS`. A scenario is *seeded*
if one of its extra components (the environment, the sensor) has a ``seed`` parameter
(:func:`seed_key`): it runs with seeds 1..n, the others once.

**As campaigns**: :func:`stage` writes the system (every variant's SSD and parameter set,
:func:`auvcosim.ssp.write_system_folder`) with the controllers' parameter sets and banks in
its ``resources/``; :func:`write_specs` writes one campaign spec (TOML) per variant, a grid
over the controllers' parameter sets (``parameter_set.<controller>``) and the scenario's seeds,
with ``analyses = ["study"]``. Each (controller, scenario, seed) is one run; any spec reruns
alone with ``auvcosim campaign``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.run_metrics import estimate_distance
from ..model.parameters import NOMINAL, PARAMETER_ORDER, finite_float
from ..model.supervisor import draw_bank, write_bank
from ..model.variables import INTERFACES, SUPERVISOR
from ..results.summary import CONTROLLER_MODELS
from ..scenarios.catalogue import PARAMETER_SETS, SCENARIOS, VARIANTS
from ..ssp.write import write_ssv, write_system_folder

__all__ = ["Controller", "CONTROLLERS", "BEST_MODE", "paper_bank", "paper_bounds",
           "worst_candidate", "PLANT_TRUTH", "seed_key", "variant_of", "controller_of", "Run",
           "stage", "write_specs", "SYSTEM_DIR", "SPEC_DIR"]

#: The best supervisor mode: continuous per-DOF minimisation, no control-energy weight, a
#: fading memory of 1/3 s.
BEST_MODE: dict[str, object] = {"cost_form": 1, "selection": 1, "continuous": 1, "alpha": 0.0,
                                "forgetting": 3.0}
SYSTEM_DIR = "system"
SPEC_DIR = "campaigns"


@dataclass(frozen=True)
class Controller:
    """A controller of the study: ``baseline`` picks the ``<scenario>_baseline`` variants;
    ``settings`` are parameters of the variant's controller over its binding; ``bank`` a
    bank of candidates (rows in ``PARAMETER_ORDER``) given to the supervisor as its
    ``bank_file``."""

    key: str
    label: str
    baseline: bool = False
    settings: Mapping[str, object] = field(default_factory=dict)
    bank: tuple[tuple[float, ...], ...] | None = None

    @property
    def parameter_set(self) -> str:
        """Its SSV file in the system's ``resources/`` ("" for none: the variant's own)."""
        return f"study_{self.key}.ssv" if self.settings or self.bank else ""


def paper_bounds() -> dict[str, tuple[float, float]]:
    """The supervisor's default bounds (Tables 1 and 2)."""
    d = SUPERVISOR.defaults()
    return {p: (finite_float(d[f"{p}_min"]), finite_float(d[f"{p}_max"])) for p in PARAMETER_ORDER}


def paper_bank() -> np.ndarray:
    """The bank of the paper's supervisor with its defaults (``n_candidates``, ``seed``)."""
    d = SUPERVISOR.defaults()
    return draw_bank(paper_bounds(), int(finite_float(d["n_candidates"])),
                     int(finite_float(d["seed"])))


def worst_candidate(bank: np.ndarray, plant: Mapping[str, float] = NOMINAL,
                    bounds: Mapping[str, tuple[float, float]] | None = None) -> int:
    """The row of ``bank`` farthest from ``plant`` in ``||(theta_i - theta) / widths||``
    (the first one on ties)."""
    bounds = bounds or paper_bounds()
    d = [estimate_distance(dict(zip(PARAMETER_ORDER, row, strict=True)), plant, bounds)
         for row in np.asarray(bank, dtype=float)]
    return int(np.argmax(d))


def _rows(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in r) for r in np.atleast_2d(a))


#: The plant of the scenarios (before the payload's change): the nominal parameter set's.
PLANT_TRUTH: dict[str, float] = {p: finite_float(PARAMETER_SETS["plant_nominal.ssv"].values[p])
                                 for p in PARAMETER_ORDER}
_BANK = paper_bank()
CONTROLLERS: tuple[Controller, ...] = (
    Controller("paper", "the paper's supervisor"),
    Controller("best", "continuous + per-DOF supervisor, alpha 0, forgetting 3/s",
               settings=BEST_MODE),
    Controller("baseline", "Slotine-Li adaptive baseline", baseline=True),
    Controller("ideal", "computed torque, true parameters",
               bank=_rows(np.array([PLANT_TRUTH[p] for p in PARAMETER_ORDER]))),
    Controller("worst", "computed torque, worst bank candidate",
               bank=_rows(_BANK[worst_candidate(_BANK, PLANT_TRUTH)])),
    Controller("baseline_true", "Slotine-Li law, true parameters, no adaptation", baseline=True,
               settings={**{f"Gamma_{p}": 0.0 for p in PARAMETER_ORDER},
                         **{f"{p}_hat0": PLANT_TRUTH[p] for p in PARAMETER_ORDER}}),
)


def seed_key(scenario: str) -> str | None:
    """``component.seed`` of the scenario's seeded extra component, or None."""
    for comp, model, _ in SCENARIOS[scenario][1]:
        if any(v.name == "seed" for v in INTERFACES[model].parameters):
            return f"{comp}.seed"
    return None


def variant_of(controller: Controller, scenario: str) -> str:
    return f"{scenario}_baseline" if controller.baseline else scenario


def controller_of(variant: str) -> tuple[str, str]:
    """``(component, model)`` of the variant's controller (``supervisor`` or ``controller``)."""
    return next((c, m) for c, m, _ in VARIANTS[variant].components if m in CONTROLLER_MODELS)


@dataclass(frozen=True)
class Run:
    """Where one campaign spec's runs belong: its variant, scenario, the controllers by their
    parameter-set factor value, and the seed factor (None: the scenario is not seeded)."""

    variant: str
    scenario: str
    spec: Path
    factor: str | None
    controllers: dict[str, str]
    seed_factor: str | None


def stage(folder: Path, controllers: Sequence[Controller] = CONTROLLERS) -> Path:
    """Write the study's system into ``folder``: every variant, and each controller's
    parameter set and bank in ``resources/``."""
    folder = Path(folder)
    write_system_folder(folder)
    for c in controllers:
        if not c.parameter_set:
            continue
        values = dict(c.settings)
        if c.bank is not None:
            bank = f"resources/study_{c.key}_bank.csv"
            write_bank(folder / bank, np.array(c.bank))
            values["bank_file"] = bank
        itf = INTERFACES[controller_of(variant_of(c, "nominal"))[1]]
        write_ssv(folder / "resources" / c.parameter_set, f"study_{c.key}", values, itf)
    return folder


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(_toml(v) for v in value) + "]"


def write_specs(out: Path, stop_time: float, seeds: int, engine: str = "native",
                controllers: Sequence[Controller] = CONTROLLERS) -> list[Run]:
    """One campaign spec per variant in ``out/campaigns/`` (the system staged in
    ``out/system/``); returns where each spec's runs belong."""
    specs = Path(out) / SPEC_DIR
    specs.mkdir(parents=True, exist_ok=True)
    runs = []
    for scenario in SCENARIOS:
        for baseline in (False, True):
            group = [c for c in controllers if c.baseline is baseline]
            if not group:
                continue
            variant = variant_of(group[0], scenario)
            comp = controller_of(variant)[0]
            grid: dict[str, list[Any]] = {}
            factor = None
            if len(group) > 1 or group[0].parameter_set:
                factor = f"parameter_set.{comp}"
                grid[factor] = [f"../{SYSTEM_DIR}/resources/{c.parameter_set}"
                                if c.parameter_set else "" for c in group]
            seed = seed_key(scenario)
            if seed:
                grid[seed] = list(range(1, seeds + 1))
            path = specs / f"{variant}.toml"
            lines = [f"title = {_toml('auvcosim study: ' + variant)}",
                     f"system = {_toml(f'../{SYSTEM_DIR}/{VARIANTS[variant].file}')}",
                     f"engine = {_toml(engine)}", f"stop_time = {_toml(float(stop_time))}",
                     'analyses = ["study"]', "[grid]"]
            lines += [f"{_toml(k)} = {_toml(v)}" for k, v in grid.items()]
            path.write_text("\n".join(lines) + "\n", encoding="utf-8")
            by_value = dict(zip(grid.get(factor, [""]) if factor else [""],
                                [c.key for c in group], strict=True))
            runs.append(Run(variant, scenario, path, factor, by_value, seed))
    return runs

"""The closed loop's variants: scenarios the paper never tried, each with either controller.

One archive holds them all. SSP 1.0 (section 3, "System Structure Package") lets an ``.ssp``
carry several SSD files at its root, ``SystemStructure.ssd`` being the default variant that a
tool without variant support runs. So ``build/AUVUnfalsified.ssp`` holds

    SystemStructure.ssd      nominal: the paper's case (unchanged)
    current.ssd, waves.ssd, noise.ssd, saturation.ssd, payload.ssd
    nominal_baseline.ssd, current_baseline.ssd, ...   the same with the classical baseline
    resources/*.fmu, resources/*.ssv                  shared by every variant

and ``auvcosim simulate build/AUVUnfalsified.ssp --variant waves`` runs one. Why one archive and
not one per variant: the FMUs (the bulk of the bytes) are stored once, the variants cannot drift
apart (one pack checks every SSD against the same FMUs), and SSP names the mechanism. The
price: libcosim's C API (libcosimc, libcosimpy) reads only ``SystemStructure.ssd`` from an
``.ssp`` file, but it loads any ``.ssd`` path given directly, resolving its FMUs and SSVs
relative to that file (libcosim's ``ssp_loader::load``). Unpacked, every variant runs in
libcosim as ``<folder>/<variant>.ssd``; the variant SSDs sit at the root beside the default one,
so their relative ``resources/`` paths are the same. (The separate-archive alternative would run
in libcosim without unpacking, at twelve copies of the FMUs and twelve packs to keep in step.)

Every component binds exactly one complete parameter set: libcosim applies only the first
``ParameterBinding`` of a component by default. A variant whose parameter sets name parameters
that the models do not have is not written until they exist (:func:`available`; today every
variant is available: the payload change uses the plant's ``change_time`` and
``M11_after .. D44_after``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from ..model.parameters import NOMINAL, PAPER_COST, PARAMETER_ORDER
from ..model.variables import (
    ADAPTIVE_CONTROLLER,
    CURRENT_DOF,
    DOF,
    ENVIRONMENT,
    INTERFACES,
    PLANT,
    SENSOR,
    SUPERVISOR,
    TRAJECTORY,
    Interface,
)
from ..ssp.system import SYSTEM_NAME, Connection

__all__ = ["DEFAULT_FILE", "NOMINAL_VARIANT", "ParameterSet", "PARAMETER_SETS", "Variant",
           "VARIANTS", "SCENARIOS", "available", "variant_file", "SATURATION", "CURRENT",
           "WAVES", "NOISE", "PAYLOAD"]

DEFAULT_FILE = "SystemStructure.ssd"
NOMINAL_VARIANT = "nominal"


@dataclass(frozen=True)
class ParameterSet:
    """An SSV file: its ``name`` attribute, the model it is for, and its values."""

    name: str
    interface: Interface
    values: dict[str, object]

    @property
    def missing(self) -> tuple[str, ...]:
        """Parameters the model does not (yet) have."""
        names = {v.name for v in self.interface.parameters}
        return tuple(n for n in self.values if n not in names)


# --------------------------------------------------------------------- the scenarios' values

#: Thruster limits: twice the largest force of the nominal run's steady state (1.25 kN in x,
#: 40 kN in y at 10 m/s; z and psi need almost none there), so only the transient saturates.
SATURATION: dict[str, object] = {"T_max_x": 2500.0, "T_max_y": 80000.0, "T_max_z": 2500.0,
                                 "T_max_psi": 250.0}
#: A Gauss-Markov current of mean (0.5, 0.3, 0) m/s, 0.1 m/s standard deviation, 30 s
#: correlation time: a tidal current at a few percent of the vehicle's 10 m/s.
CURRENT: dict[str, object] = {"vc_x_mean": 0.5, "vc_y_mean": 0.3, "vc_z_mean": 0.0,
                              "current_sigma": 0.1, "current_tau": 30.0}
#: A moderate sea (sea state 5): Hs 2.5 m, Tp 8 s, JONSWAP gamma 3.3, waves travelling at
#: 45 degrees to x; 100 sinusoids.
WAVES: dict[str, object] = {"Hs": 2.5, "Tp": 8.0, "gamma": 3.3, "wave_direction": math.pi / 4,
                            "n_waves": 100}
#: Navigation at 1 kHz: 1 cm and 0.1 degree on the pose, 1 cm/s (DVL-like) on the velocity,
#: 0.02 m/s^2 on the acceleration (an IMU of 100 micro-g per root hertz at 500 Hz bandwidth);
#: 1 mm, 1 mm/s and 1 mm/s^2 quanta; 1 % of the velocity samples lost.
NOISE: dict[str, object] = {
    **{f"sigma_{d}": 0.01 for d in CURRENT_DOF}, "sigma_psi": 0.0017,
    **{f"sigma_{d}_dot": 0.01 for d in CURRENT_DOF}, "sigma_psi_dot": 0.0017,
    **{f"sigma_{d}_ddot": 0.02 for d in CURRENT_DOF}, "sigma_psi_ddot": 0.005,
    **{f"quantum_{d}{s}": 0.001 for d in DOF for s in ("", "_dot", "_ddot")},
    "dropout_velocity": 0.01,
}
#: A 10 kg payload taken on at t = 10 s (within the bounds of Tables 1 and 2, so the supervisor's
#: bank still brackets the plant): the masses grow by 10 kg (M11 100 -> 110, M22 109 -> 119,
#: M33 125 -> 135 kg), the yaw inertia by 10 kg x (0.5 m)^2 (28.8 -> 31.3 kg m^2); the damping
#: is unchanged. The plant's ``change_time`` and ``M11_after .. D44_after``.
PAYLOAD: dict[str, object] = {
    "change_time": 10.0,
    **{f"{p}_after": NOMINAL[p] + {"M11": 10.0, "M22": 10.0, "M33": 10.0, "M44": 2.5}.get(p, 0.0)
       for p in PARAMETER_ORDER},
}


def _with(itf: Interface, values: Mapping[str, object]) -> dict[str, object]:
    """The model's defaults with ``values`` on top (a complete set: libcosim binds one)."""
    out = {k: v for k, v in itf.defaults().items() if k != "bank_file"}
    out.update(values)
    return out


#: SSV file (in ``resources/``) -> parameter set.
PARAMETER_SETS: dict[str, ParameterSet] = {
    f"{s.name}.ssv": s for s in (
        ParameterSet("plant_nominal", PLANT, _with(PLANT, {})),
        ParameterSet("supervisor_defaults", SUPERVISOR, _with(SUPERVISOR, {})),
        ParameterSet("supervisor_paper_cost", SUPERVISOR, _with(SUPERVISOR, PAPER_COST)),
        ParameterSet("trajectory_circle", TRAJECTORY, _with(TRAJECTORY, {})),
        ParameterSet("plant_saturation", PLANT, _with(PLANT, SATURATION)),
        ParameterSet("plant_payload", PLANT, _with(PLANT, PAYLOAD)),
        ParameterSet("environment_current", ENVIRONMENT, _with(ENVIRONMENT, CURRENT)),
        ParameterSet("environment_waves", ENVIRONMENT, _with(ENVIRONMENT, WAVES)),
        ParameterSet("sensor_noise", SENSOR, _with(SENSOR, NOISE)),
        ParameterSet("controller_defaults", ADAPTIVE_CONTROLLER, _with(ADAPTIVE_CONTROLLER, {})),
    )
}


# --------------------------------------------------------------------- the variants


@dataclass(frozen=True)
class Variant:
    """One SSD of the archive: its components ``(name, model, parameter-set file)`` in order,
    and its connections."""

    name: str
    description: str
    components: tuple[tuple[str, str, str], ...]
    connections: tuple[Connection, ...]

    @property
    def file(self) -> str:
        return variant_file(self.name)

    @property
    def ssd_name(self) -> str:
        """The SSD's ``name`` attribute (unique in the archive, as SSP asks)."""
        return SYSTEM_NAME if self.name == NOMINAL_VARIANT else f"{SYSTEM_NAME}_{self.name}"

    @property
    def missing(self) -> dict[str, tuple[str, ...]]:
        """Parameter set -> parameters its model does not have."""
        return {f: PARAMETER_SETS[f].missing for _, _, f in self.components
                if PARAMETER_SETS[f].missing}


def variant_file(name: str) -> str:
    """The SSD file of a variant: ``SystemStructure.ssd`` for the nominal one, else
    ``<name>.ssd``."""
    return DEFAULT_FILE if name == NOMINAL_VARIANT else f"{name}.ssd"


def _loop(controller: str, model: str, sensor: bool) -> list[Connection]:
    """Measurements (through the sensor or not) and the reference into the controller, its
    force back to the plant (for the nominal supervisor: exactly the paper's loop)."""
    inputs = INTERFACES[model].input_names
    src = "sensor" if sensor else "plant"
    conns = [Connection("plant", n, "sensor", f"{n}_true") for n in PLANT.output_names] \
        if sensor else []
    conns += [Connection(src, n, controller, n) for n in PLANT.output_names if n in inputs]
    conns += [Connection("trajectory", n, controller, n) for n in TRAJECTORY.output_names]
    conns += [Connection(controller, f"T{d}", "plant", f"T{d}") for d in DOF]
    return conns


#: Scenario -> (description, extra components, extra connections, plant parameter set).
SCENARIOS: dict[str, tuple[str, tuple[tuple[str, str, str], ...], tuple[Connection, ...], str]] = {
    "nominal": ("the paper's case: calm water, exact measurements, unlimited thrust",
                (), (), "plant_nominal.ssv"),
    "current": ("a Gauss-Markov current, unknown to the controller",
                (("environment", ENVIRONMENT.model, "environment_current.ssv"),),
                tuple(Connection("environment", f"vc_{d}", "plant", f"vc_{d}")
                      for d in CURRENT_DOF), "plant_nominal.ssv"),
    "waves": ("first-order wave forces of a JONSWAP sea at the vehicle's position",
              (("environment", ENVIRONMENT.model, "environment_waves.ssv"),),
              tuple([Connection("plant", d, "environment", d) for d in CURRENT_DOF]
                    + [Connection("environment", f"TE{d}", "plant", f"TE{d}") for d in DOF]),
              "plant_nominal.ssv"),
    "noise": ("noisy, quantised measurements with dropouts between plant and controller",
              (("sensor", SENSOR.model, "sensor_noise.ssv"),), (), "plant_nominal.ssv"),
    "saturation": ("thruster limits", (), (), "plant_saturation.ssv"),
    "payload": ("a payload taken on at t = 10 s (the plant's mass changes)", (), (),
                "plant_payload.ssv"),
}

_CONTROLLERS = {  # suffix -> (component, model, parameter set, description)
    "": ("supervisor", SUPERVISOR.model, "supervisor_defaults.ssv", "unfalsified supervisor"),
    "_baseline": ("controller", ADAPTIVE_CONTROLLER.model, "controller_defaults.ssv",
                  "Slotine-Li adaptive baseline"),
}


def _variants() -> dict[str, Variant]:
    out = {}
    for scenario, (what, extra, wiring, plant_set) in SCENARIOS.items():
        for suffix, (comp, model, ctrl_set, who) in _CONTROLLERS.items():
            name = f"{scenario}{suffix}"
            components = (("plant", PLANT.model, plant_set), (comp, model, ctrl_set),
                          ("trajectory", TRAJECTORY.model, "trajectory_circle.ssv")) + extra
            sensor = any(m == SENSOR.model for _, m, _ in extra)
            out[name] = Variant(name, f"{what}; {who}", components,
                                tuple(_loop(comp, model, sensor)) + wiring)
    return out


#: Every variant by name: ``<scenario>`` with the supervisor, ``<scenario>_baseline`` with the
#: Slotine-Li controller in its place.
VARIANTS: dict[str, Variant] = _variants()


def available() -> dict[str, Variant]:
    """The variants whose parameter sets the models can take (written and packed)."""
    return {n: v for n, v in VARIANTS.items() if not v.missing}

"""A loaded system: components, connections and the experiment, as read from an SSD.

These records are what :mod:`auvcosim.ssp.read` returns and what the simulation runs; they hold
no FMI and no XML. Names follow the SSD (``startElement``/``startConnector`` become ``src`` and
``src_var``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..model.variables import ROLE_MODELS

__all__ = [
    "NS",
    "OSP_ANNOTATION",
    "SYSTEM_NAME",
    "DEFAULT_BASE_STEP",
    "DEFAULT_STEPS",
    "DEFAULT_STOP_TIME",
    "Connection",
    "ComponentSpec",
    "SystemSpec",
    "tag",
    "find_roles",
]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)

#: The annotation type of the Open Simulation Platform's step-size hints (read by libcosim).
OSP_ANNOTATION = "com.opensimulationplatform"
SYSTEM_NAME = "AUVUnfalsified"

#: Default communication steps [s] (chosen by measurement, see README "Step sizes").
DEFAULT_BASE_STEP = 1e-3
DEFAULT_STEPS = {"trajectory": 1e-3, "supervisor": 1e-3, "plant": 1e-3}
DEFAULT_STOP_TIME = 20.0


def tag(prefix: str, name: str) -> str:
    """``{namespace}name`` of an element in one of the SSP namespaces of :data:`NS`."""
    return f"{{{NS[prefix]}}}{name}"


@dataclass(frozen=True)
class Connection:
    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


@dataclass
class ComponentSpec:
    name: str
    source: str  # as written in the SSD, relative to the SSD's folder
    model: str  # FMU model name (stem of the source)
    parameters: dict[str, Any] = field(default_factory=dict)  # ParameterBindings, in order
    parameter_origin: dict[str, str] = field(default_factory=dict)  # name -> the file that set it
    connectors: dict[str, str | None] = field(default_factory=dict)  # name -> kind
    step: float | None = None
    parameter_types: dict[str, str] = field(default_factory=dict)  # name -> its SSV type
    connector_types: dict[str, str] = field(default_factory=dict)  # name -> the SSD's type

    def set_parameters(self, values: dict[str, Any], origin: str) -> None:
        """Apply a parameter set on top of the current values, remembering where each came from."""
        self.parameters.update(values)
        self.parameter_origin.update(dict.fromkeys(values, origin))
        for name in values:
            self.parameter_types.pop(name, None)

    def set_typed_parameters(self, values: dict[str, tuple[str, Any]], origin: str) -> None:
        """:meth:`set_parameters` of ``{name: (SSV type, value)}``, keeping each type."""
        self.set_parameters({k: v for k, (_, v) in values.items()}, origin)
        self.parameter_types.update({k: t for k, (t, _) in values.items()})


@dataclass
class SystemSpec:
    """A loaded system: where it came from, its components, connections and experiment."""

    path: Path  # the SSD file
    components: dict[str, ComponentSpec]
    connections: list[Connection]
    start_time: float = 0.0
    stop_time: float = DEFAULT_STOP_TIME
    base_step: float = DEFAULT_BASE_STEP
    _tmp: Any = None  # keeps an extracted .ssp alive
    origin: Path | None = None  # what the user named: the .ssp, .ssd or folder
    variant: str = "nominal"  # the SSD's variant (file stem; nominal: SystemStructure.ssd)
    description: str = ""  # the ssd:System element's description

    @property
    def root(self) -> Path:
        return self.path.parent

    @property
    def is_archive(self) -> bool:
        """True if the system was read from an extracted ``.ssp`` archive."""
        return self._tmp is not None

    def roles(self) -> dict[str, str]:
        """Role (``plant``, ``controller``, ``trajectory``) -> the component that plays it,
        found by its FMU model (:func:`find_roles`)."""
        return find_roles({n: c.model for n, c in self.components.items()})

    def close(self) -> None:
        """Remove the extracted archive now (it is also removed when the spec is collected)."""
        if self._tmp is not None:
            self._tmp.cleanup()


def find_roles(models: dict[str, str] | Any) -> dict[str, str]:
    """Role -> component name, from ``{component: FMU model}``: for each role of
    :data:`~auvcosim.model.variables.ROLE_MODELS`, the first component (in the system's order)
    whose model is the role's first model that the system has; roles no component plays are
    absent."""
    out: dict[str, str] = {}
    for role, role_models in ROLE_MODELS.items():
        for model in role_models:
            name = next((n for n, m in models.items() if m == model), None)
            if name is not None:
                out[role] = name
                break
    return out

"""SSP 1.0: the closed loop's system description, read, written and packed (the file format
only; what each variant is comes from :mod:`auvcosim.scenarios`).

* :mod:`~auvcosim.ssp.system`: the loaded system's records (components, connections, experiment);
* :mod:`~auvcosim.ssp.read`: load an ``.ssp``, ``.ssd`` or folder; the one FMU search order;
* :mod:`~auvcosim.ssp.write`: generate the SSDs and SSVs from the variable tables;
* :mod:`~auvcosim.ssp.pack`: the ``.ssp`` archive (``auvcosim pack``).
"""

from __future__ import annotations

from ..scenarios.catalogue import VARIANTS
from .read import load_system, locate_fmu, read_ssv, validate_schema, variants
from .system import ComponentSpec, Connection, SystemSpec
from .write import CONNECTIONS, write_ssd, write_ssv, write_system_folder

__all__ = [
    "ComponentSpec",
    "Connection",
    "SystemSpec",
    "CONNECTIONS",
    "load_system",
    "variants",
    "VARIANTS",
    "locate_fmu",
    "read_ssv",
    "validate_schema",
    "write_ssd",
    "write_ssv",
    "write_system_folder",
]

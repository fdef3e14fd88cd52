"""SSP 1.0: the closed loop's system description, read, written and packed (the file format
only; what each variant is comes from :mod:`auvcosim.scenarios`).

* :mod:`~auvcosim.ssp.system`: the loaded system's records (components, connections, experiment);
* :mod:`~auvcosim.ssp.read`: load an ``.ssp``, ``.ssd`` or folder; the one FMU search order;
* :mod:`~auvcosim.ssp.write`: generate the SSDs and SSVs from the variable tables;
* :mod:`~auvcosim.ssp.pack`: the ``.ssp`` archive (``auvcosim pack``).
"""

from __future__ import annotations

import importlib
from typing import Any

#: Where each name of the package lives. They are imported on first use (PEP 562), so that
#: importing one module of the package (``auvcosim.ssp.system``, which the scenario catalogue
#: needs) does not import the reader and writer, which need the catalogue in turn.
_EXPORTS = {
    "ComponentSpec": "system", "Connection": "system", "SystemSpec": "system",
    "CONNECTIONS": "write", "write_ssd": "write", "write_ssv": "write",
    "write_system_folder": "write",
    "load_system": "read", "variants": "read", "locate_fmu": "read", "read_ssv": "read",
    "validate_schema": "read",
}

__all__ = ["ComponentSpec", "Connection", "SystemSpec", "CONNECTIONS", "load_system", "variants",
           "VARIANTS", "locate_fmu", "read_ssv", "validate_schema", "write_ssd", "write_ssv",
           "write_system_folder"]


def __getattr__(name: str) -> Any:
    if name == "VARIANTS":
        from ..scenarios.catalogue import VARIANTS

        return VARIANTS
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

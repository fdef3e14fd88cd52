"""FMU files: read a model description and check it against what a system expects.

Shared by the SSP packer (:mod:`auvcosim.ssp.pack`) and the FMI engine
(:mod:`auvcosim.cosim.fmi`); it loads no FMU binary.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import FmuError

__all__ = ["read_model_description", "check_connectors"]


def read_model_description(path: Path, component: str) -> Any:
    """The FMU's model description (fmpy's ``ModelDescription``); it must be an FMI 2.0
    co-simulation FMU. Raises :class:`~auvcosim.errors.FmuError` naming the component."""
    from fmpy import read_model_description as fmpy_read

    try:
        md = fmpy_read(str(path), validate=False)
    except zipfile.BadZipFile:
        raise FmuError(f"component {component}: {path} is not an FMU (zip) archive") from None
    except Exception as exc:  # noqa: BLE001 - fmpy raises bare Exception for a bad description
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise FmuError(f"component {component}: {path}: unreadable model description ({msg})") \
            from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise FmuError(f"component {component}: {path} is not an FMI 2.0 co-simulation FMU "
                       f"(fmiVersion {md.fmiVersion})")
    return md


def check_connectors(component: str, connectors: Mapping[str, str | None], md: Any,
                     path: Path) -> None:
    """Every SSD connector of ``component`` must be a variable of the FMU with the same
    causality."""
    variables = {v.name: v for v in md.modelVariables}
    for name, kind in connectors.items():
        v = variables.get(name)
        if v is None:
            raise FmuError(f"component {component}: connector {name!r} is not a variable of "
                           f"{path}")
        if kind is not None and v.causality != kind:
            raise FmuError(f"component {component}: connector {name} is an {kind} in the SSD "
                           f"but an {v.causality} in {path}")

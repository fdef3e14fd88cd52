"""What the package ships besides its code, and the optional extras it can do without.

**Package data.** The FMU sources (``fmu_src/``: the pythonfmu scripts and ``c/``) and the
closed loop's system (``ssp/``: the variants' SSDs, ``resources/`` with the parameter sets,
``campaigns/``) are kept once, at the top of the repository. A wheel carries a copy of both in
``auvcosim/data/`` (the build step in ``setup.py`` puts them there), read here with
:mod:`importlib.resources`; a source checkout (an editable install, or ``src/`` on the path)
has no ``auvcosim/data/`` and reads them at the top of the checkout. Either way
:func:`fmu_sources` and :func:`system` give a real folder, so every command that takes a
SYSTEM defaults to the packaged one, never to the current folder.

**Extras.** The core install simulates, verifies and builds the pythonfmu FMUs. The C FMUs need
the ``c`` extra (the zig toolchain of ``ziglang``); campaigns and the study need ``campaign``
(``dask[distributed]`` and ``pyarrow``). :func:`require` refuses a command whose extra is
missing with one line naming it (:class:`~auvcosim.errors.MissingExtraError`, exit 2), before
the command writes anything.
"""

from __future__ import annotations

import importlib.util
from importlib import resources
from pathlib import Path

from .errors import InputError, MissingExtraError

__all__ = ["DATA_FOLDERS", "EXTRAS", "data_folder", "fmu_sources", "c_sources", "system",
           "bank_study_spec", "require"]

#: The folders shipped as package data (the names they have at the top of the repository).
DATA_FOLDERS: tuple[str, ...] = ("fmu_src", "ssp")

#: Optional extra -> the modules it installs that a command imports.
EXTRAS: dict[str, tuple[str, ...]] = {
    "c": ("ziglang",),
    "campaign": ("distributed", "pyarrow"),
}

#: The top of a source checkout (``src/auvcosim/packaged.py`` -> the repository).
_CHECKOUT = Path(__file__).resolve().parents[2]


def data_folder(name: str) -> Path:
    """The folder ``name`` (one of :data:`DATA_FOLDERS`): the wheel's package data, else the
    top of the source checkout this module runs from."""
    if name not in DATA_FOLDERS:
        raise ValueError(f"{name!r} is not package data (known: {', '.join(DATA_FOLDERS)})")
    shipped = resources.files("auvcosim") / "data" / name
    if isinstance(shipped, Path) and shipped.is_dir():
        return shipped
    checkout = _CHECKOUT / name
    if (_CHECKOUT / "pyproject.toml").is_file() and checkout.is_dir():
        return checkout
    raise InputError(f"{shipped}: the packaged {name}/ folder is missing (a broken install of "
                     "auvcosim; reinstall it)")


def fmu_sources() -> Path:
    """The FMU sources: ``<Model>.py`` per pythonfmu FMU and ``c/`` for the C FMUs."""
    return data_folder("fmu_src")


def c_sources() -> Path:
    """The C FMU sources (``fmu_src/c``)."""
    return fmu_sources() / "c"


def system() -> Path:
    """The packaged system: the folder with ``SystemStructure.ssd`` and its variants."""
    return data_folder("ssp")


def bank_study_spec() -> Path:
    """The campaign spec of the bank-size study (``ssp/campaigns/bank_study.toml``)."""
    return system() / "campaigns" / "bank_study.toml"


def require(extra: str, what: str) -> None:
    """Refuse ``what`` (e.g. "building the C FMUs") unless the modules of ``extra`` are
    installed."""
    missing = [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]
    if missing:
        raise MissingExtraError(f"{what} needs the '{extra}' extra ({', '.join(missing)} not "
                                f"installed): pip install 'auvcosim[{extra}]'")

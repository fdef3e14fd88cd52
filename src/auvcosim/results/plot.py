"""``auvcosim plot``: variables of a result file against time, one panel each (matplotlib Agg).

Reads what :mod:`auvcosim.results.writers` writes: a ``.csv`` (``time`` first, then
``component.variable``; a trailing ``# INCOMPLETE`` marker is skipped and shown in the title)
or a ``.mat`` (``n x 1`` or ``1 x n`` columns, ``names`` with the dotted names). Variables are
names or shell patterns (:func:`fnmatch.fnmatchcase`); without any, the positions
(``*.x *.y *.z *.psi``), else every column.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from fnmatch import fnmatchcase
from pathlib import Path

import numpy as np

from ..errors import SettingError
from .select import unmatched

__all__ = ["read_result", "plot_result", "DEFAULT_PATTERNS"]

DEFAULT_PATTERNS = ("*.x", "*.y", "*.z", "*.psi")
#: Most panels in one figure (a pattern that matches more is refused with a hint).
MAX_PANELS = 24


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], str | None]:
    with path.open(newline="") as f:
        lines = f.read().splitlines()
    marker = next((ln[1:].strip() for ln in lines if ln.startswith("#")), None)
    rows = [r for r in csv.reader(ln for ln in lines if ln and not ln.startswith("#"))]
    if not rows:
        raise SettingError(f"{path}: empty result file")
    names = rows[0]
    try:
        values = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float)
    except ValueError as exc:
        raise SettingError(f"{path}: not a result CSV ({exc})") from None
    values = values.reshape(-1, len(names))
    return {n: values[:, j] for j, n in enumerate(names)}, marker


def _read_mat(path: Path) -> tuple[dict[str, np.ndarray], str | None]:
    from scipy.io import loadmat

    try:
        m = loadmat(path)
    except (ValueError, OSError, TypeError) as exc:
        raise SettingError(f"{path}: not a MAT file ({exc})") from None
    if "names" not in m:
        raise SettingError(f"{path}: no 'names' variable (not written by auvcosim)")
    names = [str(np.asarray(n).ravel()[0]).strip() for n in np.asarray(m["names"]).ravel()]
    data = {n: np.asarray(m[n.replace(".", "_")], dtype=float).ravel() for n in names
            if n.replace(".", "_") in m}
    failure = m.get("failure")
    return data, (str(np.asarray(failure).ravel()[0]) if failure is not None else None)


def read_result(path: Path) -> tuple[dict[str, np.ndarray], str | None]:
    """``(column -> values, the INCOMPLETE marker or None)`` of a result file."""
    path = Path(path)
    if not path.is_file():
        raise SettingError(f"{path}: no such result file")
    if path.suffix == ".csv":
        return _read_csv(path)
    if path.suffix == ".mat":
        return _read_mat(path)
    raise SettingError(f"{path}: a result file is .csv or .mat")


def plot_result(path: Path, patterns: Sequence[str] = (), out: Path | None = None) -> Path:
    """Plot the variables of ``path`` that match ``patterns`` into ``out`` (default: ``path``
    with ``.png``); returns ``out``. A pattern that matches nothing is a
    :class:`~auvcosim.errors.SettingError` naming it and the file."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    data, marker = read_result(Path(path))
    if "time" not in data:
        raise SettingError(f"{path}: no time column")
    names = [n for n in data if n != "time"]
    missing = unmatched(names, patterns)
    if missing:
        have = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
        raise SettingError(f"{missing[0]}: no such variable in {path} (have {have})")
    chosen = [n for n in names if any(fnmatchcase(n, p) for p in patterns)] if patterns else \
        ([n for n in names if any(fnmatchcase(n, p) for p in DEFAULT_PATTERNS)] or names)
    if len(chosen) > MAX_PANELS:
        raise SettingError(f"{' '.join(patterns) or 'every column'}: {len(chosen)} variables "
                           f"in {path}, more than {MAX_PANELS} panels; name fewer")
    out = Path(out) if out is not None else Path(path).with_suffix(".png")
    fig = Figure(figsize=(8.0, 1.0 + 1.6 * len(chosen)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(chosen), 1, sharex=True, squeeze=False)[:, 0]
    t = data["time"]
    for ax, name in zip(axes, chosen, strict=True):
        ax.plot(t, data[name], lw=1.0, drawstyle="steps-post" if _whole(data[name]) else
                "default")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    title = Path(path).name + (f" ({marker})" if marker else "")
    fig.suptitle(title)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    return out


def _whole(values: np.ndarray) -> bool:
    """Integer-valued (a discrete output such as ``selected``): drawn as steps."""
    finite = values[np.isfinite(values)]
    return bool(len(finite)) and bool(np.all(finite == np.round(finite)))

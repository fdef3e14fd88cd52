"""Result arrays: CSV/MAT files and the summary metrics of the interface contract."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..files import write_atomic
from ..model.parameters import PARAMETER_ORDER
from ..model.variables import DOF

__all__ = [
    "write_csv",
    "read_csv",
    "write_mat",
    "write_results",
    "tracking_error",
    "settle_time",
    "summary",
    "CONTROLLER_MODELS",
    "controller_component",
    "write_summary",
    "jsonable",
    "write_json",
]


def _names(data: np.ndarray) -> tuple[str, ...]:
    names = data.dtype.names
    if names is None:
        raise ValueError("a result is a structured array with named columns")
    return names


def write_csv(data: np.ndarray, path: Path, comment: str | None = None) -> None:
    """``time`` first, then ``component.variable``; a failed run adds a ``# comment`` line last."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = _names(data)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        arr = np.column_stack([data[n] for n in names]) if len(data) else np.zeros((0, 0))
        for row in arr:
            w.writerow([repr(float(v)) for v in row])
        if comment:
            f.write(f"# {comment}\n")


def read_csv(path: Path) -> np.ndarray:
    """Read a result CSV written by :func:`write_csv` into a structured array."""
    with Path(path).open() as f:
        lines = [ln for ln in f if not ln.startswith("#")]
    names = next(csv.reader([lines[0]]))
    rows = [[float(v) for v in r] for r in csv.reader(lines[1:])]
    values = np.array(rows).reshape(-1, len(names))
    out = np.empty(len(values), dtype=[(n, float) for n in names])
    for i, n in enumerate(names):
        out[n] = values[:, i]
    return out.view(np.recarray)


def write_mat(data: np.ndarray, path: Path, failure: str | None = None) -> None:
    """MATLAB file: one variable per column (dots become underscores) plus ``names``."""
    from scipy.io import savemat

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = _names(data)
    out: dict[str, object] = {n.replace(".", "_"): np.asarray(data[n]) for n in names}
    out["names"] = np.array(names, dtype=object)
    if failure:
        out["failure"] = failure
    savemat(path, out)


def write_results(data: np.ndarray, path: Path, failure: str | None = None) -> None:
    """By extension: ``.csv`` or ``.mat``."""
    path = Path(path)
    if path.suffix == ".mat":
        write_mat(data, path, failure)
    elif path.suffix == ".csv":
        write_csv(data, path, failure and f"INCOMPLETE: {failure}")
    else:
        raise ValueError(f"output file {path}: extension must be .csv or .mat")


def tracking_error(data: np.ndarray) -> np.ndarray:
    """``eta_des - eta`` per DOF, shape (len(data), 4)."""
    return np.column_stack(
        [data[f"trajectory.{d}_des"] - data[f"plant.{d}"] for d in DOF]
    )


def settle_time(t: np.ndarray, err_norm: np.ndarray, threshold: float) -> float | None:
    """First time after which ``err_norm`` stays below ``threshold`` (None if never)."""
    above = np.nonzero(err_norm >= threshold)[0]
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


#: FMU models that play the controller's role in a closed loop.
CONTROLLER_MODELS = ("UnfalsifiedSupervisor", "AdaptiveController")


def controller_component(models: Mapping[str, str] | None) -> str:
    """The component whose model is a controller (``supervisor`` if none is named)."""
    for name, model in (models or {}).items():
        if model in CONTROLLER_MODELS:
            return name
    return "supervisor"


def _switches(data: np.ndarray, controller: str) -> tuple[list[float], np.ndarray | None]:
    """Times at which the candidate in the loop changed: its bank row (``selected``, and
    ``selected_x..psi`` per DOF) or its parameters (a continuous candidate has no row). A
    controller without a bank (the adaptive baseline, no ``selected``) has no switches."""
    col = f"{controller}.selected"
    if col not in _names(data):
        return [], None
    sel = data[col]
    names = [col, *(f"{controller}.selected_{d}" for d in DOF),
             *(f"{controller}.{p}_hat" for p in PARAMETER_ORDER)]
    cols = np.column_stack([data[n] for n in names if n in _names(data)])
    idx = np.nonzero(np.any(np.diff(cols, axis=0) != 0, axis=1))[0] + 1
    return [float(data["time"][i]) for i in idx], sel


def summary(data: np.ndarray, wall_time_s: float | None = None, window: float = 5.0,
            controller: str = "supervisor") -> dict:
    """The contract's summary metrics of a closed-loop result; ``controller`` is the
    component that computes the force (for a controller without a bank, ``selected`` is
    None and there are no switches)."""
    t = data["time"]
    err = tracking_error(data)
    norm = np.linalg.norm(err, axis=1)
    switch_times, sel = _switches(data, controller)
    last = t >= t[-1] - window
    out = {
        "selected": int(sel[-1]) if sel is not None else None,
        "selected_per_dof": {d: int(data[f"{controller}.selected_{d}"][-1]) for d in DOF
                             if f"{controller}.selected_{d}" in _names(data)},
        "estimates": {p: float(data[f"{controller}.{p}_hat"][-1]) for p in PARAMETER_ORDER},
        "n_switches": len(switch_times),
        "switch_times": switch_times,
        "settle_time_0_1m": settle_time(t, norm, 0.1),
        "settle_time_1cm": settle_time(t, norm, 0.01),
        "steady_error_rms": {d: float(np.sqrt(np.mean(err[last, i] ** 2)))
                             for i, d in enumerate(DOF)},
        "peak_force": {d: float(np.max(np.abs(data[f"{controller}.T{d}"]))) for d in DOF},
        "final_time": float(t[-1]),
        "wall_time_s": wall_time_s,
    }
    return out


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy arrays and scalars, tuples, paths and complex numbers turned into
    what JSON holds; a non-finite float becomes ``null`` (the one JSON sanitizer)."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": jsonable(float(obj.real)), "im": jsonable(float(obj.imag))}
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(obj: Any, path: Path, indent: int = 2) -> Path:
    """:func:`jsonable` of ``obj`` written atomically to ``path`` (folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, json.dumps(jsonable(obj), indent=indent) + "\n")


def write_summary(summary_: dict[str, Any], path: Path) -> None:
    """The summary JSON of a run."""
    write_json(summary_, path)

"""Result arrays: CSV/MAT files and the summary metrics of the interface contract.

The summary finds the plant, the controller and the trajectory by their FMU model (their
*role*), whatever the components are called, and computes the keys whose roles the system has
(:data:`SUMMARY_ROLES`). :class:`Summary` accumulates them block by block as a run streams its
rows; :func:`summary` does it for a result in memory.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..files import write_atomic
from ..model.parameters import PARAMETER_ORDER
from ..model.variables import DOF, INTERFACES, ROLE_MODELS
from ..ssp.system import find_roles
from .writers import CsvWriter, MatWriter

__all__ = [
    "write_csv",
    "read_csv",
    "write_mat",
    "write_results",
    "tracking_error",
    "settle_time",
    "result_roles",
    "with_role_names",
    "roles_from_columns",
    "SUMMARY_ROLES",
    "Summary",
    "summary",
    "CONTROLLER_MODELS",
    "controller_component",
    "write_summary",
    "jsonable",
    "write_json",
    "write_rows",
]


def _names(data: np.ndarray) -> tuple[str, ...]:
    names = data.dtype.names
    if names is None:
        raise ValueError("a result is a structured array with named columns")
    return names


def _block(data: np.ndarray) -> np.ndarray:
    names = _names(data)
    return np.column_stack([data[n] for n in names]) if len(data) else np.zeros((0, len(names)))


def write_csv(data: np.ndarray, path: Path, comment: str | None = None) -> None:
    """``time`` first, then ``component.variable``; a failed run adds a ``# comment`` line last.
    Written atomically (:class:`~auvcosim.results.writers.CsvWriter`, folders created)."""
    writer = CsvWriter(Path(path))
    writer.begin(_names(data), len(data))
    try:
        writer.rows(_block(data))
        if comment:
            writer._file.write(f"# {comment}\n".encode())  # type: ignore[union-attr]
        writer.finish()
    except BaseException:
        writer.discard()
        raise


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
    """MATLAB file: one ``N x 1`` variable per column (dots become underscores) plus ``names``
    (and ``failure``), as scipy's ``savemat(..., oned_as="column")`` writes them; atomically,
    through
    :class:`~auvcosim.results.writers.MatWriter`."""
    writer = MatWriter(Path(path))
    writer.begin(_names(data), len(data))
    try:
        writer.rows(_block(data))
        writer.finish(failure)
    except BaseException:
        writer.discard()
        raise


def write_results(data: np.ndarray, path: Path, failure: str | None = None) -> None:
    """By extension: ``.csv`` or ``.mat``."""
    path = Path(path)
    if path.suffix == ".mat":
        write_mat(data, path, failure)
    elif path.suffix == ".csv":
        write_csv(data, path, failure and f"INCOMPLETE: {failure}")
    else:
        raise ValueError(f"output file {path}: extension must be .csv or .mat")


def result_roles(data: np.ndarray, components: Mapping[str, str] | None = None
                 ) -> dict[str, str]:
    """Role (``plant``, ``controller``, ``trajectory``) -> component name in a result: from
    ``components`` (component -> FMU model, a result's ``extra["models"]``), else from
    the columns (the first component that has every output of one of the role's models)."""
    if components:
        return find_roles(components)
    return roles_from_columns(_names(data))


def roles_from_columns(columns: Sequence[str]) -> dict[str, str]:
    """Roles found by their outputs: ``c`` plays ``plant`` if every ``c.<AuvPlant output>``
    is a column (for a role of several models, :data:`~auvcosim.model.variables.ROLE_MODELS`,
    the first model that some component matches)."""
    have = set(columns)
    prefixes = list(dict.fromkeys(c.rpartition(".")[0] for c in columns if "." in c))
    out = {}
    for role, models in ROLE_MODELS.items():
        for model in models:
            outputs = INTERFACES[model].output_names
            match = next((p for p in prefixes if all(f"{p}.{o}" in have for o in outputs)),
                         None)
            if match is not None:
                out[role] = match
                break
    return out


def with_role_names(data: np.ndarray, roles: Mapping[str, str]) -> np.ndarray:
    """A copy of ``data`` whose columns are named by role (``plant.x`` for ``my-plant.x``)."""
    rename = {name: role for role, name in roles.items()}
    names = []
    for col in _names(data):
        comp, dot, var = col.rpartition(".")
        names.append(f"{rename[comp]}.{var}" if dot and comp in rename else col)
    out = np.array(data, copy=True)
    out.dtype.names = tuple(names)
    return out


def tracking_error(data: np.ndarray, roles: Mapping[str, str] | None = None) -> np.ndarray:
    """``eta_des - eta`` per DOF, shape (len(data), 4)."""
    r = dict(roles) if roles is not None else result_roles(data)
    return np.column_stack(
        [data[f"{r['trajectory']}.{d}_des"] - data[f"{r['plant']}.{d}"] for d in DOF]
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


#: The roles each summary key needs; a key whose roles the system lacks is left out.
SUMMARY_ROLES: dict[str, tuple[str, ...]] = {
    "selected": ("controller",),
    "selected_per_dof": ("controller",),
    "estimates": ("controller",),
    "n_switches": ("controller",),
    "switch_times": ("controller",),
    "settle_time_0_1m": ("plant", "trajectory"),
    "settle_time_1cm": ("plant", "trajectory"),
    "steady_error_rms": ("plant", "trajectory"),
    "peak_force": ("controller",),
    "final_time": (),
    "wall_time_s": (),
}
_THRESHOLDS = {"settle_time_0_1m": 0.1, "settle_time_1cm": 0.01}
#: The columns (``<component>.<name>``) a component needs to play its role in the summary.
_ROLE_COLUMNS: dict[str, tuple[str, ...]] = {
    "plant": DOF,
    "controller": tuple(f"T{d}" for d in DOF),
    "trajectory": tuple(f"{d}_des" for d in DOF),
}


class _Settle:
    """:func:`settle_time` over blocks: the time of the row after the last one above."""

    def __init__(self, threshold: float):
        self.threshold = threshold
        self.first: float | None = None
        self.ever_above = False
        self.after: float | None = None
        self.pending = False  # the last row seen was above: the next row's time is the answer

    def rows(self, t: np.ndarray, norm: np.ndarray) -> None:
        if self.first is None:
            self.first = float(t[0])
        above = np.nonzero(norm >= self.threshold)[0]
        if len(above):
            j = int(above[-1])
            self.ever_above = True
            self.pending = j == len(t) - 1
            self.after = None if self.pending else float(t[j + 1])
        elif self.pending:
            self.after, self.pending = float(t[0]), False

    def value(self) -> float | None:
        return self.after if self.ever_above else self.first


class Summary:
    """The contract's summary metrics, accumulated block by block (a
    :class:`~auvcosim.cosim.sink.RowConsumer`): memory bounded by the ``window`` of the
    steady error, whatever the length of the run.

    ``roles`` maps a role to its component (:func:`auvcosim.ssp.system.find_roles`); without
    it the roles are found from the columns. Keys whose roles are missing are left out
    (:data:`SUMMARY_ROLES`).

    A *switch* is any change of the candidate in the loop from one row to the next: its bank
    row (``selected``, and ``selected_x .. selected_psi`` per DOF) or its parameters
    (``M11_hat .. D44_hat``: a continuous candidate has no row). A controller without a bank
    (the adaptive baseline: no ``selected``) has ``selected`` None and no switches.
    """

    def __init__(self, roles: Mapping[str, str] | None = None, window: float = 5.0):
        self.roles = dict(roles) if roles is not None else None
        self.window = window
        self.n = 0

    def begin(self, columns: Sequence[str], n_rows: int) -> None:
        roles = self.roles if self.roles is not None else roles_from_columns(columns)
        index = {c: i for i, c in enumerate(columns)}
        self.columns = list(columns)
        self.have = {r: n for r, n in roles.items()
                     if r in _ROLE_COLUMNS and all(f"{n}.{c}" in index for c in _ROLE_COLUMNS[r])}
        ctrl, pl, tr = (self.have.get(r) for r in ("controller", "plant", "trajectory"))
        col = {} if ctrl is None else {c[len(ctrl) + 1:]: i for c, i in index.items()
                                       if c.startswith(f"{ctrl}.")}
        self.sel_col = col.get("selected")
        self.dof_cols = {d: col[f"selected_{d}"] for d in DOF if f"selected_{d}" in col}
        hats = [col.get(f"{p}_hat") for p in PARAMETER_ORDER]
        self.hat_cols = [int(c) for c in hats if c is not None] if None not in hats else []
        self.loop_cols = ([self.sel_col, *self.dof_cols.values(), *self.hat_cols]
                          if self.sel_col is not None else [])
        self.force_cols = [col[f"T{d}"] for d in DOF] if ctrl else []
        self.err_cols = ([(index[f"{tr}.{d}_des"], index[f"{pl}.{d}"]) for d in DOF]
                         if pl and tr else [])
        self.settle = {k: _Settle(v) for k, v in _THRESHOLDS.items()}
        self.tail_t: list[np.ndarray] = []
        self.tail_err: list[np.ndarray] = []
        self.switch_times: list[float] = []
        self.prev_loop: np.ndarray | None = None
        self.peak = np.zeros(len(self.force_cols))
        self.last = np.zeros(len(columns))
        self.n = 0

    def rows(self, block: np.ndarray) -> None:
        if not len(block):
            return
        t = block[:, 0]
        self.n += len(block)
        self.last = block[-1].copy()
        if self.loop_cols:
            loop = block[:, self.loop_cols]
            if self.prev_loop is None:  # the first row has no predecessor
                changed = np.any(loop[1:] != loop[:-1], axis=1)
                times = t[1:][changed]
            else:
                before = np.concatenate([self.prev_loop[None, :], loop[:-1]])
                times = t[np.any(loop != before, axis=1)]
            self.switch_times += [float(x) for x in times]
            self.prev_loop = loop[-1].copy()
        if self.force_cols:
            self.peak = np.maximum(self.peak, np.max(np.abs(block[:, self.force_cols]), axis=0))
        if self.err_cols:
            err = np.column_stack([block[:, a] - block[:, b] for a, b in self.err_cols])
            norm = np.linalg.norm(err, axis=1)
            for s in self.settle.values():
                s.rows(t, norm)
            self.tail_t.append(t.copy())
            self.tail_err.append(err)
            self._trim(float(t[-1]))

    def _trim(self, latest: float) -> None:
        """Drop the blocks that end before ``latest - window`` (never in the last window)."""
        while len(self.tail_t) > 1 and self.tail_t[0][-1] < latest - self.window:
            self.tail_t.pop(0)
            self.tail_err.pop(0)

    def result(self, wall_time_s: float | None = None) -> dict[str, Any]:
        """The summary so far (keys in :data:`SUMMARY_ROLES` order)."""
        out: dict[str, Any] = {}
        if not self.n:
            return {"wall_time_s": wall_time_s}
        if self.force_cols:
            out["selected"] = int(self.last[self.sel_col]) if self.sel_col is not None else None
            out["selected_per_dof"] = {d: int(self.last[c]) for d, c in self.dof_cols.items()}
            if self.hat_cols:
                out["estimates"] = {p: float(self.last[c])
                                    for p, c in zip(PARAMETER_ORDER, self.hat_cols, strict=True)}
            out["n_switches"] = len(self.switch_times)
            out["switch_times"] = list(self.switch_times)
        if self.err_cols:
            for key, s in self.settle.items():
                out[key] = s.value()
            t, err = np.concatenate(self.tail_t), np.concatenate(self.tail_err)
            last = t >= t[-1] - self.window
            out["steady_error_rms"] = {d: float(np.sqrt(np.mean(err[last, i] ** 2)))
                                       for i, d in enumerate(DOF)}
        if self.force_cols:
            out["peak_force"] = {d: float(v) for d, v in zip(DOF, self.peak, strict=True)}
        out["final_time"] = float(self.last[0])
        out["wall_time_s"] = wall_time_s
        return out


def summary(data: np.ndarray, wall_time_s: float | None = None, window: float = 5.0,
            roles: Mapping[str, str] | None = None, controller: str | None = None) -> dict:
    """The contract's summary metrics of a result (see :class:`Summary`): ``roles`` (role ->
    component) default to those of the columns (:func:`roles_from_columns`); ``controller``
    names the component that computes the force, if the columns would not tell."""
    found = dict(roles) if roles is not None else result_roles(data)
    if controller is not None:
        found["controller"] = controller
    acc = Summary(found, window)
    acc.begin(_names(data), len(data))
    acc.rows(_block(data))
    return acc.result(wall_time_s)


#: FMU models that play the controller's role in a closed loop.
CONTROLLER_MODELS = ROLE_MODELS["controller"]


def controller_component(models: Mapping[str, str] | None) -> str:
    """The component whose model is a controller (``supervisor`` if none is named)."""
    return find_roles(models or {}).get("controller", "supervisor")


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


def write_rows(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """A table (one dict a row, the first row's keys the header) as CSV, atomically."""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    return write_atomic(Path(path), buf.getvalue())


def write_summary(summary_: dict[str, Any], path: Path) -> None:
    """The summary JSON of a run."""
    write_json(summary_, path)

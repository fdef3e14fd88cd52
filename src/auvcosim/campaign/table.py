"""The result table of a campaign: one row per run, its journal, and ``runs.csv`` /
``runs.parquet``.

Columns, in order: ``run_id``, ``index`` (position in the spec's expansion), every factor (named
by its spec key, e.g. ``supervisor.seed``), ``status`` (``ok``; ``failed``: the run itself failed,
``message`` says where; ``error``: the task was lost outside the run, e.g. its worker died
repeatedly), ``message``, then the metrics of :data:`METRICS` (empty for a run that did not
complete), ``final_time`` (how far the run got), ``wall_time_s`` and ``worker``.

The metrics are those of :func:`auvcosim.results.summary.summary` (selected candidate, number
of switches, settle times, steady rms error and peak force per DOF), the selected candidate's
estimates ``est_<p>``, and ``estimate_distance``: the distance of the estimates to the plant's
own parameters, each difference divided by the width of the supervisor's bounds,
``||(theta_hat - theta) / (theta_max - theta_min)||_2`` (0 = the exact plant).

The journal (``runs.jsonl``) is appended one line per run as results arrive and flushed to
disk, so a client killed mid-campaign loses only the runs in flight; a torn last line is
ignored, and any other line that is not a row is refused with its line number
(:meth:`Journal.read`). The tables are written from it at the end, atomically, in the spec's
order, so the same spec gives the same table however the runs were scheduled (``wall_time_s``
and ``worker`` aside).
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import SettingError, one_line
from ..files import write_atomic
from ..model.parameters import PARAMETER_ORDER
from ..model.variables import DOF
from ..results.summary import jsonable

__all__ = ["METRICS", "TIMING", "Journal", "columns", "metrics_of", "write_tables", "STATUS"]

STATUS = ("ok", "failed", "error")

#: Metric columns and their types.
METRICS: dict[str, type] = {
    "selected": int, "n_switches": int,
    "settle_time_0_1m": float, "settle_time_1cm": float,
    **{f"steady_rms_{d}": float for d in DOF},
    **{f"peak_force_{d}": float for d in DOF},
    "estimate_distance": float,
    **{f"est_{p}": float for p in PARAMETER_ORDER},
}
#: Columns that differ between two runs of the same spec (scheduling, machine load).
TIMING = ("wall_time_s", "worker")


def columns(factors: Sequence[str]) -> list[str]:
    """The table's columns for a campaign with these factors."""
    return ["run_id", "index", *factors, "status", "message", *METRICS, "final_time",
            *TIMING]


def metrics_of(summ: Mapping[str, Any], nominal: Mapping[str, float] | None,
               bounds: Mapping[str, tuple[float, float]] | None) -> dict[str, Any]:
    """The metric columns of one completed run from its summary (empty where the system lacks
    the role a metric needs, :data:`auvcosim.results.summary.SUMMARY_ROLES`); ``nominal``
    (the plant's own parameters) and ``bounds`` (the supervisor's) give
    ``estimate_distance``."""
    def per_dof(key: str) -> dict[str, Any]:
        return summ.get(key) or {}

    estimates = summ.get("estimates") or {}
    out: dict[str, Any] = {
        "selected": summ.get("selected"), "n_switches": summ.get("n_switches"),
        "settle_time_0_1m": summ.get("settle_time_0_1m"),
        "settle_time_1cm": summ.get("settle_time_1cm"),
        **{f"steady_rms_{d}": per_dof("steady_error_rms").get(d) for d in DOF},
        **{f"peak_force_{d}": per_dof("peak_force").get(d) for d in DOF},
        "estimate_distance": None,
        **{f"est_{p}": estimates.get(p) for p in PARAMETER_ORDER},
    }
    if nominal is not None and bounds is not None and estimates:
        out["estimate_distance"] = sum(
            ((estimates[p] - nominal[p]) / (bounds[p][1] - bounds[p][0])) ** 2
            for p in PARAMETER_ORDER) ** 0.5
    return out


class Journal:
    """``runs.jsonl``: one JSON row per finished run, appended and flushed as it arrives."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def read(self) -> dict[str, dict[str, Any]]:
        """run id -> its row (the last line wins). A torn last line (no newline: a writer
        killed mid-line) is ignored; any other line that is not a row (not UTF-8, not JSON,
        not an object with a ``run_id``) is refused, :class:`~auvcosim.errors.SettingError`
        naming the file and the line's number, rather than skipped (its run would silently
        run again, or a hand-edited journal would be half read)."""
        rows: dict[str, dict[str, Any]] = {}
        if not self.path.exists():
            return rows
        if not self.path.is_file():
            raise SettingError(f"{self.path}: the journal is not a regular file")
        lines = self.path.read_bytes().split(b"\n")
        for number, raw in enumerate(lines[:-1], start=1):  # lines[-1]: torn, or b""
            row = self._row(number, raw)
            rows[row["run_id"]] = row
        return rows

    def _row(self, number: int, raw: bytes) -> dict[str, Any]:
        where = f"{self.path} line {number}"
        fix = "; remove the line, or run without --resume (every run again)"
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise SettingError(f"{where}: not UTF-8 text (byte {exc.start}){fix}") from None
        try:
            row = json.loads(text, parse_constant=_no_constant)
        except ValueError as exc:
            raise SettingError(f"{where}: not a JSON row ({one_line(str(exc))}){fix}") \
                from None
        if not isinstance(row, dict) or not isinstance(row.get("run_id"), str):
            raise SettingError(f"{where}: not a row of a campaign (an object with a run_id)"
                               f"{fix}")
        return row

    def repair(self) -> None:
        """Cut a torn last line (a client killed mid-write), so the next row starts a line."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def reset(self) -> None:
        write_atomic(self.path, "")

    def append(self, row: Mapping[str, Any]) -> None:
        line = json.dumps(jsonable(row), sort_keys=False) + "\n"
        with self.path.open("a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


def _no_constant(name: str) -> Any:
    """``NaN`` and ``Infinity`` are not JSON; the journal never holds them (``jsonable``)."""
    raise ValueError(f"{name} is not JSON")


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _arrow_type(values: Iterable[Any]) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _arrow_value(value: Any, kind: Any) -> Any:
    import pyarrow as pa

    if value is None:
        return None
    if kind == pa.float64():
        return float(value)
    if kind == pa.string():
        return str(value)
    return value


def write_tables(rows: Sequence[Mapping[str, Any]], cols: Sequence[str], out: Path) -> None:
    """``runs.csv`` and ``runs.parquet`` in ``out``, atomically, rows as given."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in cols])
    write_atomic(Path(out) / "runs.csv", buf.getvalue())
    arrays, fields = [], []
    for c in cols:
        values = [row.get(c) for row in rows]
        kind = (pa.int64() if c == "index" else
                pa.string() if c in ("run_id", "status", "message", "worker") else
                _arrow_type(values))
        arrays.append(pa.array([_arrow_value(v, kind) for v in values], type=kind))
        fields.append(pa.field(c, kind))
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), sink)
    write_atomic(Path(out) / "runs.parquet", sink.getvalue().to_pybytes())

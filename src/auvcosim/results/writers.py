"""Result files streamed as the run goes, renamed into place only when they are whole.

A writer is a :class:`~auvcosim.cosim.sink.RowConsumer`: :meth:`begin` creates the target's
folder and a temporary file beside the target (``.<name>.<pid>.<random>.partial``), each block
of rows is written to it at once, and :meth:`finish` renames it over the target. So:

* a reader never sees a torn file under the target's name, and an interrupted write (a crash,
  ``kill -9``) leaves the previous file intact; a temporary file left by a killed process is
  removed by the next run to the same target (:func:`sweep`);
* two runs writing one target each rename a complete file (the last rename wins);
* a failed or interrupted run calls ``finish(failure)``: the rows so far, then the line
  ``# INCOMPLETE: <failure>``, renamed into place the same way; a run that failed before its
  first row (a crash or hang in ``fmi2Instantiate`` or in initialization) has nothing to show,
  and the previous target is left as it was (``finish`` returns False);
* when the disk is full (or a file size limit is hit) the writer cuts the temporary file back
  to the last whole block and tries to add the marker there (:meth:`salvage`); if even that
  does not fit, the previous file is left as it was.

Memory is one block. ``.mat`` (:class:`MatWriter`): scipy's ``savemat`` needs every array in
memory, so the blocks are spilled to a temporary file beside the target, column by column
within each block; :meth:`MatWriter.finish` then writes a MAT 5 file whose variables are
those ``savemat`` writes for column vectors (one ``n x 1`` array per column, dots as
underscores, ``names`` and ``failure``), copying each column from the spill file one block at a
time.

Column types: the rows are float64, but a column named in ``types`` as ``Integer`` (or
``Enumeration``) or ``Boolean`` holds whole numbers; the CSV writes them as integers (``3``,
not ``3.0``) and the ``.mat`` as ``int32`` and ``logical``. Real columns are written as before,
byte for byte.
"""

from __future__ import annotations

import csv
import io
import os
import struct
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import OutputWriteError
from ..files import process_alive

__all__ = ["CsvWriter", "MatWriter", "writer_for", "sweep", "partial_pattern", "OUTPUT_SUFFIXES",
           "INTEGER_TYPES"]

OUTPUT_SUFFIXES = (".csv", ".mat")
#: Rows formatted as text at once (the writer's memory is this many rows of text).
_TEXT_ROWS = 256
_PARTIAL = ".partial"


def _partial_prefix(target: Path) -> str:
    return f".{target.name}.{os.getpid()}."


def partial_pattern(target: Path) -> Path:
    """A glob (``folder/.<name>.<pid>.*``) matching this process's temporary files for
    ``target``: what a child removes if this process dies first."""
    target = Path(target)
    return target.parent / f"{_partial_prefix(target)}*{_PARTIAL}"


def sweep(target: Path) -> None:
    """Remove temporary files beside ``target`` that a killed process left behind."""
    target = Path(target)
    try:
        entries = list(target.parent.iterdir())
    except OSError:
        return
    head = f".{target.name}."
    for p in entries:
        name = p.name
        if not (name.startswith(head) and name.endswith(_PARTIAL)):
            continue
        pid = name[len(head):].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not process_alive(int(pid)):
            p.unlink(missing_ok=True)


class _TempFile:
    """An unbuffered temporary file beside ``target``, with the offsets of its whole blocks."""

    def __init__(self, target: Path, suffix: str = _PARTIAL):
        self.target = target
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=_partial_prefix(target), suffix=suffix,
                                    dir=target.parent)
        self.fd, self.path = fd, Path(name)
        self.marks = [0]  # offsets at which a whole block ends (the last few)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]

    def block(self, data: bytes) -> None:
        """Write one whole block; on an error the file is cut back to the last whole one."""
        try:
            self.write(data)
        except OSError as exc:
            os.ftruncate(self.fd, self.marks[-1])
            os.lseek(self.fd, self.marks[-1], os.SEEK_SET)
            raise OutputWriteError(self.target, exc.strerror or str(exc)) from None
        self.marks = [*self.marks[-7:], os.lseek(self.fd, 0, os.SEEK_CUR)]

    def commit(self) -> None:
        """Make the file 0644 (less the umask) and rename it over the target."""
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(self.fd, 0o644 & ~umask)
        os.fsync(self.fd)
        os.close(self.fd)
        self.fd = -1
        os.replace(self.path, self.target)

    def discard(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        self.path.unlink(missing_ok=True)


#: FMI types written as whole numbers (the rest as float64).
INTEGER_TYPES = ("Integer", "Enumeration")


class _Writer:
    """What both writers share: the target, the temporary file once begun, the rows so far,
    and ``types`` (column -> FMI type, for columns that are not Real)."""

    def __init__(self, target: Path, types: Mapping[str, str] | None = None):
        self.target = Path(target)
        self.types = dict(types or {})
        self._whole: list[int] = []  # the columns written as whole numbers
        self._file: _TempFile | None = None
        self.rows_written = 0
        self.last_time: float | None = None

    @property
    def started(self) -> bool:
        return self._file is not None

    def _count(self, block: np.ndarray) -> None:
        self.rows_written += len(block)
        self.last_time = float(block[-1, 0])

    def discard(self) -> None:
        """Remove the temporary file; the target keeps what it had."""
        if self._file is not None:
            self._file.discard()

    def _no_row(self, failure: str | None) -> bool:
        """A failed run without a single row (it failed in fmi2Instantiate or in
        initialization) has nothing to show: discard, so the previous target stays."""
        if failure and not self.rows_written:
            self.discard()
            return True
        return False


class CsvWriter(_Writer):
    """``time`` first, then ``component.variable``; ``repr`` of every float (round trip).

    The bytes are those of :func:`auvcosim.results.summary.write_csv`: the header through
    :mod:`csv`, rows ending in ``\\r\\n``, the marker line ending in ``\\n``.
    """

    def __init__(self, target: Path, types: Mapping[str, str] | None = None,
                 bulk: bool = True):
        super().__init__(target, types)
        self._format: Callable[[np.ndarray], bytes] | None = None
        self._bulk = bulk

    def begin(self, columns: Sequence[str], n_rows: int) -> None:
        sweep(self.target)
        self._whole = [j for j, c in enumerate(columns)
                       if self.types.get(c) in (*INTEGER_TYPES, "Boolean")]
        if self._bulk:  # the same text, formatted in C (auvcosim.cosim.runner.csv_formatter)
            from ..cosim.runner import csv_formatter

            self._format = csv_formatter(self._whole)
        self._file = _TempFile(self.target)
        header = io.StringIO(newline="")
        csv.writer(header).writerow(columns)
        self._file.block(header.getvalue().encode())

    def rows(self, block: np.ndarray) -> None:
        assert self._file is not None
        if not len(block):
            return
        fmt = self._format
        for i in range(0, len(block), _TEXT_ROWS):  # the text of a few rows at a time
            part = block[i:i + _TEXT_ROWS]
            if fmt is not None:
                self._file.block(fmt(part))
                continue
            rows = part.tolist()
            for r in rows if self._whole else ():
                for j in self._whole:
                    r[j] = int(r[j]) if r[j] == r[j] else r[j]  # NaN stays as it is
            text = "".join([",".join(map(repr, r)) + "\r\n" for r in rows])
            self._file.block(text.encode())
        self._count(block)

    def finish(self, failure: str | None = None) -> bool:
        """Add the ``# INCOMPLETE`` marker if the run failed, and rename into place; a run
        that failed before its first row leaves the target as it was (False)."""
        assert self._file is not None
        if self._no_row(failure):
            return False
        if failure:
            self._file.write(f"# INCOMPLETE: {_one_line(failure)}\n".encode())
        self._file.commit()
        return True

    def salvage(self, failure: str) -> bool:
        """After a write error: the whole blocks written so far and the marker, in place if
        they fit (cutting back block by block); False (and the previous file kept) if not."""
        f = self._file
        if f is None or self._no_row(failure):
            return False
        marker = f"# INCOMPLETE: {_one_line(failure)}\n".encode()
        for mark in reversed(f.marks):
            try:
                os.ftruncate(f.fd, mark)
                os.lseek(f.fd, mark, os.SEEK_SET)
                f.write(marker)
                f.commit()
                return True
            except OSError:
                continue
        self.discard()
        return False


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


# ------------------------------------------------------------------------------ MAT 5

_MI_INT8, _MI_UINT8, _MI_INT32, _MI_UINT32, _MI_DOUBLE, _MI_MATRIX = 1, 2, 5, 6, 9, 14
_MX_DOUBLE, _MX_UINT8, _MX_INT32 = 6, 9, 12
_LOGICAL = 0x200
#: MAT 5 (data type, array class, flags, numpy dtype) of a column, by its FMI type.
_MAT_TYPES = {"Real": (_MI_DOUBLE, _MX_DOUBLE, 0, "<f8"),
              "Integer": (_MI_INT32, _MX_INT32, 0, "<i4"),
              "Enumeration": (_MI_INT32, _MX_INT32, 0, "<i4"),
              "Boolean": (_MI_UINT8, _MX_UINT8, _LOGICAL, "u1")}
#: Largest MAT 5 variable (its size is a 32-bit field).
_MAX_ELEMENT = 2**32 - 64


def _pad8(n: int) -> int:
    return (n + 7) // 8 * 8


def _column_header(name: str, n: int, fmi_type: str = "Real") -> bytes:
    """The MAT 5 element header of a real ``n x 1`` column named ``name`` of ``fmi_type``
    (its data, padded to 8 bytes, follows)."""
    data_type, cls, flags, dtype = _MAT_TYPES[fmi_type]
    size = np.dtype(dtype).itemsize * n
    raw = name.encode("ascii")
    body = (struct.pack("<IIII", _MI_UINT32, 8, cls | flags, 0)
            + struct.pack("<IIii", _MI_INT32, 8, n, 1)
            + struct.pack("<II", _MI_INT8, len(raw)) + raw + b"\0" * (_pad8(len(raw)) - len(raw))
            + struct.pack("<II", data_type, size))
    return struct.pack("<II", _MI_MATRIX, len(body) + _pad8(size)) + body


class MatWriter(_Writer):
    """A ``.mat`` (MAT 5) file with what :func:`auvcosim.results.summary.write_mat` writes,
    streamed through a spill file (``_file``; see the module docstring)."""

    def __init__(self, target: Path, types: Mapping[str, str] | None = None):
        super().__init__(target, types)
        self.columns: tuple[str, ...] = ()
        self.blocks: list[int] = []  # rows of each spilled block

    def begin(self, columns: Sequence[str], n_rows: int) -> None:
        from ..errors import SettingError

        if 8 * n_rows > _MAX_ELEMENT:
            raise SettingError(f"--output-file {self.target}: {n_rows} rows exceed what a MAT 5 "
                               "variable holds; write a .csv")
        sweep(self.target)
        self.columns = tuple(columns)
        self._file = _TempFile(self.target, suffix=".spill" + _PARTIAL)

    def rows(self, block: np.ndarray) -> None:
        assert self._file is not None
        if not len(block):
            return
        self._file.block(np.ascontiguousarray(block.T, dtype="<f8").tobytes())
        self.blocks.append(len(block))
        self._count(block)

    def _small_variables(self, failure: str | None) -> tuple[bytes, bytes]:
        """scipy's header and its elements for ``names`` (and ``failure``)."""
        from scipy.io import savemat

        out: dict[str, object] = {"names": np.array(self.columns, dtype=object)}
        if failure:
            out["failure"] = failure
        buf = io.BytesIO()
        savemat(buf, out, oned_as="column")
        raw = buf.getvalue()
        return raw[:128], raw[128:]

    def finish(self, failure: str | None = None,
               progress: Callable[[int, int], None] | None = None) -> bool:
        """Write the MAT file beside the target from the spill file and rename it; a run that
        failed before its first row leaves the target as it was (False)."""
        spill = self._file
        assert spill is not None
        if self._no_row(failure):
            return False
        header, small = self._small_variables(failure)
        out = _TempFile(self.target)
        try:
            out.write(header)
            with open(spill.path, "rb") as f:
                for j, name in enumerate(self.columns):
                    kind = self.types.get(name, "Real")
                    kind = kind if kind in _MAT_TYPES else "Real"
                    out.write(_column_header(name.replace(".", "_"), self.rows_written, kind))
                    self._copy_column(f, out, j, _MAT_TYPES[kind][3])
                    if progress is not None:
                        progress(j + 1, len(self.columns))
            out.write(small)
            out.commit()
            return True
        except BaseException:
            out.discard()
            raise
        finally:
            spill.discard()

    def _copy_column(self, spill: io.BufferedReader, out: _TempFile, j: int,
                     dtype: str = "<f8") -> None:
        offset, ncols, size = 0, len(self.columns), 0
        for n in self.blocks:
            spill.seek(offset + 8 * n * j)
            raw = spill.read(8 * n)
            if dtype != "<f8":
                raw = np.frombuffer(raw, "<f8").astype(dtype).tobytes()
            out.write(raw)
            size += len(raw)
            offset += 8 * n * ncols
        out.write(b"\0" * (_pad8(size) - size))

    def salvage(self, failure: str) -> bool:
        """A full disk: no partial ``.mat`` (it would need the space again); the previous
        file is kept."""
        self.discard()
        return False


def writer_for(target: Path, types: Mapping[str, str] | None = None
               ) -> CsvWriter | MatWriter:
    """The writer for ``target``'s extension (``.csv`` or ``.mat``); ``types``: column ->
    FMI type of the columns that are not Real (see the module docstring)."""
    target = Path(target)
    if target.suffix == ".mat":
        return MatWriter(target, types)
    if target.suffix == ".csv":
        return CsvWriter(target, types)
    raise ValueError(f"output file {target}: extension must be .csv or .mat")

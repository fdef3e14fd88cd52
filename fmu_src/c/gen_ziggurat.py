"""Write the ziggurat tables of fmu_src/c/random.c (between its BEGIN/END TABLES markers).

numpy's ``random_standard_normal`` uses 256-level tables ``ki_double, wi_double, fi_double``
(Marsaglia and Tsang's ziggurat, ``r = 3.6541528853610088``, strip area ``v =
0.0049286732339746519``, 52-bit ``rabs``). The published recurrence is

    x_255 = r,  x_{i-1} = f^-1(f(x_i) + v / x_i)  (i = 255 .. 2),  x_0 = 0,  f(x) = exp(-x^2 / 2),
    ki_0 = round(r f(r) / v * 2^52),  ki_i = round(x_{i-1} / x_i * 2^52),
    wi_0 = v / f(r) / 2^52,           wi_i = x_i / 2^52,
    fi_0 = 1,                         fi_i = f(x_i).

This script evaluates it in double precision. numpy's tables were evaluated once, on another
machine, by a libm whose exp/log round differently from this one's in a few last bits, and the
recurrence carries such a difference down to the small ``x``: here the recurrence gives the
tables to within a few units in the last place (ki to a few units), and numpy's own bits come
from the numpy installed next to this script (its ``_generator`` extension holds the three
tables, found there as the arrays that agree with the recurrence to that tolerance). The
tables written are numpy's, bit for bit; the script refuses to write anything if no array of
that binary agrees with the recurrence.

Usage: ``python fmu_src/c/gen_ziggurat.py [--check]`` (``--check``: exit 1 if random.c's
tables are not the ones this script writes).
"""

from __future__ import annotations

import math
import struct
import sys
from pathlib import Path

R = 3.6541528853610088
V = 0.0049286732339746519
SCALE = 2.0**52
#: the largest difference allowed between numpy's tables and the recurrence evaluated here
ULP_TOLERANCE = 256
KI_TOLERANCE = 64

RANDOM_C = Path(__file__).with_name("random.c")
# the tables keep the generator's layout (.clang-format leaves them alone)
BEGIN = "/* BEGIN TABLES (gen_ziggurat.py) */\n/* clang-format off */\n"
END = "/* clang-format on */\n/* END TABLES */\n"


def _f(x: float) -> float:
    return math.exp(-0.5 * x * x)


def recurrence() -> tuple[list[int], list[float], list[float]]:
    """The three tables by the published recurrence, in double precision."""
    x = [0.0] * 256
    x[255] = R
    for i in range(255, 1, -1):
        x[i - 1] = math.sqrt(-2.0 * math.log(_f(x[i]) + V / x[i]))
    ki = [round(R * _f(R) / V * SCALE)] + [round(x[i - 1] / x[i] * SCALE) for i in range(1, 256)]
    wi = [V / _f(R) / SCALE] + [x[i] / SCALE for i in range(1, 256)]
    fi = [1.0] + [_f(x[i]) for i in range(1, 256)]
    return ki, wi, fi


def _ulps(a: float, b: float) -> float:
    return abs(a - b) / math.ulp(max(abs(a), abs(b)))


def _find(blob: bytes, fmt: str, reference: list, close) -> list:
    """The 256-entry array of ``fmt`` in ``blob`` whose every entry is ``close`` to ``reference``
    (searched from its first entry)."""
    size = struct.calcsize("<" + fmt)
    head = struct.pack("<" + fmt, reference[0])
    at = blob.find(head)
    while at >= 0:
        if at + 256 * size <= len(blob):
            values = list(struct.unpack_from(f"<256{fmt}", blob, at))
            if all(close(v, r) for v, r in zip(values, reference, strict=True)):
                return values
        at = blob.find(head, at + 1)
    raise SystemExit(f"gen_ziggurat.py: no {fmt} table in numpy's binary agrees with the "
                     "recurrence")


def numpy_tables() -> tuple[list[int], list[float], list[float]]:
    """numpy's tables, read from the installed numpy's ``_generator`` extension and checked
    against :func:`recurrence`."""
    import numpy.random

    folder = Path(numpy.random.__file__).parent
    binaries = sorted(folder.glob("_generator*.so")) + sorted(folder.glob("_generator*.pyd"))
    if not binaries:
        raise SystemExit(f"gen_ziggurat.py: no _generator extension in {folder}")
    blob = binaries[0].read_bytes()
    ki, wi, fi = recurrence()
    return (_find(blob, "Q", ki, lambda a, b: abs(a - b) <= KI_TOLERANCE),
            _find(blob, "d", wi, lambda a, b: _ulps(a, b) <= ULP_TOLERANCE),
            _find(blob, "d", fi, lambda a, b: _ulps(a, b) <= ULP_TOLERANCE))


def render(ki: list[int], wi: list[float], fi: list[float]) -> str:
    def rows(items: list[str], per: int) -> str:
        return "\n".join("    " + " ".join(items[i:i + per]) for i in range(0, len(items), per))
    out = [BEGIN]
    out.append("static const uint64_t ki_double[256] = {\n"
               + rows([f"0x{k:016X}ull," for k in ki], 3) + "\n};\n")
    for name, table in (("wi_double", wi), ("fi_double", fi)):
        out.append(f"static const double {name}[256] = {{\n"
                   + rows([f"{v!r}," for v in table], 3) + "\n};\n")
    out.append(END)
    return "".join(out)


def main(argv: list[str]) -> int:
    text = RANDOM_C.read_text()
    start, stop = text.index(BEGIN), text.index(END) + len(END)
    new = text[:start] + render(*numpy_tables()) + text[stop:]
    if "--check" in argv:
        if new != text:
            print(f"{RANDOM_C}: the ziggurat tables are not numpy's; run gen_ziggurat.py")
            return 1
        return 0
    RANDOM_C.write_text(new)
    ki, wi, fi = recurrence()
    nk, nw, nf = numpy_tables()
    print("written; numpy vs the recurrence here: ki max |diff|",
          max(abs(a - b) for a, b in zip(nk, ki, strict=True)),
          "wi max ulps", max(_ulps(a, b) for a, b in zip(nw, wi, strict=True)),
          "fi max ulps", max(_ulps(a, b) for a, b in zip(nf, fi, strict=True)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

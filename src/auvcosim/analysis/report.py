"""Self-contained HTML reports: figures embedded as base64 PNG, tables, one page, no network.

Generic helpers shared by the report writers (``verify``, ``reproduce``)::

    from auvcosim import report
    fig = report.new_figure()
    ax = fig.add_subplot()
    ...
    page = report.html_page("Title", [
        ("Section", report.paragraph("text") + report.figure(fig, "caption")),
        ("Numbers", report.table([[1, 2.5]], header=["a", "b"])),
    ])
    Path("index.html").write_text(page)

Figures are ``matplotlib.figure.Figure`` objects rendered with the Agg canvas; pyplot (and its
global backend state) is never used.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..files import write_atomic

__all__ = [
    "new_figure",
    "figure_to_data_uri",
    "figure",
    "fmt",
    "Raw",
    "table",
    "matrix",
    "paragraph",
    "pre",
    "badge",
    "html_page",
]


def new_figure(width: float = 8.0, height: float = 4.5):
    """A ``matplotlib.figure.Figure`` on the Agg canvas (no pyplot, no GUI backend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _png(fig, dpi: int) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def figure_to_data_uri(fig, dpi: int = 100, save_to=None) -> str:
    """``data:image/png;base64,...`` of a matplotlib figure (also written to ``save_to``)."""
    png = _png(fig, dpi)
    if save_to is not None:
        write_atomic(Path(save_to), png)
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def figure(fig, caption: str = "", alt: str | None = None, dpi: int = 100, save_to=None) -> str:
    """An ``<figure>`` with the PNG embedded and an optional caption; ``save_to`` also writes
    the PNG to that file."""
    uri = figure_to_data_uri(fig, dpi=dpi, save_to=save_to)
    alt = html.escape(alt if alt is not None else caption, quote=True)
    cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="{uri}" alt="{alt}">{cap}</figure>\n'


def fmt(value, digits: int = 4) -> str:
    """A cell value as text: floats to ``digits`` significant digits, complex as ``a+bj``."""
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (complex, np.complexfloating)):
        z = complex(value)
        sign = "+" if z.imag >= 0 else "-"
        return f"{fmt(z.real, digits)} {sign} {fmt(abs(z.imag), digits)}j"
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if v == 0:
            return "0"
        if 1e-3 <= abs(v) < 1e5:
            return f"{v:.{digits}g}"
        return f"{v:.{max(digits - 1, 1)}e}"
    return str(value)


def _cell(value, digits: int) -> str:
    if isinstance(value, Raw):
        return str(value)
    return html.escape(fmt(value, digits))


class Raw(str):
    """Text that :func:`table` inserts without escaping (already HTML)."""


def table(rows: Iterable[Sequence], header: Sequence[str] | None = None,
          caption: str | None = None, digits: int = 4) -> str:
    """An HTML table; cells are formatted with :func:`fmt` and escaped (wrap in ``Raw`` to
    insert HTML)."""
    out = ["<table>"]
    if caption:
        out.append(f"<caption>{html.escape(caption)}</caption>")
    if header:
        out.append("<thead><tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
                   + "</tr></thead>")
    out.append("<tbody>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{_cell(c, digits)}</td>" for c in row) + "</tr>")
    out.append("</tbody></table>\n")
    return "".join(out)


def matrix(a, row_labels: Sequence[str] | None = None, col_labels: Sequence[str] | None = None,
           digits: int = 4, caption: str | None = None) -> str:
    """A 2-D array as a table (optional row and column labels)."""
    a = np.atleast_2d(np.asarray(a))
    header = None
    if col_labels is not None:
        header = ([""] if row_labels is not None else []) + list(col_labels)
    rows = []
    for i, r in enumerate(a):
        cells = list(r)
        if row_labels is not None:
            cells = [row_labels[i], *cells]
        rows.append(cells)
    return table(rows, header=header, caption=caption, digits=digits)


def paragraph(text: str) -> str:
    """A ``<p>`` of escaped text."""
    return f"<p>{html.escape(text)}</p>\n"


def pre(text: str) -> str:
    """Preformatted, escaped text (formulas, code)."""
    return f"<pre>{html.escape(text)}</pre>\n"


def badge(ok: bool | None, yes: str = "holds", no: str = "does not hold",
          unknown: str = "not evaluated") -> Raw:
    """A coloured verdict label (for a table cell or inline use)."""
    if ok is None:
        return Raw(f'<span class="badge na">{html.escape(unknown)}</span>')
    cls, text = ("ok", yes) if ok else ("bad", no)
    return Raw(f'<span class="badge {cls}">{html.escape(text)}</span>')


_CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 2em auto;
       max-width: 72em; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em;
       margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: right;
         vertical-align: top; }
th { background: #f2f2f2; } td:first-child, th:first-child { text-align: left; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .3em; }
pre { background: #f7f7f7; border: 1px solid #e3e3e3; padding: .6em; overflow-x: auto; }
figure { margin: 1em 0; } img { max-width: 100%; height: auto; }
figcaption { font-size: .9em; color: #555; }
.badge { padding: .05em .5em; border-radius: .6em; font-size: .85em; white-space: nowrap; }
.badge.ok { background: #d8f0d8; color: #155215; }
.badge.bad { background: #f6d5d5; color: #7a1515; }
.badge.na { background: #e8e8e8; color: #444; }
nav ol { columns: 2; } .small { font-size: .85em; color: #555; }
"""


def _anchor(title: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")


def html_page(title: str, sections: Iterable[tuple[str, str]], intro: str = "",
              footer: str | None = None) -> str:
    """A complete HTML document (inline CSS, no external resources).

    Parameters
    ----------
    title : str
        Page title and ``<h1>``.
    sections : iterable of (heading, body_html)
        Each becomes an ``<h2>`` with an anchor and an entry in the table of contents.
    intro : str
        HTML placed before the table of contents.
    footer : str, optional
        Text at the bottom (default: the generation time).
    """
    sections = list(sections)
    toc = "".join(f'<li><a href="#{_anchor(h)}">{html.escape(h)}</a></li>' for h, _ in sections)
    body = "".join(f'<h2 id="{_anchor(h)}">{html.escape(h)}</h2>\n{b}' for h, b in sections)
    if footer is None:
        footer = "generated " + _dt.datetime.now().isoformat(timespec="seconds")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n{intro}\n<nav><ol>{toc}</ol></nav>\n{body}\n"
        f'<hr><p class="small">{html.escape(footer)}</p>\n</body>\n</html>\n'
    )

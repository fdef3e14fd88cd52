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
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..files import write_atomic

__all__ = [
    "PALETTE",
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
    "summary_box",
    "scroll",
    "html_page",
]

#: Okabe and Ito's colour-blind-safe palette (black first; the default colour cycle of every
#: report figure): black, orange, sky blue, bluish green, yellow, blue, vermillion, purple.
PALETTE: tuple[str, ...] = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2",
                            "#D55E00", "#CC79A7")
_FIGURE_CLASS = None


def _figure_class():
    """A ``Figure`` whose axes use :data:`PALETTE` (skipping black, kept for references) and
    readable ticks, whichever way they are made (``add_subplot``, ``subplots``)."""
    global _FIGURE_CLASS
    if _FIGURE_CLASS is None:
        from matplotlib.figure import Figure

        class ReportFigure(Figure):
            def add_subplot(self, *args, **kwargs):
                ax = super().add_subplot(*args, **kwargs)
                ax.set_prop_cycle(color=PALETTE[1:] + PALETTE[:1])
                ax.tick_params(labelsize=9)
                ax.grid(True, color="0.9", lw=0.6)
                ax.set_axisbelow(True)
                return ax

        _FIGURE_CLASS = ReportFigure
    return _FIGURE_CLASS


def new_figure(width: float = 8.0, height: float = 4.5):
    """A ``matplotlib.figure.Figure`` on the Agg canvas (no pyplot, no GUI backend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = _figure_class()(figsize=(width, height), layout="constrained")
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


def _is_number(value) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)))


_NUMERIC_TEXT = re.compile(r"[-+\d.eE\s\[\],/x()%:]*(never)?[-+\d.eE\s\[\],/x()%:]*")


def _numeric_text(value) -> bool:
    """Text that is a number with decorations (``13.1 [2.4, 26.4]``, ``3/10 (x0.25)``,
    ``never``): aligned and kept on one line like a number."""
    return (isinstance(value, str) and not isinstance(value, Raw) and bool(value.strip())
            and _NUMERIC_TEXT.fullmatch(value) is not None
            and (any(ch.isdigit() for ch in value) or "never" in value))


def _fixed(v: float, digits: int) -> str:
    """``digits`` significant figures in fixed notation (integers above that are rounded to a
    whole number, never written with an exponent)."""
    exponent = math.floor(math.log10(abs(v)))
    decimals = max(digits - 1 - exponent, 0)
    text = f"{v:.{decimals}f}"
    if float(text) != 0 and math.floor(math.log10(abs(float(text)))) > exponent and decimals:
        text = f"{v:.{decimals - 1}f}"  # 9.9996 rounds up to 10.00: keep four figures
    return text


def fmt(value, digits: int = 4, style: str | None = None) -> str:
    """A cell value as text: floats to ``digits`` significant figures, complex as ``a+bj``.

    ``style`` is ``"fixed"`` or ``"sci"`` to force one notation (a table column uses one
    for all its cells); by default fixed for magnitudes in [1e-3, 1e6), scientific outside.
    """
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (complex, np.complexfloating)):
        z = complex(value)
        sign = "+" if z.imag >= 0 else "-"
        return f"{fmt(z.real, digits, style)} {sign} {fmt(abs(z.imag), digits, style)}j"
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if v == 0:
            return "0"
        if style is None:
            style = "fixed" if 1e-3 <= abs(v) < 1e6 else "sci"
        if style == "fixed":
            return _fixed(v, digits)
        return f"{v:.{max(digits - 1, 1)}e}"
    return str(value)


def column_style(values: Iterable) -> str | None:
    """The notation of a column of numbers: ``"sci"`` if any magnitude lies outside
    [1e-3, 1e6), else ``"fixed"``; None for a column with no float."""
    floats = [abs(float(v)) for v in values if isinstance(v, (float, np.floating))
              and math.isfinite(float(v)) and v != 0]
    if not floats:
        return None
    return "fixed" if all(1e-3 <= v < 1e6 for v in floats) else "sci"


def _cell(value, digits: int, style: str | None = None) -> str:
    if isinstance(value, Raw):
        return str(value)
    return html.escape(fmt(value, digits, style))


class Raw(str):
    """Text that :func:`table` inserts without escaping (already HTML)."""


def table(rows: Iterable[Sequence], header: Sequence[str] | None = None,
          caption: str | None = None, digits: int = 4, uniform: bool = False,
          row_header: bool = False) -> str:
    """An HTML table; cells are formatted with :func:`fmt` and escaped (wrap in ``Raw`` to
    insert HTML).

    Each column of numbers gets one notation (:func:`column_style`; ``uniform``: one for the
    whole table) and is right-aligned; text is left-aligned. ``row_header``: the first cell
    of each row is its label (a ``<th>``). The table scrolls inside its own box, so a wide one
    never widens the page.
    """
    rows = [list(r) for r in rows]
    width = max((len(r) for r in rows), default=0)
    columns = [[r[j] for r in rows if j < len(r)] for j in range(width)]
    styles = [column_style(c) for c in columns]
    if uniform:
        style = column_style(v for c in columns for v in c)
        styles = [style] * width
    numeric = [bool(c) and all(_is_number(v) or _numeric_text(v) or v is None for v in c)
               and any(_is_number(v) or _numeric_text(v) for v in c) for c in columns]
    out = ['<div class="scroll"><table>']
    if caption:
        out.append(f"<caption>{html.escape(caption)}</caption>")
    if header and any(str(h) for h in header):
        num = ' class="num"'
        out.append("<thead><tr>" + "".join(
            f"<th{num if j < width and numeric[j] else ''}>{html.escape(str(h))}</th>"
            for j, h in enumerate(header)) + "</tr></thead>")
    out.append("<tbody>")
    for row in rows:
        cells = []
        for j, c in enumerate(row):
            text = _cell(c, digits, styles[j])
            if row_header and j == 0:
                cells.append(f'<th scope="row">{text}</th>')
            else:
                cells.append(f'<td class="num">{text}</td>' if numeric[j]
                             else f"<td>{text}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>\n")
    return "".join(out)


def facts(items: Iterable[Sequence], digits: int = 4) -> str:
    """A two-column table of labelled facts (label, value): no header row."""
    return table([list(item) for item in items], digits=digits, row_header=True)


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
    return table(rows, header=header, caption=caption, digits=digits, uniform=True,
                 row_header=row_labels is not None)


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


def summary_box(numbers: Iterable[tuple[str, str]], verdicts: Iterable[tuple[str, object]] = (),
                note: str = "") -> str:
    """The box a report opens with: the verdicts (label, True/False/None or a ``badge``) and
    the few numbers a reader came for (label with its unit, value as text)."""
    parts = ['<section class="summary"><h2 class="summary-title">Result</h2>']
    verdicts = list(verdicts)
    if verdicts:
        parts.append("<ul class=\"verdicts\">")
        for label, ok in verdicts:
            mark = ok if isinstance(ok, Raw) else badge(ok if ok is None else bool(ok), "yes",
                                                         "no")
            parts.append(f"<li>{mark} {html.escape(label)}</li>")
        parts.append("</ul>")
    parts.append('<dl class="numbers">')
    for label, value in numbers:
        parts.append(f"<div><dt>{html.escape(label)}</dt><dd>{html.escape(str(value))}</dd>"
                     "</div>")
    parts.append("</dl>")
    if note:
        parts.append(f'<p class="small">{html.escape(note)}</p>')
    parts.append("</section>\n")
    return "".join(parts)


def scroll(body: str) -> str:
    """Wrap HTML (a wide table) so that it scrolls inside its own box."""
    return f'<div class="scroll">{body}</div>'


_CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 2em auto;
       max-width: 72em; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em;
       margin-top: 2em; }
.scroll { overflow-x: auto; max-width: 100%; margin: .8em 0; }
table { border-collapse: collapse; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
thead th { background: #f2f2f2; } th[scope=row] { background: #fafafa; font-weight: 600; }
td.num, th.num { text-align: right; white-space: nowrap; font-variant-numeric: tabular-nums; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .3em; }
pre { background: #f7f7f7; border: 1px solid #e3e3e3; padding: .6em; overflow-x: auto; }
figure { margin: 1em 0; } img { max-width: 100%; height: auto; }
figcaption { font-size: .9em; color: #555; }
.badge { padding: .05em .5em; border-radius: .6em; font-size: .85em; white-space: nowrap; }
.badge.ok { background: #d8f0d8; color: #155215; }
.badge.bad { background: #f6d5d5; color: #7a1515; }
.badge.na { background: #e8e8e8; color: #444; }
.summary { border: 2px solid #0072B2; border-radius: .5em; padding: .4em 1.2em 1em;
           background: #f3f8fc; margin: 1em 0 1.5em; }
.summary h2.summary-title { border: 0; margin: .4em 0; font-size: 1.2em; }
.summary ul.verdicts { list-style: none; padding: 0; margin: .3em 0 .8em; }
.summary ul.verdicts li { margin: .25em 0; }
.summary dl.numbers { display: flex; flex-wrap: wrap; gap: .6em 2.2em; margin: 0; }
.summary dl.numbers dt { font-size: .85em; color: #444; }
.summary dl.numbers dd { margin: 0; font-size: 1.35em; font-weight: 600;
                         font-variant-numeric: tabular-nums; }
nav ol { columns: 2; } .small { font-size: .85em; color: #555; }
"""


def _anchor(title: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")


def html_page(title: str, sections: Iterable[tuple[str, str]], intro: str = "",
              footer: str | None = None, summary: str = "") -> str:
    """A complete HTML document (inline CSS, no external resources).

    Parameters
    ----------
    title : str
        Page title and ``<h1>``.
    sections : iterable of (heading, body_html)
        Each becomes an ``<h2>`` with an anchor and an entry in the table of contents.
    intro : str
        HTML placed before the table of contents.
    summary : str
        The result box (:func:`summary_box`), first on the page, under the title.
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
        f"<h1>{html.escape(title)}</h1>\n{summary}{intro}\n<nav><ol>{toc}</ol></nav>\n{body}\n"
        f'<hr><p class="small">{html.escape(footer)}</p>\n</body>\n</html>\n'
    )

"""mkdocs hooks: the pages that are generated, not written.

A page asks for generated content with an HTML comment on a line of its own:

``<!-- generated: variables MODEL -->``
    the variables table of one FMU, from ``auvcosim.model.variables.INTERFACES``;
``<!-- generated: cli -->``
    the command-line reference, from ``auvcosim.cli.build_parser()``;
``<!-- generated: connections -->``
    the connections of the shipped closed loop, from ``ssp/SystemStructure.ssd``.

So the tables cannot drift from the code: they are the code's own declarations, rendered at
every ``mkdocs build``.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

# this checkout's package, not whichever auvcosim the environment has installed
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

_MARKER = re.compile(r"^<!-- generated: (\w+)(?: (\w+))? -->$", re.MULTILINE)


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _start(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, float):
        return f"`{value:.15g}`"
    return f"`{value}`"


def variables_table(model: str) -> str:
    """The variables of one FMU as a Markdown table, inputs, outputs, then parameters."""
    from auvcosim.model.variables import INTERFACES

    itf = INTERFACES[model]
    deps = itf.output_dependencies()
    if itf.feedthrough:
        feed = ("Direct feedthrough: "
                + ", ".join(sorted({n for n, d in deps.items() if d}, key=itf.output_names.index)
                            [:6])
                + (" and more outputs" if sum(1 for d in deps.values() if d) > 6 else "")
                + " depend on inputs at the same instant (declared in `ModelStructure`).")
    else:
        feed = "No direct feedthrough: no output depends on an input at the same instant."
    lines = [f"`{itf.model}`: {_cell(itf.description)}. {feed}", "",
             "| name | causality | type | start | unit | description |",
             "|---|---|---|---|---|---|"]
    for group in (itf.inputs, itf.outputs, itf.parameters):
        for v in group:
            lines.append(f"| `{v.name}` | {v.causality} | {v.type} | {_start(v.start)} | "
                         f"{_cell(v.unit)} | {_cell(v.description)} |")
    return "\n".join(lines)


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _option_row(action: argparse.Action) -> str | None:
    if isinstance(action, argparse._HelpAction):
        return None
    if action.option_strings:
        name = ", ".join(f"`{o}`" for o in action.option_strings)
    else:
        name = _cell(f"`{action.metavar or action.dest}`")
    if action.choices is not None and not isinstance(action, argparse._SubParsersAction):
        value = " \\| ".join(f"`{c}`" for c in action.choices)
    elif action.nargs == 0:
        value = ""
    else:
        value = _cell(f"`{action.metavar or action.dest.upper()}`")
    default = action.default
    if default in (None, [], False, argparse.SUPPRESS) or action.nargs == 0:
        shown = ""
    else:
        shown = f"`{default}`"
    help_text = (action.help or "").replace("%(default)s", str(default))
    if help_text == argparse.SUPPRESS:
        return None
    return f"| {name} | {value} | {shown} | {_cell(help_text)} |"


def cli_reference() -> str:
    """Every subcommand of ``auvcosim``: its usage, description and options."""
    from auvcosim.cli import build_parser

    os.environ["COLUMNS"] = "80"
    parser = build_parser()
    out = ["```text", parser.format_usage().strip(), "```", ""]
    for name, sub in _subparsers(parser).items():
        out += [f"## `auvcosim {name}`", ""]
        if sub.description:
            out += [_cell(sub.description), ""]
        out += ["```text", sub.format_usage().strip().replace("usage: ", ""), "```", ""]
        rows = [r for r in map(_option_row, sub._actions) if r]
        if rows:
            out += ["| argument | value | default | what |", "|---|---|---|---|", *rows, ""]
        if sub.epilog:
            out += ["```text", sub.epilog.strip(), "```", ""]
    return "\n".join(out)


def connections_table() -> str:
    """The shipped loop's connections, grouped by source and destination component."""
    from auvcosim.ssp import load_system

    system = load_system(Path(__file__).resolve().parents[1] / "ssp")
    groups: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for c in system.connections:
        groups.setdefault((c.src, c.dst), []).append((c.src_var, c.dst_var))
    lines = ["| from | to | variables (output -> input) |", "|---|---|---|"]
    for (src, dst), pairs in groups.items():
        same = all(a == b for a, b in pairs)
        names = (" ".join(f"`{a}`" for a, _ in pairs) + " (same names)" if same
                 else ", ".join(f"`{a}` -> `{b}`" for a, b in pairs))
        lines.append(f"| `{src}` | `{dst}` | {names} |")
    return "\n".join(lines)


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 (mkdocs API)
    def replace(match: re.Match[str]) -> str:
        kind, arg = match.group(1), match.group(2)
        if kind == "variables" and arg:
            return variables_table(arg)
        if kind == "cli":
            return cli_reference()
        if kind == "connections":
            return connections_table()
        raise ValueError(f"{page.file.src_path}: unknown generated block {match.group(0)!r}")

    return _MARKER.sub(replace, markdown)

"""Every report, rendered in headless Chromium at 1280 px: the page never scrolls sideways,
every image loads, and no table cell holds a number with more than six significant digits.

The reports are those ``make demo`` writes (``reproduce`` with its bank-size section and
"Beyond the paper", ``verify``, ``study``, a campaign), generated here at a small size: short
runs, few seeds. Chromium (Debian package ``chromium``) loads a copy of each page with a small
script appended that writes what it measured into the DOM, which ``--dump-dom`` returns.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import REPO
from lxml import html as lxml_html

pytestmark = pytest.mark.slow

WIDTH = 1280
CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)
PROBE = """<script>
window.addEventListener("load", () => {
  const root = document.documentElement;
  const images = Array.from(document.images).map(i => [i.complete, i.naturalWidth]);
  const out = {scrollWidth: root.scrollWidth, clientWidth: root.clientWidth, images: images};
  const pre = document.createElement("pre");
  pre.id = "render-probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""
# a number standing alone: not part of a word, an identifier or a hash
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def significant_digits(number: str) -> int:
    """Significant digits of a number as written (``0.08700000000000001`` -> 16,
    ``1.000e-14`` -> 4, ``12346`` -> 5)."""
    mantissa = re.split(r"[eE]", number.lstrip("+-"))[0]
    digits = mantissa.replace(".", "").lstrip("0")
    return len(digits)


def test_significant_digits_as_written():
    assert significant_digits("0.08700000000000001") == 16
    assert significant_digits("1.000e-14") == 4
    assert significant_digits("-0.008985") == 4
    assert significant_digits("12346") == 5
    assert [m.group(0) for m in NUMBER.finditer("row a3f9 x 0.5 [1, 2.25] 3f")] == \
        ["0.5", "1", "2.25"]


def _render(page: Path, tmp_path: Path) -> dict:
    probe = tmp_path / f"probe-{page.parent.name}.html"
    text = page.read_text()
    probe.write_text(text.replace("</body>", PROBE + "</body>"))
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         f"--window-size={WIDTH},900", "--virtual-time-budget=10000", "--dump-dom",
         probe.as_uri()], capture_output=True, text=True, timeout=180)
    found = re.search(r'<pre id="render-probe">(.*?)</pre>', proc.stdout, re.DOTALL)
    assert found, f"{page}: no probe result from chromium\n{proc.stderr[-2000:]}"
    return json.loads(lxml_html.fromstring(found.group(0)).text_content())


@pytest.fixture(scope="module")
def reports(tmp_path_factory) -> dict[str, Path]:
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (apt-get install chromium): the reports are "
                    "not rendered")
    from auvcosim.analysis import report
    from auvcosim.analysis.beyond import beyond
    from auvcosim.analysis.reproduce import reproduce
    from auvcosim.analysis.verify import VerifyOptions, run_verification, write_report
    from auvcosim.cli import main

    root = tmp_path_factory.mktemp("reports")
    system = REPO / "ssp"
    spec = root / "bank.toml"
    spec.write_text(f'title = "How many candidates does the bank need?"\nsystem = "{system}"\n'
                    'engine = "native"\nstop_time = 1.0\n[grid]\n'
                    '"supervisor.n_candidates" = [20, 40]\n"supervisor.seed" = [1, 2]\n')
    assert main(["campaign", str(spec), "--workers", "1", "--quiet",
                 "--output-dir", str(root / "bank")]) == 0
    assert reproduce(root / "reproduce", system=system, paper_cost=True, study=False,
                     beyond=False, bank_study=root / "bank") == 0
    (root / "beyond").mkdir()
    title, body = beyond(system, root / "beyond", stop_time=0.6, forgetting_rates=(0.0, 3.0),
                         t_change=0.3)
    (root / "beyond" / "index.html").write_text(report.html_page(title, [(title, body)]))
    write_report(run_verification(system, VerifyOptions(stop_time=2.0)), root / "verify")
    assert main(["study", "--quick", "--stop-time", "0.3", "--seeds", "2", "--workers", "1",
                 "--quiet", "--output-dir", str(root / "study")]) == 0
    return {name: root / name / "index.html"
            for name in ("reproduce", "beyond", "bank", "verify", "study")}


@pytest.mark.parametrize("name", ["reproduce", "beyond", "bank", "verify", "study"])
def test_report_renders_within_the_page(reports, name, tmp_path):
    page = reports[name]
    measured = _render(page, tmp_path)
    assert measured["scrollWidth"] <= WIDTH, f"{name}: the page is {measured['scrollWidth']} px"
    assert measured["images"], f"{name}: no figure"
    broken = [i for i, (complete, width) in enumerate(measured["images"])
              if not complete or width == 0]
    assert not broken, f"{name}: images {broken} did not load"
    tree = lxml_html.fromstring(page.read_bytes())
    long_numbers = [(cell.text_content(), m.group(0)) for cell in tree.iter("td", "th")
                    for m in NUMBER.finditer(cell.text_content())
                    if significant_digits(m.group(0)) > 6]
    assert not long_numbers, f"{name}: {long_numbers[:5]}"


def test_the_summary_box_comes_first(reports):
    for name, page in reports.items():
        if name == "beyond":  # a section of the reproduce report, not a report of its own
            continue
        tree = lxml_html.fromstring(page.read_bytes())
        body = [el for el in tree.find("body") if el.tag not in ("script",)]
        assert body[0].tag == "h1" and "summary" in (body[1].get("class") or ""), name

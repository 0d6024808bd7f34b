"""`trl report html` on one tiny store with runs of every family: a page per study and an index,
self-contained, each cell of ours tagged with its basis, nothing of a run that never ran shown as
measured; then each page opened in headless Chromium (skipped, with the install line, without it).

The store: the contour group (classifier, Q, CLUP, Q-decay; seed 0), tactile E1 and E2 on Egg, and
the curricula ``developed`` chain, all at the tiny budget — so the tactile page lacks Tables 6–8
and the curricula page draws Fig. 6 without a run from scratch and lacks the developed / all ratio.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.report.build import build_tables
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tactile_rl.store import Store

FAMILIES = ("contour", "tactile", "curricula")
CHROMIUM_HINT = ("headless Chromium not found: install Debian's chromium (apt-get install -y chromium, "
                 "as root; scripts/test.sh does) or set TRL_CHROMIUM to a Chromium binary")


@dataclass(frozen=True)
class Built:
    db: str
    site: Path
    output: str


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Built:
    tmp = tmp_path_factory.mktemp("report-html")
    db = f"sqlite:///{tmp / 'results.db'}"
    runs = tmp / "runs"
    for args in (["contour"], ["E1", "E2", "--task", "Egg"], ["developed"]):
        assert main(["--db", db, "--runs-dir", str(runs), "run", *args, "--budget", "tiny", "--seeds", "1"]) == 0
    site = tmp / "site"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):  # the command's own output, as a log holds it
        assert main(["--db", db, "report", "html", "--out", str(site)]) == 0
    return Built(db, site, out.getvalue())


class _Page(HTMLParser):
    """What the checks read of a page: its report tables (cells with their classes), images,
    and every URL it refers to."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[tuple[str, str]]]] = []
        self.images: list[str] = []
        self.urls: list[str] = []
        self.scripts = 0
        self._in_report = False
        self._cell: tuple[str, list[str]] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        for key in ("src", "href"):
            if key in a:
                self.urls.append(a[key])
        if tag == "script":
            self.scripts += 1
        if tag == "img":
            self.images.append(a["src"])
        if tag == "table" and "report-table" in a.get("class", "").split():
            self._in_report = True
            self.tables.append([])
        if self._in_report and tag == "tr":
            self.tables[-1].append([])
        if self._in_report and tag == "td":
            self._cell = (a.get("class", ""), [])

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell[1].append(data)

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None:
            self.tables[-1][-1].append((self._cell[0], "".join(self._cell[1])))
            self._cell = None
        if tag == "table":
            self._in_report = False


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def _report_tables(db: str, family: str) -> int:
    store = Store.open_existing(db)
    assert store is not None
    return len(build_tables(store, family=family, budgets=load_registry(PACKAGED_REGISTRY).budgets))


def test_a_page_per_study_self_contained_each_value_tagged_with_its_basis(built: Built) -> None:
    index = built.site / "index.html"
    assert f"wrote {index}" in built.output and index.as_uri() in built.output
    for family in FAMILIES:
        assert f"wrote {built.site / family / 'index.html'} (" in built.output
    links = _parse(index).urls
    assert [u for u in links if u.endswith("index.html")] == [f"{f}/index.html" for f in FAMILIES]

    for family in FAMILIES:
        path = built.site / family / "index.html"
        page = _parse(path)
        text = path.read_text(encoding="utf-8")
        # self-contained: nothing from the network, no script; every image beside the page
        assert not [u for u in page.urls if re.match(r"^[a-z]+:", u)], family
        assert page.scripts == 0
        assert page.images and all((path.parent / src).is_file() for src in page.images)
        assert sorted(p.name for p in path.parent.glob("*.png")) == sorted(page.images)
        # the report's tables, each with its "what this shows" line and provenance with the code version
        assert len(page.tables) == _report_tables(built.db, family) > 0, family
        assert text.count('<p class="shows">') == len(page.tables), family
        assert text.count("· code trl ") >= len(page.tables) + len(page.images)
        for table in page.tables:
            for row in table:
                basis = next((t for c, t in row if "cell-basis" in c), "")
                ours = [c for c, _ in row if "cell-ours" in c]
                # a row's basis is on each of its own cells; none reads nan
                assert all(("basis-" + basis.replace(" ", "-") in c) == bool(basis) for c in ours), row
                assert all(t != "nan" for _, t in row), row

    tactile = (built.site / "tactile" / "index.html").read_text(encoding="utf-8")
    for part in ("Table 6", "Table 7", "Table 8", "Fig. 6"):
        assert re.search(rf"not yet measured</span> {part} \(", tactile), part
    assert "Table 4 (table: success-rate convergence level" in tactile and "drawn without E3, E4, E5, E6, E7" in tactile
    curricula = (built.site / "curricula" / "index.html").read_text(encoding="utf-8")
    assert "no run from scratch to set beside it" in curricula  # Fig. 6's caption says so
    assert "not yet measured</span> Curricula — training-time ratio" in curricula
    assert "reduced scale" in curricula and "emergent</span>" in curricula  # the legend names every basis


def _chromium() -> str | None:
    for candidate in (os.environ.get("TRL_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if candidate and (found := shutil.which(candidate)):
            return found
    return None


PROBE = """<script>
window.__trl = [];
addEventListener("error", e => __trl.push(e.message || "failed to load " + (e.target.src || e.target.href)), true);
const __err = console.error; console.error = (...a) => { __trl.push(a.join(" ")); __err(...a); };
addEventListener("load", () => {
  const images = [...document.images];
  const out = {images: images.length, loaded: images.filter(i => i.complete && i.naturalWidth > 0).length,
               tables: document.querySelectorAll("table.report-table").length, errors: __trl};
  const pre = document.createElement("pre"); pre.id = "trl-check"; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""
"""The checks the browser runs in a copy of each page (the page itself runs no script): every
image loaded (naturalWidth > 0), the report tables counted, every error the page raises."""


def test_every_page_opens_in_headless_chromium(built: Built, tmp_path: Path) -> None:
    chromium = _chromium()
    if chromium is None:
        pytest.skip(CHROMIUM_HINT)
    shots = Path(os.environ.get("TRL_SCREENSHOTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    pages = {"index": built.site / "index.html", **{f: built.site / f / "index.html" for f in FAMILIES}}
    for name, page in pages.items():
        probe = page.with_name("trl-browser-check.html")  # beside the page: its images resolve the same
        probe.write_text(page.read_text(encoding="utf-8").replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
        shot = shots / f"{name}.png"
        result = subprocess.run(  # noqa: S603 - the browser, on our own files
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
             f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
             "--virtual-time-budget=10000", "--window-size=1280,2400", f"--screenshot={shot}",
             "--dump-dom", probe.as_uri()],
            capture_output=True, text=True, timeout=180, check=False)
        probe.unlink()
        found = re.search(r'<pre id="trl-check">(.*?)</pre>', result.stdout)
        assert found is not None, (name, result.returncode, result.stderr[-2000:])
        check = json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
        print(f"{name}: {check['images']} images, {check['loaded']} loaded, {check['tables']} report tables, "
              f"{len(check['errors'])} errors; screenshot {shot}")
        assert check["errors"] == [], name
        assert check["loaded"] == check["images"], name
        expected = 0 if name == "index" else _report_tables(built.db, name)
        assert check["tables"] == expected, name
        assert not [line for line in result.stderr.splitlines() if ":CONSOLE" in line], name
        assert not _blank(shot), name


def _blank(path: Path) -> bool:
    """Whether a screenshot shows (next to) nothing: one colour, or barely any ink."""
    from PIL import Image

    with Image.open(path) as image:
        grey = image.convert("L")
        histogram = grey.histogram()
    pixels = sum(histogram)
    ink = sum(histogram[:200]) / pixels  # darker than a light grey background
    colours = sum(1 for n in histogram if n)
    return colours < 16 or ink < 0.005

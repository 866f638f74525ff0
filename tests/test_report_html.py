"""report.html (issue 39, item 3): one self-contained page beside report.md, its pictures inside as PNG data URIs,
its tables sorted by the test FT with bootstrap intervals, the best of each protocol marked, user names as text;
and, where a headless browser is installed, every picture decoded and every table filled as a reader sees them."""

import base64
import json
import re
import shutil
import struct
import zlib
from html.parser import HTMLParser

import pytest

from owks_cli.demo.generator import generate_dataset
from owks_cli.io.report import BEST, Heading, Image, Link, Name, Para, Table, Value, render_html, render_md

from conftest import run_owks as owks

PNG = b"\x89PNG\r\n\x1a\n"
#: The classes of the run, renamed: one of the paper's SHREC'15 classes, one that is an HTML tag, one an entity.
#: Class names a report must show as written: markup of HTML, Markdown tables and links, and mathtext.
CLASSES = ["cat", "<img>", "snake&amp;co", "a|b", "x](javascript:alert(1))[y", "q$^$"]
CELL = re.compile(r"^(\d\.\d{3}) \[(\d\.\d{3}), (\d\.\d{3})\]$")


def _png(width: int, height: int) -> bytes:
    """A red RGB PNG, written by hand from the PNG specification (no owks or matplotlib code)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    rows = b"".join(b"\x00" + b"\xff\x00\x00" * width for _ in range(height))
    return (PNG + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


class _Page(HTMLParser):
    """Every tag with its attributes, the page's text, and each table as its class and rows of cell texts."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.tags, self.text, self.tables, self._cell = [], [], [], None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if tag == "table":
            self.tables.append({"class": attrs.get("class", ""), "rows": []})
        elif tag == "tr":
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1]["rows"][-1].append(" ".join("".join(self._cell).split()))
            self._cell = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)

    def images(self) -> list[bytes]:
        srcs = [a["src"] for t, a in self.tags if t == "img"]
        assert all(s.startswith("data:image/png;base64,") for s in srcs), [s[:40] for s in srcs]
        return [base64.b64decode(s.split(",", 1)[1], validate=True) for s in srcs]


def test_blocks_render_as_escaped_text_with_the_picture_inside(tmp_path):
    picture = _png(3, 2)
    (tmp_path / "a b.png").write_bytes(picture)
    rows = ((Name("<b>x</b>"), Value(0.5, 0.25, 0.75)), (Link(Name("y|z"), "a b.png"), Value(None)))
    blocks = [Heading("report <1>", 1), Heading("Scores"),
              Para(("run `owks run` on ", Name("<script>alert(1)</script>"), " & more")),
              Table(("name", "FT"), rows, kind="retrieval", marks=(BEST, "")), Image("a <picture>", "a b.png")]
    text = render_html(blocks, tmp_path, "t")
    page = _Page(text)
    tags = [t for t, _ in page.tags]
    assert "script" not in tags and "b" not in tags and tags.count("img") == 1
    assert "<script>alert(1)</script>" in "".join(page.text) and "report <1>" in "".join(page.text)
    assert "<code>owks run</code>" in text and "&amp; more" in text
    assert page.images() == [picture]
    [table] = page.tables
    assert table["rows"] == [["name", "FT", "standing"], ["<b>x</b>", "0.500 [0.250, 0.750]", "best"],
                             ["y|z", "-", ""]]
    [figure] = [a["id"] for t, a in page.tags if t == "figure"]
    assert ("a", {"href": f"#{figure}"}) in page.tags  # the link goes to the embedded picture, not to a file
    assert "<nav>" in text and 'href="#sec-1"' in text
    md = render_md(blocks)
    assert "| &lt;b&gt;x&lt;/b&gt; | 0.500 [0.250, 0.750] | best |" in md
    assert "| [y\\|z](a%20b.png) | - | - |" in md and "![a &lt;picture&gt;](a%20b.png)" in md
    assert "run `owks run` on &lt;script&gt;alert\\(1\\)&lt;/script&gt; & more" in md


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A run on 6 classes of 4 shapes renamed to CLASSES, with the paper's benchmark named (``published``)."""
    root = tmp_path_factory.mktemp("html")
    data = root / "data"
    generate_dataset(data, classes=["biped", "star", "snake", "hand", "quadruped", "centaur"], poses=4,
                     resolution=22)
    files = sorted(p.stem for p in data.glob("*.off"))
    lines = ["PSB 1", f"{len(CLASSES)} {len(files)}", ""]
    for i, c in enumerate(CLASSES):
        lines += [f"{c} 0 4", *files[4 * i:4 * i + 4], ""]
    (data / "demo.cla").write_text("\n".join(lines))
    cfg = root / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: w\njobs: 2\neigen: {k: 30}\nbaselines: {gps_pairs: 500}\n"
                   "published: shrec15\nkeypoints: {pictures: false}\nmpso: {swarm_size: 4, iterations: 3, runs: 1}\n"
                   "split: {train_fraction: 0.5}\n")
    r = owks("run", cfg)
    assert r.returncode == 0, r.stderr
    return root / "w"


def _protocol(p: str) -> str:
    return "training-free" if p.startswith("training-free") else p


def test_report_html_holds_every_picture_and_tables_sorted_by_test_ft(work):
    ev = work / "evaluation"
    page = _Page((ev / "report.html").read_text(encoding="utf-8"))
    # Self-contained: no script, stylesheet or frame; every address is a picture inside or an anchor of the page.
    assert not {t for t, _ in page.tags} & {"script", "link", "iframe", "object", "embed"}
    for _, attrs in page.tags:
        for key in ("src", "href"):
            assert attrs.get(key) is None or attrs[key].startswith(("data:image/png;base64,", "#")), attrs
    pictures = page.images()
    assert all(p.startswith(PNG) for p in pictures)
    assert sorted(pictures) == sorted(p.read_bytes() for p in ev.glob("*.png"))  # every PNG drawn, nothing else
    # The class names are text: '<img>' added no picture above, and reads as written.
    text = "".join(page.text)
    assert all(c in text for c in CLASSES)

    metrics = json.loads((ev / "metrics.json").read_text())
    scored, everyone = [t for t in page.tables if t["class"] == "retrieval"]
    head = scored["rows"][0]
    protocol, standing = head.index("protocol"), len(head) - 1
    names = [row[0].split(" (= ")[0] for row in scored["rows"][1:]]
    assert sorted(names) == sorted(metrics)
    fts = [metrics[n]["FT"] for n in names]
    assert fts == sorted(fts, reverse=True)
    assert [row[0] for row in everyone["rows"][1:]] == [row[0] for row in scored["rows"][1:]]
    best = {}
    for name, row in zip(names, scored["rows"][1:]):
        for k in ("NN", "FT", "DCG"):
            mean, lo, hi = map(float, CELL.match(row[head.index(k)]).groups())
            assert mean == float(f"{metrics[name][k]:.3f}") and lo <= mean <= hi, (name, k, row)
        if row[standing] == "best":
            assert _protocol(row[protocol]) not in best
            best[_protocol(row[protocol])] = name
    for name, row in zip(names, scored["rows"][1:]):  # the best of a protocol has its highest test FT
        assert metrics[name]["FT"] <= metrics[best[_protocol(row[protocol])]]["FT"]
    # report.md: the same rows in the same order
    md = (ev / "report.md").read_text()
    md_rows = re.findall(r"^\| (\S+(?: \(= [^)]*\))?) \| (?:tuned|training|uses)", md, flags=re.M)
    assert md_rows[:len(names)] == [row[0] for row in scored["rows"][1:]]
    # The paper's table, asked for by published: shrec15; the fusion's objective as its fitness computes it.
    assert any(t["class"] == "published" and any("OWKS (paper)" in r for r in map(" ".join, t["rows"]))
               for t in page.tables)
    assert "minimising 1 - (FT + DCG)/2 over their queries" in md and "1 - (FT + DCG)/2" in text


def test_the_papers_alphas_only_beside_the_papers_benchmark(work, tmp_path):
    from owks_cli.stages.report import optimize_summary

    page = _Page((work / "evaluation" / "report.html").read_text(encoding="utf-8"))
    [mpso] = [t for t in page.tables if t["class"] == "mpso"]
    rows = {row[0]: row for row in mpso["rows"]}
    assert rows["target"][-1] == "paper alpha" and rows["cat"][-1] == "15.93" and rows["<img>"][-1] == "-"
    # The same class name without the paper's benchmark named: another shape, no paper column.
    assert "paper alpha" not in optimize_summary(work, tmp_path, ["cat"])
    assert (tmp_path / "mpso_cat.png").read_bytes().startswith(PNG)


def test_an_evaluation_is_fresh_only_with_its_report_html(work, tmp_path):
    w = tmp_path / "w"
    shutil.copytree(work, w)
    again = owks("evaluate", "-w", w, "--set", "published=shrec15")
    assert again.returncode == 0 and "nothing redrawn" in again.stderr
    assert "report.html" in json.loads((w / "evaluation" / "inputs.json").read_text())["files"]
    (w / "evaluation" / "report.html").unlink()
    redo = owks("evaluate", "-w", w, "--set", "published=shrec15")
    assert redo.returncode == 0 and "nothing redrawn" not in redo.stderr
    assert (w / "evaluation" / "report.html").read_bytes() == (work / "evaluation" / "report.html").read_bytes()


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium driven by Selenium, or a skip saying what is missing (before the run is made)."""
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    driver = shutil.which("chromedriver")
    if not chromium or not driver:
        pytest.skip("no Chromium and ChromeDriver on PATH (Debian: apt-get install chromium chromium-driver)")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    # This machine has no network: Chromium's background connections would only be refused.
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"):
        options.add_argument(flag)
    chrome = webdriver.Chrome(service=webdriver.ChromeService(executable_path=driver), options=options)
    yield chrome
    chrome.quit()


def test_report_html_in_a_headless_browser(browser, work):
    browser.set_page_load_timeout(60)
    browser.get((work / "evaluation" / "report.html").as_uri())
    images = browser.execute_script(
        "return Array.from(document.images, i => [i.complete, i.naturalWidth, i.naturalHeight]);")
    rows = browser.execute_script("return Array.from(document.querySelectorAll('table'), "
                                  "t => t.querySelectorAll('tbody tr').length);")
    assert browser.title == "owks evaluation report"
    assert len(images) == len(list((work / "evaluation").glob("*.png")))
    assert all(done and w > 0 and h > 0 for done, w, h in images), images
    assert rows and all(n > 0 for n in rows), rows


def test_hostile_class_names_survive_a_run_as_text(work):
    from owks_cli.io.markup import md

    report = (work / "evaluation" / "report.md").read_text()
    assert "<script>" not in report and "](javascript:" not in report
    for c in CLASSES:
        assert md(c) in report, c
    # every table row keeps its columns: a class named a|b adds none
    for table in re.findall(r"(?:^\|.*\|\n)+", report, flags=re.M):
        widths = {len(re.findall(r"(?<!\\)\|", row)) for row in table.splitlines()}
        assert len(widths) == 1, table
    assert (work / "evaluation" / "ranked_owks.png").stat().st_size > 0

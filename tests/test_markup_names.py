"""Names are text, not markup: class and mesh names with mathtext, Markdown and HTML in them go through a whole run
(pictures on) and come out in the report as written (issue 38, section 3)."""

import re

from conftest import run_owks as owks
from owks_cli.demo.generator import generate_dataset
from owks_cli.io.markup import md, md_link

HOSTILE = ["q$^$", "<script>alert(1)", "a|b", "x](javascript:alert(1))[y"]


def test_markdown_escapes_by_hand():
    assert md("a|b") == "a\\|b"
    assert md("<script>alert(1)") == "&lt;script&gt;alert\\(1\\)"
    assert md("x](javascript:alert(1))[y") == "x\\]\\(javascript:alert\\(1\\)\\)\\[y"
    assert md("q$^$") == "q\\$^\\$" and md("two\nlines") == "two lines"
    assert md_link("a|b", "mpso_a|b.png") == "[a\\|b](mpso_a%7Cb.png)"


def test_hostile_class_names_survive_a_run_as_text(tmp_path):
    data = tmp_path / "data"
    generate_dataset(data, classes=["biped", "star", "snake", "hand"], poses=4, resolution=22)
    files = sorted(p.stem for p in data.glob("*.off"))
    classes = {stem: HOSTILE[i // 4] for i, stem in enumerate(files)}  # 4 classes of 4, renamed
    lines = ["PSB 1", f"{len(HOSTILE)} {len(files)}", ""]
    for c in HOSTILE:
        members = [s for s in files if classes[s] == c]
        lines += [f"{c} 0 {len(members)}", *members, ""]
    (data / "demo.cla").write_text("\n".join(lines))
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dataset: data\nworkdir: w\njobs: 1\neigen: {k: 30}\nbaselines: {gps_pairs: 500}\n"
                   "mpso: {swarm_size: 4, iterations: 3, runs: 1}\nsplit: {train_fraction: 0.5}\n")
    r = owks("run", cfg)
    assert r.returncode == 0, r.stderr
    report = (tmp_path / "w" / "evaluation" / "report.md").read_text()
    assert "<script>" not in report and "](javascript:" not in report
    for c in HOSTILE:
        assert md(c) in report, c
    # every table row keeps its columns: a class named a|b adds none
    for table in re.findall(r"(?:^\|.*\|\n)+", report, flags=re.M):
        widths = {len(re.findall(r"(?<!\\)\|", row)) for row in table.splitlines()}
        assert len(widths) == 1, table
    assert (tmp_path / "w" / "evaluation" / "ranked_owks.png").stat().st_size > 0

"""The README's tour runs as written: its shell commands through the installed console script, its Python blocks
with exec, in a fresh folder, in order (a smaller demo collection stands in for the one `owks demo-data` makes)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
OWKS = Path(sys.executable).parent / "owks"


def tour_blocks() -> list[tuple[str, str]]:
    """The (language, code) of every ``sh`` and ``python`` block of the README's tour, in order."""
    text = README.read_text(encoding="utf-8")
    tour = text[text.index("## A five-minute tour"):text.index("## Commands")]
    return re.findall(r"```(sh|python)\n(.*?)```", tour, flags=re.S)


def test_the_tour_has_commands_and_python_to_run():
    blocks = tour_blocks()
    commands = [line for lang, code in blocks if lang == "sh" for line in code.splitlines()]
    assert commands[0].startswith("owks demo-data demo-data") and any(c.startswith("owks query") for c in commands)
    assert sum(lang == "python" for lang, _ in blocks) == 2


@pytest.mark.slow  # a whole run with the shipped demo config
def test_the_readme_tour_runs_as_written(tmp_path):
    made = subprocess.run([str(OWKS), "demo-data", "demo-data", "--poses", "3", "--resolution", "24"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    for lang, code in tour_blocks():
        if lang == "python":
            out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
            assert out.returncode == 0, f"{code}\n{out.stderr}"
            continue
        for line in code.splitlines():
            args = shlex.split(line, comments=True)
            if args[:2] == ["owks", "demo-data"]:
                continue  # made above, smaller
            out = subprocess.run([str(OWKS), *args[1:]], cwd=tmp_path, capture_output=True, text=True)
            assert out.returncode == 0, f"{line}\n{out.stderr}"
    assert (tmp_path / "runs" / "demo" / "evaluation" / "report.md").exists()


@pytest.mark.parametrize("block", ["cla", "tsv"])
def test_the_label_examples_read_as_the_readme_says(tmp_path, block):
    from owks_cli.io.labels import read_labels_file

    text = README.read_text(encoding="utf-8")
    labels = text[text.index("## Labels"):text.index("## Configs")]
    examples = re.findall(r"```\n(.*?)```", labels, flags=re.S)
    path = tmp_path / f"labels.{block}"
    path.write_text(examples[0 if block == "cla" else 1], encoding="utf-8")
    want = {"cla": {"cat0": "cat", "cat1": "cat"}, "tsv": {"cat0.off": "cat", "wolf3.off": "wolf"}}[block]
    assert read_labels_file(path) == want

"""Configs people expect: ``owks config show`` (each value with where it came from), the configs shipped with owks
found by name, and the benchmarks' datasets found through ``$OWKS_DATA``."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from owks_cli.config import DEFAULTS, load_config

from conftest import run_owks

ROOT = Path(__file__).resolve().parents[1]
OWKS = Path(sys.executable).parent / "owks"
#: What the package ships: the repository's top-level configs/ folder, by file name.
SHIPPED = sorted(p.stem for p in (ROOT / "configs").glob("*.yaml"))


def shown(text: str) -> dict[str, tuple]:
    """``owks config show``'s lines as dotted key -> (value, source), read back as YAML and comment."""
    found, section = {}, ""
    for line in text.splitlines():
        entry, sep, source = line.rpartition("  # ")
        if not sep:  # a section's line, "eigen:"
            section = line.rstrip(":") + "."
            continue
        key, _, value = entry.strip().partition(": ")
        found[(section if line.startswith(" ") else "") + key] = (yaml.safe_load(value), source)
    return found


def flat(d: dict, prefix: str = "") -> set[str]:
    return set().union(*(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k} for k, v in d.items()))


def test_every_key_with_its_source_default_file_or_set(tmp_path):
    (tmp_path / "c.yaml").write_text("workdir: w\neigen:\n  k: 100\n  tol: 1.0e-6\n")
    r = run_owks("config", "show", "c.yaml", "--set", "eigen.k=50", "--set", "mpso.runs=3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load(r.stdout).keys() == DEFAULTS.keys()  # the output is YAML, the sources its comments
    got = shown(r.stdout)
    assert got.keys() == flat(DEFAULTS)
    assert got["eigen.k"] == (50, "--set")  # --set over the file's 100
    assert got["eigen.tol"] == (1e-6, "c.yaml")
    assert got["workdir"] == (str((tmp_path / "w").resolve()), "c.yaml")  # a user config: relative to its folder
    assert got["mpso.runs"] == (3, "--set")
    assert got["eigen.solver"] == ("auto", "default") and got["fusion.components"][1] == "default"
    assert {source for _, source in got.values()} == {"default", "c.yaml", "--set"}
    (tmp_path / "shown.yaml").write_text(r.stdout)  # saved, it is the same config
    assert load_config(tmp_path / "shown.yaml") == load_config(tmp_path / "c.yaml", ["eigen.k=50", "mpso.runs=3"])


def test_a_bare_name_is_a_shipped_config_unless_such_a_file_is_here(tmp_path, monkeypatch):
    monkeypatch.setenv("OWKS_DATA", str(tmp_path / "data"))
    (tmp_path / "data" / "SHREC11").mkdir(parents=True)
    for name in ("shrec11", "shrec11.yaml"):
        r = run_owks("config", "show", name, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        got = shown(r.stdout)
        source = got["published"][1]
        assert Path(source).name == "shrec11.yaml" and Path(source).parent.name == "configs"
        assert got["published"] == ("shrec11", source)
        assert got["dataset"] == (str((tmp_path / "data" / "SHREC11").resolve()), source)
        # a shipped config writes under the current folder, never inside the installed package
        assert got["workdir"] == (str((tmp_path / "runs" / "shrec11").resolve()), source)
    (tmp_path / "shrec11").write_text("jobs: 3\n")
    got = shown(run_owks("config", "show", "shrec11", cwd=tmp_path).stdout)
    assert got["jobs"] == (3, "shrec11") and got["published"] == (None, "default")


@pytest.mark.parametrize("args", [("config", "show", "nosuch"), ("run", "nosuch"),
                                  ("eigen", "x.off", "--config", "nosuch.yaml")])
def test_an_unknown_name_is_refused_in_one_line_naming_the_shipped_configs(args, tmp_path):
    r = run_owks(*args, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith(f"owks: error: {args[-1]}: cannot read config: no such file, nor a config shipped")
    assert f"(shipped: {', '.join(SHIPPED)})" in r.stderr


@pytest.mark.parametrize("args, error", [
    (("missing/c.yaml",), "missing/c.yaml: cannot read config (No such file or directory)"),
    (("--set", "nokey=1"), "--set: unknown key 'nokey'"),
    (("--set", "eigen.k"), "--set 'eigen.k': expected key.sub=value"),
])
def test_a_bad_config_or_set_is_one_line(args, error, tmp_path):
    r = run_owks("config", "show", *args, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith(f"owks: error: {error}"), r.stderr
    assert r.stderr.count("\n") == 1 and not r.stdout


def test_the_data_path_says_which_variable_or_set_to_give(tmp_path, monkeypatch):
    monkeypatch.delenv("OWKS_DATA", raising=False)
    for args in (("config", "show", "tosca"), ("run", "tosca")):
        r = run_owks(*args, cwd=tmp_path)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
        assert r.stderr.startswith("owks: error: dataset: ${OWKS_DATA}/tosca_5k in "), r.stderr
        assert r.stderr.endswith("tosca.yaml needs the environment variable OWKS_DATA, which is not set: set OWKS_DATA "
                                 "to the folder that holds tosca_5k, or give --set dataset=PATH\n"), r.stderr
    monkeypatch.setenv("OWKS_DATA", str(tmp_path))
    r = run_owks("config", "show", "tosca", cwd=tmp_path)
    tried = tmp_path.resolve() / "tosca_5k"
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"dataset: {tried} does not exist (${{OWKS_DATA}}/tosca_5k with OWKS_DATA={tmp_path}, in " in r.stderr
    assert "or give --set dataset=PATH" in r.stderr
    monkeypatch.delenv("OWKS_DATA")
    got = shown(run_owks("config", "show", "tosca", "--set", f"dataset={tmp_path}", cwd=tmp_path).stdout)
    assert got["dataset"] == (str(tmp_path), "--set")  # the file's ${OWKS_DATA} path is not needed then


@pytest.mark.skipif(not OWKS.exists(), reason="the owks console script is not installed here")
def test_help_of_the_console_script():
    r = subprocess.run([str(OWKS), "config", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("Usage: owks config") and "show" in r.stdout, r.stderr
    r = subprocess.run([str(OWKS), "config", "show", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("Usage: owks config show [OPTIONS] [CONFIG]"), r.stderr
    assert "--set" in r.stdout and not r.stderr


def test_the_package_list_is_every_package_and_ships_the_configs():
    """pyproject.toml lists the packages (discovery cannot map configs/ into owks_cli): none may be missing."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "owks_cli").rglob("__init__.py")}
    assert set(tool["packages"]) == found | {"owks_cli.configs"}
    assert tool["package-dir"] == {"owks_cli.configs": "configs"}
    assert tool["package-data"] == {"owks_cli.configs": ["*.yaml"]}

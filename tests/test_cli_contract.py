"""The command-line contract, through the installed console script as a user runs it.

Every usage error prints the usage line and one error line on stderr and exits with 2, without a traceback;
``--version`` and ``--help`` exit 0. A dependency release once turned every usage error into a traceback
(Typer 0.29 vendors its own click), so these run the real ``owks`` executable of this environment.
"""

import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

import owks_cli

ROOT = Path(__file__).resolve().parents[1]
OWKS = Path(sys.executable).parent / "owks"

pytestmark = pytest.mark.skipif(not OWKS.exists(), reason="the owks console script is not installed here")


def owks(*args, cwd=None):
    return subprocess.run([str(OWKS), *map(str, args)], capture_output=True, text=True, timeout=120, cwd=cwd)


def assert_usage_error(r, error: str):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    # click reports an option left without its value while parsing, before it knows the usage line
    assert r.stderr.startswith("Usage: owks") or "requires an argument" in error, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) <= 3 and lines[-1].startswith("Error: ") and error in lines[-1], r.stderr


@pytest.mark.parametrize("args, error", [
    ((), "Missing command"),
    (("nosuch",), "No such command 'nosuch'"),
    (("eigen",), "Missing argument"),
    (("laplacian",), "Missing argument"),
    (("describe",), "Missing argument"),
    (("run",), "Missing argument"),
    (("demo-data",), "Missing argument"),
    (("eigen", "x.off", "--k", "abc"), "Invalid value for '--k'"),
    (("eigen", "x.off", "--jobs", "1.5"), "Invalid value for '--jobs'"),
    (("describe", "x.off", "--alpha", "seven"), "Invalid value for '--alpha'"),
    (("demo-data", "out", "--poses", "x"), "Invalid value for '--poses'"),
    (("eigen", "x.off", "--bogus"), "No such option: --bogus"),
    (("--bogus",), "No such option: --bogus"),
    (("optimize", "--runs"), "requires an argument"),
    (("retrieve", "--top", "many"), "Invalid value for '--top'"),
    (("query",), "Missing argument"),
    (("query", "x.off"), "Missing option '--workdir'"),
    (("query", "x.off", "-w", "W", "--top", "x"), "Invalid value for '--top'"),
    (("add", "x.off"), "Missing option '--workdir'"),
    (("prune",), "Missing option '--workdir'"),
    (("prune", "-w", "W", "--keep-mb", "lots"), "Invalid value for '--keep-mb'"),
])
def test_usage_errors_exit_2_with_one_line(args, error, tmp_path):
    assert_usage_error(owks(*args, cwd=tmp_path), error)
    assert list(tmp_path.iterdir()) == []  # nothing was written


def test_version_and_help():
    r = owks("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"owks {owks_cli.__version__}"
    r = owks("--help")
    assert r.returncode == 0 and all(c in r.stdout for c in ("laplacian", "eigen", "optimize", "describe",
                                                             "retrieve", "evaluate", "run", "demo-data"))
    for command in ("laplacian", "eigen", "optimize", "describe", "retrieve", "evaluate", "run", "demo-data", "query",
                    "add", "prune"):
        r = owks(command, "--help")
        assert r.returncode == 0 and r.stdout.startswith(f"Usage: owks {command}") and not r.stderr, command


@pytest.mark.parametrize("args, error", [
    (("eigen", "missing.off"), "missing.off: no such file or folder"),
    (("run", "missing.yaml"), "missing.yaml: cannot read config"),
    (("run", "empty"), "folder contains no OFF/OBJ/PLY/STL meshes"),  # a folder is a dataset (owks run DATASET)
    (("eigen", "x.off", "--set", "eigen.k=0"), "eigen.k: expected an integer from 4 to 100000 (WKS needs at least 2 "
                                               "non-zero eigenvalues), got 0"),
    (("eigen", "x.off", "--set", "nokey=1"), "unknown key 'nokey'"),
    (("describe", "x.off", "--alpha", "nan"), "--alpha: expected a number from 0.001 to 1000"),
    (("describe", "x.off", "--alpha", "-1"), "--alpha: expected a number from 0.001 to 1000"),
    (("describe", "x.off", "--alpha", "1e-300"), "(sigma = alpha * delta; beyond, the WKS weights underflow or "
                                                 "flatten), got 1e-300"),
    (("demo-data", "out", "--resolution", "3000"), "resolution: expected an integer in [16, 400], got 3000"),
    (("prune", "-w", "empty"), "empty: not an owks work folder (no OWKS-WORKDIR in it)"),
    (("prune", "-w", "empty", "--keep-mb", "-1"), "--keep-mb: expected a number >= 0, got -1"),
    (("prune", "-w", "empty", "--keep-mb", "nan"), "--keep-mb: expected a number >= 0, got nan"),
])
def test_owks_errors_exit_2_with_one_line(args, error, tmp_path):
    (tmp_path / "x.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    (tmp_path / "empty").mkdir()
    r = owks(*args, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("owks: error: ") and error in r.stderr, r.stderr


def test_demo_data_refuses_a_file(tmp_path):
    (tmp_path / "f").write_text("keep")
    r = owks("demo-data", tmp_path / "f")
    assert r.returncode == 2 and "exists and is not a folder" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "f").read_text() == "keep"


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, version = line.split("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    return pins


def test_every_dependency_is_pinned():
    pins = _pins()
    requires = metadata.requires("owks") or []
    names = {re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.\-]+", r).group()).lower() for r in requires
             if "cholmod" not in r}
    assert names and names <= set(pins), sorted(names - set(pins))


@pytest.mark.skipif(Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(),
                    reason="checks the project's own .venv (made by make install)")
def test_the_project_venv_has_the_pinned_versions():
    wrong = {}
    for name, version in _pins().items():
        try:
            got = metadata.version(name)
        except metadata.PackageNotFoundError:
            got = "absent"
        if got != version:
            wrong[name] = (version, got)
    assert not wrong, f"pinned vs installed: {wrong}; run `make install`"


def test_the_command_line_starts_without_the_numerics():
    """--version, --help and usage errors import no numerics, HDF5 or plotting: each command imports what it needs."""
    code = ("import sys, owks_cli.cli; print(sorted(m for m in ('numpy', 'scipy', 'h5py', 'matplotlib', 'numba', "
            "'joblib', 'igl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def test_what_is_left_at_exit_is_frozen_before_the_last_collections():
    """The console script freezes the objects left at exit (the interpreter's last collections then skip them),
    after the exit handlers of what it ran, and once however many times main() is called."""
    code = ("import atexit, gc\n"
            "import owks_cli.cli as cli\n"
            "calls, freeze = [], cli._freeze_at_exit\n"
            "cli._freeze_at_exit = lambda: calls.append(1) or freeze()\n"
            "atexit.register(lambda: print(len(calls), 'frozen' if gc.get_freeze_count() else 'not frozen'))\n"
            "for _ in range(3):\n"
            "    try:\n"
            "        cli.main()\n"
            "    except SystemExit:\n"
            "        pass\n")
    out = subprocess.run([sys.executable, "-c", code, "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.splitlines()[-1] == "1 frozen", out.stdout + out.stderr

from pathlib import Path

import pytest
import yaml

from owks_cli.config import DEFAULTS, load_config
from owks_cli.errors import ConfigError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_default_yaml_documents_every_parameter_with_the_defaults():
    data = yaml.safe_load((CONFIGS / "default.yaml").read_text())

    def keys(d, prefix=()):
        return {prefix + (k,) if not isinstance(v, dict) else None for k, v in d.items()} - {None} | {
            x for k, v in d.items() if isinstance(v, dict) for x in keys(v, prefix + (k,))}

    assert keys(data) == keys(DEFAULTS)
    cfg = load_config(CONFIGS / "default.yaml")
    for k, v in DEFAULTS.items():
        if k not in ("workdir", "dataset"):
            assert cfg[k] == v, k
    assert cfg["mpso"]["swarm_size"] == 10 and cfg["mpso"]["iterations"] == 50 and cfg["eigen"]["k"] == 300


def test_all_shipped_configs_load():
    for f in CONFIGS.glob("*.yaml"):
        load_config(f)


def test_overrides_and_relative_paths(tmp_path):
    (tmp_path / "c.yaml").write_text("dataset: data\nmpso: {iterations: 5}\n")
    cfg = load_config(tmp_path / "c.yaml", ["mpso.iterations=20", "mpso.bounds=[2, 40]", "histogram.weighted=false"])
    assert cfg["dataset"] == str((tmp_path / "data").resolve())
    assert cfg["mpso"]["iterations"] == 20 and cfg["mpso"]["bounds"] == [2.0, 40.0]
    assert cfg["histogram"]["weighted"] is False and cfg["mpso"]["swarm_size"] == 10


@pytest.mark.parametrize(
    "text, overrides, message",
    [
        ("mpso: {iteration: 5}\n", [], "unknown key 'mpso.iteration'"),
        ("eigen: {k: 3.5}\n", [], "eigen.k expected int"),
        ("eigen: 7\n", [], "eigen expected a mapping"),
        ("jobs: 0\n", [], "jobs: expected >= 1"),
        ("backend: spark\n", [], "backend: expected one of"),
        ("backend: dask\n", [], "needs a scheduler"),
        ("mpso: {bounds: [5, 1]}\n", [], "mpso.bounds"),
        ("histogram: {weighted: 1}\n", [], "histogram.weighted expected bool"),
        ("- a\n", [], "expected a mapping at the top level"),
        ("a: [\n", [], "invalid YAML"),
        ("", ["mpso.iterations"], "expected key.sub=value"),
        ("", ["nope=1"], "unknown key 'nope'"),
    ],
)
def test_invalid_configs_give_one_clear_error(tmp_path, text, overrides, message):
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(tmp_path / "c.yaml", overrides)


def test_typed_values_are_not_parsed_as_yaml(tmp_path):
    cfg = load_config(None, ["eigen.k=50"], {"workdir": tmp_path / "runs#1", "eigen.k": 60, "labels.cla": "on"})
    assert cfg["workdir"] == str(tmp_path / "runs#1") and cfg["eigen"]["k"] == 60 and cfg["labels"]["cla"] == "on"
    with pytest.raises(ConfigError, match="command line: eigen.k expected int"):
        load_config(None, [], {"eigen.k": "many"})

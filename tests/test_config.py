from pathlib import Path

import pytest
import yaml

from owks_cli.config import DEFAULTS, Config, load_config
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
            assert (cfg.view(k) if isinstance(v, dict) else getattr(cfg, k)) == v, k
    assert cfg.mpso.swarm_size == 10 and cfg.mpso.iterations == 50 and cfg.eigen.k == 300
    assert cfg == Config(dataset=cfg.dataset, workdir=cfg.workdir)  # the YAML documents the code's defaults
    with pytest.raises(AttributeError):
        cfg.eigen.k = 5  # frozen


def test_all_shipped_configs_load():
    for f in CONFIGS.glob("*.yaml"):
        # the benchmarks' datasets come from $OWKS_DATA (tests/test_config_show.py); the rest must validate alone
        assert load_config(f, ["dataset=null"]).dataset is None, f


def test_overrides_and_relative_paths(tmp_path):
    (tmp_path / "c.yaml").write_text("dataset: data\nmpso: {iterations: 5}\n")
    cfg = load_config(tmp_path / "c.yaml", ["mpso.iterations=20", "mpso.bounds=[2, 40]", "histogram.weighted=false"])
    assert cfg.dataset == str((tmp_path / "data").resolve())
    assert cfg.mpso.iterations == 20 and cfg.mpso.bounds == (2.0, 40.0) and cfg.view("mpso")["bounds"] == [2.0, 40.0]
    assert cfg.histogram.weighted is False and cfg.mpso.swarm_size == 10


@pytest.mark.parametrize(
    "text, overrides, message",
    [
        ("mpso: {iteration: 5}\n", [], "unknown key 'mpso.iteration'"),
        ("eigen: {k: 3.5}\n", [], "eigen.k expected int"),
        ("eigen: 7\n", [], "eigen expected a mapping"),
        ("jobs: 0\n", [], "jobs: expected an integer from 1 to 1024"),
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
    assert cfg.workdir == str(tmp_path / "runs#1") and cfg.eigen.k == 60 and cfg.labels.cla == "on"
    with pytest.raises(ConfigError, match="command line: eigen.k expected int"):
        load_config(None, [], {"eigen.k": "many"})


@pytest.mark.parametrize("text, error", [
    ("dataset: [&b0 [x, x], &b1 [*b0, *b0], &b2 [*b1, *b1], &b3 [*b2, *b2]]\n", "aliases (*name) are not allowed"),
    ("jobs: " + "[" * 20000 + "]" * 20000 + "\n", "nested too deeply"),
    (b"workdir: caf\xe9\n", "not UTF-8 text (byte 12)"),
    ("wks: {alpha: .nan}\n", "wks.alpha expected a finite number, got float nan"),
    ("eigen: {tol: .inf}\n", "eigen.tol expected a finite number, got float inf"),
    ("mpso: {bounds: [1, .nan]}\n", "mpso.bounds expected a list of 2 finite numbers"),
    ("mpso: {swarm_size: 0}\n", "mpso.swarm_size: expected >= 1, got 0"),
    ("mpso: {iterations: -3}\n", "mpso.iterations: expected >= 1, got -3"),
    ("mpso: {velocity_clamp: 0}\n", "mpso.velocity_clamp: expected > 0 and <= 1, got 0.0"),
    ("mpso: {w_min: 0.95}\n", "mpso.w_min: expected <= w_max (0.9), got 0.95"),
    ("eigen: {tol: 0}\n", "eigen.tol: expected > 0 and <= 1, got 0.0"),
    ("baselines: {gps_pairs: 0}\n", "baselines.gps_pairs: expected an integer from 1 to 10000000, got 0"),
    ("retrieval: {top: 0}\n", "retrieval.top: expected >= 1, got 0"),
    ("dataset: " + "x" * 5000 + "\nnosuch: " + "[1, " * 50 + "]" * 50 + "\n", "unknown key 'nosuch'"),
])
def test_hostile_configs_fail_fast_with_one_line(tmp_path, text, error):
    path = tmp_path / "c.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert error in message and "\n" not in message and len(message) < 400, message


def test_a_utf8_bom_and_huge_files(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_bytes(b"\xef\xbb\xbfjobs: 1\n")
    assert load_config(path).jobs == 1
    path.write_bytes(b"#" * (2 << 20))
    with pytest.raises(ConfigError, match="not a config"):
        load_config(path)


def test_hostile_set_values(tmp_path):
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(None, ["dataset=[&a [1], *a]"])
    with pytest.raises(ConfigError, match="wks.alpha expected a finite number"):
        load_config(None, ["wks.alpha=.inf"])



def test_fusion_refuses_a_component_that_uses_the_query_label():
    with pytest.raises(ConfigError, match="owks-paper .* not be leakage-free"):
        load_config(overrides=["fusion.components=[shapedna, owks-paper]"])


@pytest.mark.parametrize("item", ["wks=l3", "=l1", "wks"])
def test_per_descriptor_metrics_are_checked(item):
    with pytest.raises(ConfigError, match="retrieval.metrics"):
        load_config(overrides=[f"retrieval.metrics=[{item}]"])


def test_string_lists_take_any_length_but_only_strings():
    assert load_config(overrides=["fusion.components=[gps]"]).fusion.components == ("gps",)
    with pytest.raises(ConfigError, match="fusion.components expected a list of strings"):
        load_config(overrides=["fusion.components=[1, 2]"])


@pytest.mark.parametrize("overrides, message", [
    (["fusion.components=[shapdna, bof-wks, sihks]"],
     "fusion.components: no descriptor 'shapdna'; did you mean shapedna?"),
    (["retrieval.metrics=[wks-multscale=emd]"], "retrieval.metrics: no descriptor 'wks-multscale'; did you mean "
                                                "wks-multiscale"),
    (["eigen.k=3"], "eigen.k: expected an integer from 4 to 100000 (WKS needs at least 2 non-zero eigenvalues)"),
    (["histogram.bins=100000000"], "histogram.bins: expected an integer from 1 to 10000"),
    (["baselines.sihks_frequencies=10000"], "baselines.sihks_frequencies: expected an integer from 1 to 257"),
    (["bof.words=100000"], "bof.words: expected an integer from 2 to 10000"),
    (["bof.words=2000"], "bof.words: expected at most bof.samples (1000"),
    (["jobs=10000000000000000000000"], "jobs: expected an integer from 1 to 1024"),
    (["backend=dask", "scheduler=notaurl"], "scheduler: expected an address like tcp://host:8786, got 'notaurl'"),
])
def test_round_two_config_values_refused_before_any_work(overrides, message):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=overrides)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("spelling, value", [("1e-9", 1e-9), ("1E-9", 1e-9), ("+2e-8", 2e-8), (".5", 0.5)])
def test_every_float_spelling_people_write(tmp_path, spelling, value):
    """YAML 1.1 (PyYAML) reads 1e-9 as a string; a float parameter takes it as the number it spells."""
    assert load_config(overrides=[f"eigen.tol={spelling}"]).eigen.tol == value
    (tmp_path / "c.yaml").write_text(f"eigen:\n  tol: {spelling}\n")
    assert load_config(tmp_path / "c.yaml").eigen.tol == value
    with pytest.raises(ConfigError, match="expected a finite number, got str 'tiny'"):
        load_config(overrides=["eigen.tol=tiny"])


def test_keys_that_are_not_names_and_duplicate_keys(tmp_path):
    (tmp_path / "a.yaml").write_text("1: 2\n")
    with pytest.raises(ConfigError, match="key 1 in the top level is not a name"):
        load_config(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("eigen:\n  k: 100\n  k: 200\n")
    with pytest.raises(ConfigError, match="line 3: key 'k' given twice"):
        load_config(tmp_path / "b.yaml")
    assert load_config(overrides=["scheduler=tcp://10.0.0.1:8786"]).scheduler == "tcp://10.0.0.1:8786"

"""YAML configuration: defaults, validation, ``--set`` overrides and per-stage parameter views.

The defaults are the frozen dataclasses below (:class:`Config`, one per section). A YAML file, ``--set``
overrides and typed command-line values are merged into their plain-dict form (:data:`DEFAULTS`): every key
must exist there and carry a value of the same type (ints are accepted where floats are expected, ``None``
where the default is ``None`` or for optional paths), every number is range-checked (:data:`RANGES`), and
the result is returned as a frozen :class:`Config`.
"""

from __future__ import annotations

import copy
import math
import os
import re
import reprlib
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import yaml

from owks_cli.core.mesh.perturb import FAMILIES as PERTURBATIONS
from owks_cli.core.mesh.perturb import STRENGTHS
from owks_cli.core.optimize.mpso import MPSOParams
from owks_cli.core.retrieval.distances import METRICS
from owks_cli.core.retrieval.fusion import OBJECTIVES
from owks_cli.core.retrieval.names import DESCRIPTORS
from owks_cli.core.signatures.shapedna import FORMS
from owks_cli.core.signatures.wks import STANDARD_ALPHA
from owks_cli.errors import ConfigError


@dataclass(frozen=True)
class LabelsConfig:
    cla: str | None = None


@dataclass(frozen=True)
class MeshConfig:
    max_vertices: int = 500_000
    min_component_area: float = 0.0
    split_pinches: bool = False


@dataclass(frozen=True)
class LaplacianConfig:
    operator: str = "cotangent"
    mass: str = "voronoi"


@dataclass(frozen=True)
class EigenConfig:
    k: int = 300
    solver: str = "auto"
    tol: float = 1e-8
    seed: int = 0


@dataclass(frozen=True)
class WksConfig:
    n_energies: int = 100
    alpha: float = STANDARD_ALPHA


@dataclass(frozen=True)
class HistogramConfig:
    bins: int = 10
    quantile: float = 0.99
    weighted: bool = True


@dataclass(frozen=True)
class BaselinesConfig:
    hks_times: int = 100
    sihks_frequencies: int = 6
    gps_components: int = 20
    gps_pairs: int = 20000
    gps_bins: int = 32
    seed: int = 0


@dataclass(frozen=True)
class KeypointsConfig:
    pictures: bool = True


@dataclass(frozen=True)
class MpsoConfig:
    # The paper's Table 1, written once: the defaults of core/optimize/mpso.MPSOParams.
    swarm_size: int = MPSOParams.swarm_size
    iterations: int = MPSOParams.iterations
    w_max: float = MPSOParams.w_max
    w_min: float = MPSOParams.w_min
    c1: float = MPSOParams.c1
    c2: float = MPSOParams.c2
    bounds: tuple[float, float] = MPSOParams.bounds
    velocity_clamp: float = MPSOParams.velocity_clamp
    runs: int = 10
    seed: int = 0

    def params(self, **changes) -> MPSOParams:
        """The swarm settings as :class:`MPSOParams`, with ``changes`` (e.g. the bounds of another search)."""
        shared = {f.name: getattr(self, f.name) for f in fields(MPSOParams)}
        return MPSOParams(**(shared | changes))


@dataclass(frozen=True)
class SplitConfig:
    train_fraction: float = 0.5
    seed: int = 0


@dataclass(frozen=True)
class RetrievalConfig:
    metric: str = "l1"
    metrics: tuple[str, ...] = ()
    top: int = 6


@dataclass(frozen=True)
class SpectrumConfig:
    n: int = 50
    form: str = "scaled"
    metric: str = "l1"


@dataclass(frozen=True)
class BofConfig:
    words: int = 64
    columns: int = 8
    samples: int = 1000
    seed: int = 0
    metric: str = "chi2"


@dataclass(frozen=True)
class FusionConfig:
    components: tuple[str, ...] = ("shapedna", "bof-wks", "bof-hks", "wks-multiscale", "hks-multiscale", "sihks",
                                   "gps", "owks-global", "area")
    objective: str = "ft+dcg"
    weight_max: float = 1.0


@dataclass(frozen=True)
class SelectionConfig:
    # Choices made on held-out folds of the training split (docs/method.md §16).
    folds: int = 5
    seed: int = 0
    spectrum: bool = True  # ShapeDNA's length and metric chosen by the folds (false: spectrum.n and spectrum.metric)
    learned: bool = True  # the learnt metric lda, and its share in owks-fused
    metrics: bool = True  # the metrics of the descriptors beyond the paper (multi-scale histograms, bags of features)


@dataclass(frozen=True)
class RobustnessConfig:
    # Perturbed copies of the training shapes, each FAMILY:STRENGTH: lda is also fitted on them, and they are extra
    # queries of the fusion's choices and weights.
    augment: tuple[str, ...] = ()


@dataclass(frozen=True)
class Config:
    """A validated, frozen configuration: the one place every default is written.

    Each section is a frozen dataclass; :meth:`view` is a section as the plain dict that goes into a
    stage's key (canonical JSON of it), so a key depends on exactly the parameters of its stage.
    """

    dataset: str | None = None
    published: str | None = None
    workdir: str = "runs/default"
    jobs: int = 2
    backend: str = "loky"
    scheduler: str | None = None
    labels: LabelsConfig = field(default_factory=LabelsConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    laplacian: LaplacianConfig = field(default_factory=LaplacianConfig)
    eigen: EigenConfig = field(default_factory=EigenConfig)
    wks: WksConfig = field(default_factory=WksConfig)
    histogram: HistogramConfig = field(default_factory=HistogramConfig)
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    keypoints: KeypointsConfig = field(default_factory=KeypointsConfig)
    mpso: MpsoConfig = field(default_factory=MpsoConfig)
    split: SplitConfig = field(default_factory=SplitConfig)
    retrieval: RetrievalConfig = field(default_factory=RetrievalConfig)
    spectrum: SpectrumConfig = field(default_factory=SpectrumConfig)
    bof: BofConfig = field(default_factory=BofConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)

    def view(self, section: str) -> dict[str, Any]:
        """A section as a plain dict (tuples as lists), e.g. ``cfg.view("eigen")``."""
        return _plain(getattr(self, section))

    @property
    def workers(self) -> dict[str, Any]:
        """``jobs``, ``backend`` and ``scheduler``: the keywords of :func:`owks_cli.parallel.run_tasks`."""
        return {"jobs": self.jobs, "backend": self.backend, "scheduler": self.scheduler}


def _plain(obj) -> Any:
    if is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    return list(obj) if isinstance(obj, tuple) else obj


def _typed(cfg: dict[str, Any]) -> Config:
    """The validated plain dict as a frozen :class:`Config` (lists become tuples)."""
    sections = {f.name: f.default_factory for f in fields(Config) if f.default_factory is not MISSING}
    return Config(**{k: sections[k](**{n: tuple(x) if isinstance(x, list) else x for n, x in v.items()})
                     if k in sections else v for k, v in cfg.items()})


#: The defaults as a plain nested dict: the schema YAML files and ``--set`` overrides are checked against.
DEFAULTS: dict[str, Any] = _plain(Config())

CHOICES = {
    ("backend",): ("loky", "dask", "sequential"),
    ("published",): (None, "shrec11", "shrec15"),
    ("laplacian", "operator"): ("cotangent", "robust"),
    ("laplacian", "mass"): ("voronoi", "barycentric"),
    ("eigen", "solver"): ("auto", "reference", "fast"),
    ("retrieval", "metric"): METRICS,
    ("spectrum", "form"): FORMS,
    ("spectrum", "metric"): ("l1", "l2"),
    ("bof", "metric"): METRICS,
    ("fusion", "objective"): OBJECTIVES,
}

#: Numeric parameters and the values they accept.
_AT_LEAST_1, _AT_LEAST_0 = ((lambda v: v >= 1), ">= 1"), ((lambda v: v >= 0), ">= 0")
_POSITIVE, _FRACTION = ((lambda v: v > 0), "> 0"), ((lambda v: 0 < v <= 1), "> 0 and <= 1")


def _between(lo: int, hi: int, why: str = "") -> tuple:
    return (lambda v: lo <= v <= hi), f"an integer from {lo} to {hi}{why}"


#: The WKS variance factors owks accepts (the paper's search range is [1, 30]).
ALPHA_RANGE = (1e-3, 1e3)

#: Upper bounds keep a typo from exhausting memory or time after the eigenpairs were computed: histograms of 10^8
#: bins, 10^5 k-means words, one worker per mesh.
RANGES = {
    ("jobs",): _between(1, 1024),
    ("mesh", "max_vertices"): ((lambda v: v >= 4), ">= 4"),
    ("mesh", "min_component_area"): ((lambda v: 0 <= v < 0.5), ">= 0 and < 0.5 (a fraction of the surface area)"),
    ("eigen", "k"): _between(4, 100_000, " (WKS needs at least 2 non-zero eigenvalues)"),
    ("eigen", "tol"): _FRACTION,
    ("eigen", "seed"): _AT_LEAST_0,
    ("wks", "n_energies"): _between(2, 10_000),
    ("wks", "alpha"): ((lambda v: ALPHA_RANGE[0] <= v <= ALPHA_RANGE[1]), f"from {ALPHA_RANGE[0]:g} to "
                       f"{ALPHA_RANGE[1]:g} (sigma = alpha * delta; beyond, the WKS weights underflow or flatten)"),
    ("histogram", "bins"): _between(1, 10_000),
    ("histogram", "quantile"): _FRACTION,
    ("baselines", "hks_times"): _between(1, 10_000),
    # SI-HKS: 513 log-times (docs/method.md §5), so 512 differences and 257 frequencies at most
    ("baselines", "sihks_frequencies"): _between(1, 257),
    ("baselines", "gps_components"): _AT_LEAST_1,
    ("baselines", "gps_pairs"): _between(1, 10_000_000),
    ("baselines", "gps_bins"): _between(1, 10_000),
    ("baselines", "seed"): _AT_LEAST_0,
    ("mpso", "swarm_size"): _AT_LEAST_1,
    ("mpso", "iterations"): _AT_LEAST_1,
    ("mpso", "w_max"): _AT_LEAST_0,
    ("mpso", "w_min"): _AT_LEAST_0,
    ("mpso", "c1"): _AT_LEAST_0,
    ("mpso", "c2"): _AT_LEAST_0,
    ("mpso", "velocity_clamp"): _FRACTION,
    ("mpso", "runs"): _AT_LEAST_1,
    ("mpso", "seed"): _AT_LEAST_0,
    ("split", "train_fraction"): ((lambda v: 0 < v < 1), "> 0 and < 1"),
    ("split", "seed"): _AT_LEAST_0,
    ("retrieval", "top"): _AT_LEAST_1,
    ("spectrum", "n"): _AT_LEAST_1,
    ("bof", "words"): _between(2, 10_000),
    ("bof", "columns"): _AT_LEAST_1,
    ("bof", "samples"): _AT_LEAST_1,
    ("bof", "seed"): _AT_LEAST_0,
    ("fusion", "weight_max"): _POSITIVE,
    ("selection", "folds"): _between(2, 100),
    ("selection", "seed"): _AT_LEAST_0,
}

_OPTIONAL = {("dataset",), ("published",), ("scheduler",), ("labels", "cla")}

#: A config is a few hundred bytes; anything this large is not one (and is refused before parsing).
MAX_CONFIG_BYTES = 1 << 20

# Messages quote a value briefly: a value may be huge (or self-similar) and must not be expanded whole.
_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxlist, _repr.maxdict, _repr.maxstring, _repr.maxother = 2, 4, 4, 40, 40
_short = _repr.repr


class _Loader(yaml.SafeLoader):
    """Safe YAML without anchors and aliases: a config needs none, and aliases can nest exponentially."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.YAMLError(f"line {mark.line + 1}: aliases (*name) are not allowed in a config")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.YAMLError(f"line {key_node.start_mark.line + 1}: key {key!r} given twice (the second "
                                     "would replace the first silently)")
            seen.add(key) if isinstance(key, (str, int, float, bool)) else None
        return super().construct_mapping(node, deep=deep)


def _parse_yaml(text: str):
    """Parse one YAML document with :class:`_Loader`; nesting beyond Python's recursion limit is an error."""
    try:
        return yaml.load(text, Loader=_Loader)
    except RecursionError:
        raise yaml.YAMLError("nested too deeply") from None


#: The configs shipped with owks. The repository keeps them in its top-level configs/ folder, which pyproject.toml
#: installs as owks_cli/configs; an editable install maps that package onto configs/ but cannot import it (a
#: namespace package inside a regular one), so the folder is found on disk: the installed one, else the checkout's.
SHIPPED = next((p for p in (Path(__file__).parent / "configs", Path(__file__).parents[1] / "configs")
                if p.is_dir()), None)

#: The keys holding paths: a config file's relative ones are rebased, a leading ``${NAME}`` is expanded.
_PATH_KEYS = (("dataset",), ("workdir",), ("labels", "cla"))
#: The path keys that must exist to be used (the work folder is created).
_INPUT_KEYS = (("dataset",), ("labels", "cla"))
_ENV_PATH = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}(/.*)?")


def shipped_configs() -> dict[str, Path]:
    """The configs shipped with owks, by name (the file's stem: ``shrec11``), sorted; empty without the folder."""
    return {p.stem: p for p in sorted(SHIPPED.glob("*.yaml"))} if SHIPPED is not None else {}


def find_config(name: str | Path) -> Path:
    """The config file ``name`` stands for: an existing path; else the shipped config of a bare name (no folder,
    ``.yaml`` optional, e.g. ``shrec11``); else ``name`` as a path, which the reader reports as missing.

    Raises
    ------
    ConfigError
        ``name`` is a bare name that is neither a file nor a shipped config; the message lists the shipped ones.
    """
    path = Path(name)
    if path.exists() or "/" in str(name) or os.sep in str(name):
        return path
    shipped = shipped_configs()
    stem = str(name).removesuffix(".yaml")
    if stem not in shipped:
        raise ConfigError(f"{name}: cannot read config: no such file, nor a config shipped with owks (shipped: "
                          f"{', '.join(shipped) or 'none, the package has no configs folder'})")
    return shipped[stem]


def load_config(path: str | Path | None = None, overrides: list[str] = (),
                values: dict[str, Any] | None = None, base: dict[str, Any] | None = None) -> Config:
    """Defaults, updated by ``base`` (dotted key -> value: e.g. the parameters a work folder's collection was built
    with), the YAML file at ``path`` (or a shipped config's name: :func:`find_config`), ``key.sub=value``
    overrides (values parsed as YAML) and ``values`` (dotted key -> Python value, e.g. typed command-line options),
    validated.

    Relative paths inside the file (dataset, workdir, labels.cla) are taken relative to the file's folder; in a
    shipped config, relative to the current folder (nothing is to be written inside the installed package). A path
    may start with ``${NAME}``, the folder in the environment variable NAME (relative to the current folder).
    """
    return _typed(effective_config(path, overrides, values, base)[0])


def effective_config(path: str | Path | None = None, overrides: list[str] = (),
                     values: dict[str, Any] | None = None,
                     base: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The validated config of :func:`load_config` in plain form (as :data:`DEFAULTS`), and where each value came
    from.

    Returns
    -------
    cfg : dict
        Nested like :data:`DEFAULTS`, with the effective values (paths rebased and expanded).
    sources : dict
        Nested like ``cfg``, a string for each value: ``"default"``, the config file's path, ``"--set"``,
        ``"command line"`` (``values``) or ``"the work folder's collection.json"`` (``base``): the last that set it.

    Raises
    ------
    ConfigError
        An unreadable file, an unknown key, a value of the wrong type or out of range, a ``${NAME}`` path whose
        variable is unset or (dataset, labels.cla) names nothing; one line naming the key or file.
    """
    cfg, sources = copy.deepcopy(DEFAULTS), _sources(DEFAULTS, "default")
    for key, value in (base or {}).items():
        _merge(cfg, _nest(key.split("."), value), DEFAULTS, (), "the work folder's collection.json", sources)
    unusable = {}
    if path is not None:
        path = find_config(path)
        data = _read_config(path)
        _merge(cfg, data, DEFAULTS, (), str(path), sources)
        folder = Path.cwd() if SHIPPED is not None and path.resolve().parent == SHIPPED.resolve() else path.parent
        for keys in _PATH_KEYS:
            why = _rebase(cfg, keys, folder, data, str(path))
            if why:
                unusable[keys] = why
    for item in overrides:
        keys, value = _parse_override(item)
        _merge(cfg, _nest(keys, value), DEFAULTS, (), "--set", sources)
    for key, value in (values or {}).items():
        _merge(cfg, _nest(key.split("."), str(value) if isinstance(value, Path) else value), DEFAULTS, (),
               "command line", sources)
    for keys, why in unusable.items():
        if _value(sources, keys) == str(path):  # not replaced by --set or an option
            raise ConfigError(why)
    _check_values(cfg)
    return cfg, sources


def _sources(schema: dict, source: str) -> dict:
    """``schema``'s nesting with ``source`` for every value."""
    return {k: _sources(v, source) if isinstance(v, dict) else source for k, v in schema.items()}


def _read_config(path: Path) -> dict:
    """The mapping of the YAML file at ``path`` (not yet checked against the schema)."""
    try:
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder, expected a YAML config file")
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{path}: {path.stat().st_size} bytes, not a config (limit {MAX_CONFIG_BYTES})")
        data = _parse_yaml(path.read_bytes().decode("utf-8-sig")) or {}
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


#: Settings of a run rather than of its results: where it reads and writes and on how many workers, what it prints
#: and draws. Neither an artefact's key nor a collection's identity depends on them.
RUN_SETTINGS = ("dataset", "published", "workdir", "jobs", "backend", "scheduler")


def histogram_block(name: str, cfg: Config) -> int:
    """Values per histogram in a histogrammed descriptor's row: its bins (the metric emd compares block by block)."""
    return cfg.baselines.gps_bins if name == "gps" else cfg.histogram.bins


def result_settings(cfg: Config) -> dict[str, Any]:
    """``cfg`` as a plain nested dict (sections as dicts, tuples as lists) without :data:`RUN_SETTINGS`: what a
    collection's results were computed with (an index freezes it, a collection record flattens it)."""
    return {k: v for k, v in _plain(cfg).items() if k not in RUN_SETTINGS}


def config_from_plain(data: dict, source: str) -> Config:
    """A validated :class:`Config` from the plain-dict form (e.g. what an index froze), defaults where it is silent.

    Raises
    ------
    ConfigError
        An unknown key, a value of the wrong type or out of range; the message names ``source``.
    """
    cfg = copy.deepcopy(DEFAULTS)
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a config mapping, got {type(data).__name__}")
    _merge(cfg, data, DEFAULTS, (), source)
    _check_values(cfg)
    return _typed(cfg)


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected key.sub=value")
    key, raw = item.split("=", 1)
    try:
        value = _parse_yaml(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"--set {item!r}: value is not valid YAML") from None
    return key.strip().split("."), value


def _nest(keys: list[str], value: Any) -> dict:
    for k in reversed(keys):
        value = {k: value}
    return value


def _merge(cfg: dict, data: dict, schema: dict, where: tuple, source: str, sources: dict | None = None) -> None:
    """Check ``data`` against ``schema`` and write it into ``cfg``; ``sources`` (nested like ``cfg``) records
    ``source`` for each value written."""
    for k, v in data.items():
        if not isinstance(k, str):
            raise ConfigError(f"{source}: key {_short(k)} in {'.'.join(where) or 'the top level'} is not a name "
                              f"(got {type(k).__name__}; quote it if it is one)")
        here = where + (k,)
        name = ".".join(here)
        if k not in schema:
            raise ConfigError(f"{source}: unknown key {_short(name)} (known: {', '.join(sorted(schema))})")
        default = schema[k]
        if isinstance(default, dict):
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: {name} expected a mapping, got {type(v).__name__}")
            _merge(cfg[k], v, default, here, source, None if sources is None else sources[k])
            continue
        cfg[k] = _coerce(v, default, here, source)
        if sources is not None:
            sources[k] = source


def _coerce(v: Any, default: Any, here: tuple, source: str) -> Any:
    name = ".".join(here)
    if v is None and (default is None or here in _OPTIONAL):
        return None
    if default is None or here in _OPTIONAL:
        if not isinstance(v, str):
            raise ConfigError(f"{source}: {name} expected a string or null, got {type(v).__name__} {_short(v)}")
        return v
    if isinstance(default, bool):
        ok = isinstance(v, bool)
    elif isinstance(default, int):
        ok = isinstance(v, int) and not isinstance(v, bool)
    elif isinstance(default, float):
        v = _float_spelling(v)
        ok = _finite_number(v)
        v = float(v) if ok else v
    elif _string_list(default):
        ok = isinstance(v, list) and all(isinstance(x, str) for x in v)
    elif isinstance(default, list):
        ok = isinstance(v, list) and len(v) == len(default) and all(_finite_number(x) for x in v)
        v = [float(x) for x in v] if ok else v
    else:
        ok = isinstance(v, type(default))
    if not ok:
        want = ("a list of strings" if _string_list(default) else
                {list: f"a list of {len(default) if isinstance(default, list) else 0} finite numbers",
                 float: "a finite number"}.get(type(default), type(default).__name__))
        raise ConfigError(f"{source}: {name} expected {want}, got {type(v).__name__} {_short(v)}")
    return v


#: A number as people write it: YAML 1.1 (PyYAML) reads ``1e-9`` and ``1E5`` (no dot) as strings.
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _float_spelling(v: Any) -> Any:
    """``v`` as a float when it is a string spelling a finite number (``1e-9``, ``+1E5``, ``.5``), else unchanged."""
    return float(v) if isinstance(v, str) and _FLOAT.fullmatch(v.strip()) else v


def _string_list(default: Any) -> bool:
    """Whether a default is a list of names (any length) rather than a fixed-length list of numbers."""
    return isinstance(default, list) and (not default or isinstance(default[0], str))


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _rebase(cfg: dict, keys: tuple, base: Path, data: dict, source: str) -> str | None:
    """Take the path at ``keys`` of a config file's ``data`` relative to ``base``, into ``cfg``; a leading
    ``${NAME}`` from the environment instead.

    Returns
    -------
    str or None
        Why the path cannot be used (NAME unset; an input that does not exist), for the caller to raise unless a
        later ``--set`` replaces it.
    """
    node = data
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            return None
        node = node[k]
    target = cfg
    for k in keys[:-1]:
        target = target[k]
    env = _ENV_PATH.fullmatch(node) if isinstance(node, str) else None
    if env is None:
        if isinstance(node, str) and not Path(node).expanduser().is_absolute():
            target[keys[-1]] = str((base / node).resolve())
        return None
    name, var, rest = ".".join(keys), env[1], (env[2] or "").lstrip("/")
    what = f"the folder that holds {rest}" if rest else "the path"
    if not os.environ.get(var):
        return (f"{name}: {node} in {source} needs the environment variable {var}, which is not set: set {var} to "
                f"{what}, or give --set {name}=PATH")
    tried = Path(os.environ[var], rest).expanduser().resolve()
    target[keys[-1]] = str(tried)
    if keys in _INPUT_KEYS and not tried.exists():
        return (f"{name}: {tried} does not exist ({node} with {var}={os.environ[var]}, in {source}): set {var} to "
                f"{what}, or give --set {name}=PATH")
    return None


def _value(cfg: dict, keys: tuple) -> Any:
    for k in keys:
        cfg = cfg[k]
    return cfg


def _check_values(cfg: dict) -> None:
    for keys, allowed in CHOICES.items():
        if _value(cfg, keys) not in allowed:
            raise ConfigError(f"{'.'.join(keys)}: expected one of {', '.join(map(str, allowed))}, "
                              f"got {_value(cfg, keys)!r}")
    for keys, (ok, what) in RANGES.items():
        if not ok(_value(cfg, keys)):
            raise ConfigError(f"{'.'.join(keys)}: expected {what}, got {_value(cfg, keys)}")
    if cfg["mpso"]["w_min"] > cfg["mpso"]["w_max"]:
        raise ConfigError(f"mpso.w_min: expected <= w_max ({cfg['mpso']['w_max']}), got {cfg['mpso']['w_min']}")
    lo, hi = cfg["mpso"]["bounds"]
    if not 0 < lo < hi:
        raise ConfigError(f"mpso.bounds: expected 0 < low < high, got {[lo, hi]}")
    for name in cfg["fusion"]["components"]:
        _check_descriptor("fusion.components", name, [d for d in DESCRIPTORS if d != "owks-fused"])
    for item in cfg["retrieval"]["metrics"]:
        _check_descriptor("retrieval.metrics", item.partition("=")[0], DESCRIPTORS)
    for item in cfg["robustness"]["augment"]:
        family, _, strength = item.partition(":")
        if family not in PERTURBATIONS or strength not in {str(s) for s in STRENGTHS}:
            raise ConfigError(f"robustness.augment: expected entries FAMILY:STRENGTH with a family of "
                              f"{', '.join(PERTURBATIONS)} and a strength 1 to 5, got {_short(item)}")
    if "lda" in cfg["fusion"]["components"]:
        raise ConfigError("fusion.components: lda is not weighted as a component: the folds choose its share in the "
                          "fusion (selection.learned)")
    if "owks-paper" in cfg["fusion"]["components"]:
        raise ConfigError("fusion.components: owks-paper describes each shape with its own class's alpha (it uses "
                          "the query's label), so a fusion of it would not be leakage-free")
    for item in cfg["retrieval"]["metrics"]:
        name, _, metric = item.partition("=")
        if not name or metric not in METRICS:
            raise ConfigError(f"retrieval.metrics: expected entries DESCRIPTOR=METRIC with a metric of "
                              f"{', '.join(METRICS)}, got {_short(item)}")
    if cfg["backend"] == "dask" and not cfg["scheduler"]:
        raise ConfigError("scheduler: backend dask needs a scheduler address (e.g. tcp://host:8786)")
    if cfg["scheduler"] and not _SCHEDULER.fullmatch(cfg["scheduler"]):
        raise ConfigError(f"scheduler: expected an address like tcp://host:8786, got {_short(cfg['scheduler'])}")
    if cfg["bof"]["words"] > cfg["bof"]["samples"]:
        raise ConfigError(f"bof.words: expected at most bof.samples ({cfg['bof']['samples']}: the features each "
                          f"training shape gives the k-means), got {cfg['bof']['words']}")


#: A dask scheduler address: an optional protocol, a host and a port.
_SCHEDULER = re.compile(r"([a-z][a-z0-9+.-]*://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}/?")


def _check_descriptor(key: str, name: str, known) -> None:
    """Refuse a descriptor name that owks does not compute, with the nearest names (a typo must not be dropped)."""
    import difflib

    if name not in known:
        near = difflib.get_close_matches(name, known, n=2, cutoff=0.6)
        hint = f"; did you mean {' or '.join(near)}?" if near else f" (known: {', '.join(known)})"
        raise ConfigError(f"{key}: no descriptor {_short(name)}{hint}")

"""YAML configuration: defaults, validation, ``--set`` overrides and per-stage parameter views.

A config is a plain nested dict validated against :data:`DEFAULTS`: every key must exist there and carry a
value of the same type (ints are accepted where floats are expected, ``None`` where the default is
``None`` or for optional paths).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

DEFAULTS: dict[str, Any] = {
    "dataset": None,
    "workdir": "runs/default",
    "jobs": 2,
    "backend": "loky",
    "scheduler": None,
    "labels": {"cla": None},
    "mesh": {"max_vertices": 500_000},
    "laplacian": {"mass": "voronoi"},
    "eigen": {"k": 300, "solver": "auto", "tol": 1e-8, "seed": 0},
    "wks": {"n_energies": 100, "alpha": 7.0},
    "histogram": {"bins": 10, "quantile": 0.99, "weighted": True},
    "baselines": {"hks_times": 100, "sihks_frequencies": 6, "gps_components": 20, "gps_pairs": 20000,
                  "gps_bins": 32, "seed": 0},
    "mpso": {"swarm_size": 10, "iterations": 50, "w_max": 0.9, "w_min": 0.4, "c1": 2.0, "c2": 2.0,
             "bounds": [1.0, 30.0], "velocity_clamp": 0.2, "runs": 10, "seed": 0},
    "split": {"train_fraction": 0.5, "seed": 0},
    "retrieval": {"metric": "l1", "top": 6},
}

CHOICES = {
    ("backend",): ("loky", "dask", "sequential"),
    ("laplacian", "mass"): ("voronoi", "barycentric"),
    ("eigen", "solver"): ("auto", "reference", "fast"),
    ("retrieval", "metric"): ("l1", "l2", "chi2"),
}

_OPTIONAL = {("dataset",), ("scheduler",), ("labels", "cla")}


def load_config(path: str | Path | None = None, overrides: list[str] = (),
                values: dict[str, Any] | None = None) -> dict[str, Any]:
    """Defaults, updated by the YAML file at ``path``, ``key.sub=value`` overrides (values parsed as YAML)
    and ``values`` (dotted key -> Python value, e.g. typed command-line options), validated.

    Relative paths inside the file (dataset, workdir, labels.cla) are taken relative to the file's folder.
    """
    cfg = copy.deepcopy(DEFAULTS)
    if path is not None:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read config ({exc.strerror or exc})") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: invalid YAML ({str(exc).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
        _merge(cfg, data, DEFAULTS, (), str(path))
        for keys in (("dataset",), ("workdir",), ("labels", "cla")):
            _rebase(cfg, keys, path.parent, data)
    for item in overrides:
        keys, value = _parse_override(item)
        _merge(cfg, _nest(keys, value), DEFAULTS, (), "--set")
    for key, value in (values or {}).items():
        _merge(cfg, _nest(key.split("."), str(value) if isinstance(value, Path) else value), DEFAULTS, (),
               "command line")
    _check_values(cfg)
    return cfg


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected key.sub=value")
    key, raw = item.split("=", 1)
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"--set {item!r}: value is not valid YAML") from None
    return key.strip().split("."), value


def _nest(keys: list[str], value: Any) -> dict:
    for k in reversed(keys):
        value = {k: value}
    return value


def _merge(cfg: dict, data: dict, schema: dict, where: tuple, source: str) -> None:
    for k, v in data.items():
        here = where + (k,)
        name = ".".join(here)
        if k not in schema:
            raise ConfigError(f"{source}: unknown key {name!r} (known: {', '.join(sorted(schema))})")
        default = schema[k]
        if isinstance(default, dict):
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: {name} expected a mapping, got {type(v).__name__}")
            _merge(cfg[k], v, default, here, source)
            continue
        cfg[k] = _coerce(v, default, here, source)


def _coerce(v: Any, default: Any, here: tuple, source: str) -> Any:
    name = ".".join(here)
    if v is None and (default is None or here in _OPTIONAL):
        return None
    if default is None or here in _OPTIONAL:
        if not isinstance(v, str):
            raise ConfigError(f"{source}: {name} expected a string or null, got {type(v).__name__} {v!r}")
        return v
    if isinstance(default, bool):
        ok = isinstance(v, bool)
    elif isinstance(default, int):
        ok = isinstance(v, int) and not isinstance(v, bool)
    elif isinstance(default, float):
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        v = float(v) if ok else v
    elif isinstance(default, list):
        ok = isinstance(v, list) and len(v) == len(default) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        v = [float(x) for x in v] if ok else v
    else:
        ok = isinstance(v, type(default))
    if not ok:
        want = f"a list of {len(default)} numbers" if isinstance(default, list) else type(default).__name__
        raise ConfigError(f"{source}: {name} expected {want}, got {type(v).__name__} {v!r}")
    return v


def _rebase(cfg: dict, keys: tuple, base: Path, data: dict) -> None:
    node = data
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            return
        node = node[k]
    target = cfg
    for k in keys[:-1]:
        target = target[k]
    if isinstance(node, str) and not Path(node).expanduser().is_absolute():
        target[keys[-1]] = str((base / node).resolve())


def _check_values(cfg: dict) -> None:
    for keys, allowed in CHOICES.items():
        v = cfg
        for k in keys:
            v = v[k]
        if v not in allowed:
            raise ConfigError(f"{'.'.join(keys)}: expected one of {', '.join(allowed)}, got {v!r}")
    positive = [("jobs",), ("eigen", "k"), ("wks", "n_energies"), ("histogram", "bins"), ("mpso", "runs")]
    for keys in positive:
        v = cfg[keys[0]] if len(keys) == 1 else cfg[keys[0]][keys[1]]
        if v < 1:
            raise ConfigError(f"{'.'.join(keys)}: expected >= 1, got {v}")
    if not 0 < cfg["histogram"]["quantile"] <= 1:
        raise ConfigError(f"histogram.quantile: expected in (0, 1], got {cfg['histogram']['quantile']}")
    if not 0 < cfg["split"]["train_fraction"] < 1:
        raise ConfigError(f"split.train_fraction: expected in (0, 1), got {cfg['split']['train_fraction']}")
    if cfg["wks"]["alpha"] <= 0:
        raise ConfigError(f"wks.alpha: expected > 0, got {cfg['wks']['alpha']}")
    lo, hi = cfg["mpso"]["bounds"]
    if not 0 < lo < hi:
        raise ConfigError(f"mpso.bounds: expected 0 < low < high, got {[lo, hi]}")
    if cfg["backend"] == "dask" and not cfg["scheduler"]:
        raise ConfigError("scheduler: backend dask needs a scheduler address (e.g. tcp://host:8786)")

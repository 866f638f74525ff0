"""A dataset: its meshes, their class labels (and the rule that gave them), and the train/test split."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from owks_cli.errors import ConfigError
from owks_cli.io.labels import infer_labels, read_labels_file, train_test_split
from owks_cli.io.mesh_io import SUFFIXES, discover
from owks_cli.io.safe_names import check_class_name, check_mesh_id


@dataclass(frozen=True)
class Dataset:
    """Meshes in id order with labels; ``train``/``test`` are index arrays of the seeded per-class split."""

    ids: list[str]
    paths: list[Path]
    labels: list[str]
    rule: str
    train: np.ndarray
    test: np.ndarray

    def __post_init__(self) -> None:
        # Ids become folder names under W/meshes: refuse an unsafe one before any work.
        for mid, path in zip(self.ids, self.paths):
            check_mesh_id(mid, str(path))

    @property
    def classes(self) -> list[str]:
        return sorted(set(self.labels))

    def members(self, cls: str, subset: str = "all") -> list[int]:
        """Indices of the shapes of class ``cls`` in ``subset`` ("all", "train" or "test"), ascending."""
        pool = {"all": range(len(self.ids)), "train": self.train, "test": self.test}[subset]
        return [int(i) for i in pool if self.labels[i] == cls]


def _label_file(path: str | Path) -> dict[str, str]:
    """A ``.cla`` file's or a ``FILE<TAB>CLASS`` TSV's classes, a TSV's file names taken without their mesh suffix
    (``cat0.off`` names the shape ``cat0``), as the ids are."""
    found = read_labels_file(path)
    return {str(Path(name).with_suffix("")) if Path(name).suffix.lower() in SUFFIXES else name: cls
            for name, cls in found.items()}


def load_dataset(paths: list[str | Path], cla: str | Path | None, train_fraction: float, seed: int,
                 exclude: tuple[str | Path, ...] = ()) -> Dataset:
    """Discover meshes (none under the folders in ``exclude``) and label them: ``cla`` (a ``.cla`` file or a
    ``FILE<TAB>CLASS`` TSV) if given, else a single
    ``*.cla`` in the (first) dataset folder, else sub-folder names, else leading letters of the file names."""
    meshes = discover(paths, exclude)
    if cla is None and len(paths) == 1 and Path(paths[0]).is_dir():
        found = sorted(Path(paths[0]).glob("*.cla"))
        if len(found) > 1:
            raise ConfigError(f"{paths[0]}: several .cla files ({', '.join(f.name for f in found)}); choose one with "
                              "labels.cla")
        cla = found[0] if found else None
    ids = [mid for mid, _ in meshes]
    labels, rule = infer_labels(ids, _label_file(cla) if cla is not None else None)
    source = str(cla) if cla is not None else f"labels from {rule}"
    for name in sorted(set(labels)):
        check_class_name(name, source)
    train, test = train_test_split(labels, train_fraction, seed)
    return Dataset(ids, [p for _, p in meshes], list(labels), rule if cla is None else f"cla ({cla})", train, test)

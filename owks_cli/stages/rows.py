"""One shape's descriptor rows from its describe artefact: the batch (:mod:`owks_cli.stages.retrieve`), the queries
(:mod:`owks_cli.stages.query`) and the training copies (:mod:`owks_cli.stages.augment`) all compute them here, so a
byte copy of a collection mesh asked as a query gets that mesh's rows."""

from __future__ import annotations

import time

import numpy as np

from owks_cli.config import Config
from owks_cli.core.histogram import weighted_histograms
from owks_cli.core.retrieval.bag_of_features import Vocabulary, bof_features
from owks_cli.errors import ArtefactError
from owks_cli.io.readers import Described
from owks_cli.stages.vocabulary import BOF_SIGNATURES

#: The signatures (describe.h5's ``signature_seconds``, or recomputed) each descriptor is computed from, for its cost.
SIGNATURES_OF = {"owks": ("wks", "owks"), "wks": ("wks", "owks"), "wks-multiscale": ("wks", "wks_multiscale"),
                 "hks": ("hks",), "hks-multiscale": ("hks",), "sihks": ("sihks",), "gps": ("gps",),
                 "bof-wks": ("wks", "wks_multiscale"), "bof-hks": ("hks",), "shapedna": (), "area": ()}


class Shape:
    """One shape's inputs to the descriptors: vertex areas (n,), per-vertex or sampled ``columns``
    (name -> (values (n, c) or (p, 1), per-vertex?)) to histogram, finished descriptor ``vectors``, the
    seconds its signatures took (describe's ``signature_seconds`` and the eigenpairs' ``eigen``) and the
    recomputed ``signatures`` (:func:`read_described`)."""

    def __init__(self, mass: np.ndarray, columns: dict, vectors: dict, seconds: dict, signatures: dict):
        self.mass, self.columns, self.vectors, self.seconds = mass, columns, vectors, seconds
        self.signatures = signatures


def shape_inputs(described: Described, name: str, protocols: dict[str, object], aliases: dict[str, str],
                 describe_alpha: float, vocabularies: dict[str, Vocabulary], cfg: Config,
                 paper_alpha: float | None = None) -> Shape:
    """One shape's :class:`Shape` from its :func:`read_described` (OWKS at another alpha from its eigenpairs, where
    a protocol needs it); nothing for the ``aliases``. ``paper_alpha``: its class's alpha, for ``owks-paper`` (a
    query has none: the protocol must then be left out of ``protocols``). The batch and the query path both call
    it, so a byte copy of a collection mesh asked as a query gets that mesh's rows."""
    art, eig, derived = described.art, described.eig, described.signatures
    if art.attrs["params"]["alpha"] != describe_alpha:
        raise ArtefactError(f"{name}: described at alpha {art.attrs['params']['alpha']}, the others at "
                            f"{describe_alpha}")
    cols = {"owks": (art["owks"][:, None], True),
            "wks": (art["wks7"][:, None], True),
            "wks-multiscale": (derived["wks_multiscale"], True),
            "hks": (derived["hks"][:, :1], True),
            "hks-multiscale": (derived["hks"], True),
            "sihks": (art["sihks"], True),
            "gps": (art["gps_distances"][:, None], False)}
    cols = {n: c for n, c in cols.items() if n not in aliases}
    for protocol, a in protocols.items():
        if protocol not in aliases:
            alpha = paper_alpha if protocol == "owks-paper" else a
            cols[protocol] = (described.basis.owks(np.atleast_1d(np.asarray(alpha, float))), True)
    # The whole spectrum: the length N common to every shape is known once all are read.
    vectors = {"shapedna": np.asarray(art["evals"], float), "area": np.log([float(art["area"])])}
    info = art.attrs["info"]
    seconds = dict(info.get("signature_seconds", {}), eigen=info.get("eigen_seconds") or 0.0) | described.seconds
    for bag, voc in vocabularies.items():
        t0 = time.perf_counter()
        vectors[bag] = voc.histogram(bof_features(derived[BOF_SIGNATURES[bag]], cfg.bof.columns), eig["mass"])
        seconds[bag] = time.perf_counter() - t0
    return Shape(eig["mass"], cols, vectors, seconds, derived)


def descriptor_rows(shape: Shape, ranges: dict[str, tuple], cfg: Config) -> tuple[dict, dict]:
    """A shape's descriptor rows (histograms over the shared ``ranges``, and its vectors; ShapeDNA still the whole
    spectrum), and the seconds spent per descriptor (its signatures' and its histograms')."""
    h = cfg.histogram
    rows: dict[str, np.ndarray] = {}
    spent: dict[str, float] = {}
    for name, (vals, per_vertex) in shape.columns.items():
        t0 = time.perf_counter()
        bins = h.bins if per_vertex else cfg.baselines.gps_bins
        w = shape.mass if (per_vertex and h.weighted) else None
        # In the values' own precision: the histogram computes its bin indices in float64 whatever it is given.
        rows[name] = weighted_histograms(vals, w, bins, *ranges[name]).ravel()
        spent[name] = time.perf_counter() - t0
    rows |= shape.vectors
    for name in rows:
        parts = SIGNATURES_OF.get(name, ("wks", "owks")) + (name,)  # OWKS protocols: the WKS basis
        spent[name] = spent.get(name, 0.0) + sum(shape.seconds.get(part, 0.0) for part in parts)
    spent["eigen"] = shape.seconds["eigen"]
    return rows, spent

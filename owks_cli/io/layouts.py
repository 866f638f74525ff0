"""Each stage's artefact layout (its datasets and their shapes, verified on every read) and what each dataset holds
(written as its ``description`` attribute)."""

from __future__ import annotations

#: Each stage's layout, verified on every read: dataset -> shape (ints fixed, strings named axes that must
#: agree; ``G/*`` applies to every member of group G), and integer datasets -> the named axis they index.
LAYOUTS: dict[str, tuple[dict[str, tuple], dict[str, str]]] = {
    "laplacian": ({"V": ("n", 3), "F": ("m", 3), "stiffness": ("n", "n"), "mass": ("n",)}, {"F": "n"}),
    "eigen": ({"evals": ("k",), "evecs": ("n", "k")}, {}),
    "describe": ({"evals": ("k",), "area": (), "owks": ("n",), "keypoints": ("p",), "wks7": ("n",),
                  "sihks": ("n", "F"), "gps_distances": ("g",)},
                 {"keypoints": "n"}),
    "optimize": ({"gbest": ("r", "t"), "best_fitness": ("r", "t"), "positions": ("r", "t", "s"),
                  "fitness": ("r", "t", "s"), "seeds": ("r",)}, {}),
    "retrieve": ({"ids": ("N",), "labels": ("N",), "train": ("a",), "test": ("b",), "D/*": ("N", "N")},
                 {"train": "N", "test": "N"}),
    "fusion": ({"gbest_fitness": ("r", "t"), "gbest": ("r", "t", "k"), "weights": ("m",), "scales": ("m",),
                "seeds": ("r",)}, {}),
    "index": ({"ids": ("N",), "labels": ("N",), "sha256": ("N",), "added": ("N",)}, {}),
    "vocabulary": ({"bof-wks/words": ("W", "f"), "bof-wks/mean": ("f",), "bof-wks/scale": ("f",),
                    "bof-wks/sigma": (), "bof-hks/words": ("W", "h"), "bof-hks/mean": ("h",),
                    "bof-hks/scale": ("h",), "bof-hks/sigma": ()}, {}),
}


#: The learnt metric's arrays, in the retrieval artefact and the index (docs/method.md §16).
_LEARNT = {"mean": "(d,) training mean of each column of the learnt metric's concatenated inputs (info)",
           "scale": "(d,) its scale: training standard deviation times the square root of the block's width",
           "bound": "(d,) standardised values are clipped to +-bound (6 training standard deviations)",
           "center": "(d,) mean of the standardised training rows",
           "P": "(d, q) discriminant projection: a shape's row is (clip((x - mean) / scale, +-bound) - center) @ P"}

#: What each dataset holds, written as its ``description`` attribute (docs/method.md has the formulas). A key
#: ``G/*`` describes every member of group G; "{}" is replaced by the member's name.
DESCRIPTIONS: dict[str, dict[str, str]] = {
    "laplacian": {
        "V": "(n, 3) vertex positions after centring on the area-weighted centroid and scaling to unit area",
        "F": "(m, 3) triangles, vertex indices 0..n-1, outward orientation",
        "stiffness": "(n, n) cotangent stiffness L = -cotmatrix, symmetric positive semi-definite, CSC",
        "stiffness/data": "non-zero values of the CSC stiffness", "stiffness/indices": "CSC row indices",
        "stiffness/indptr": "CSC column pointers",
        "mass": "(n,) lumped mass (vertex areas) of the unit-area mesh, > 0, summing to 1",
    },
    "eigen": {
        "evals": "(k,) eigenvalues of L phi = lambda M phi, ascending, lambda_0 ~ 0 (unit-area mesh)",
        "evecs": "(n, k) eigenvectors, float32 (rounded from float64 pairs whose residuals info records), "
                 "M-orthonormal, largest-magnitude entry of each column positive",
    },
    "describe": {
        "evals": "(k,) eigenvalues, as in eigen.h5 (ShapeDNA reads them from here)",
        "area": "surface area of the mesh as read, before the normalisation to unit area (input units squared)",
        "owks": "(n,) OWKS(s) = WKS at the first energy e_1 with the alpha in params; area-weighted mean 1",
        "keypoints": "(p,) vertex indices 0..n-1 of the local maxima of owks (keypoints)",
        "wks7": "(n,) WKS at e_1 with alpha = 7 (standard WKS)",
        "sihks": "(n, F) scale-invariant HKS: first F |FFT| frequencies of d/dtau log h",
        "gps_distances": "(g,) Euclidean distances between the GPS embeddings of area-sampled vertex pairs",
    },
    "optimize": {
        "gbest": "(R, T+1) global-best alpha of each run after each MPSO iteration (index 0: initialisation)",
        "best_fitness": "(R, T+1) fitness of that global best (lower is better)",
        "positions": "(R, T+1, S) alpha of every particle at every iteration",
        "fitness": "(R, T+1, S) fitness of every particle at every iteration",
        "seeds": "(R,) seed of each run",
    },
    "retrieve": {
        "ids": "(N,) mesh ids, the row and column order of every matrix",
        "labels": "(N,) class of each shape",
        "train": "(a,) indices of the training shapes (what tuned entries learnt from)",
        "test": "(b,) indices of the test shapes (what the report scores)",
        "X/*": "descriptor {} of each shape, one row per id (histograms sum to 1 per signature scale)",
        "D/*": "(N, N) dissimilarity of descriptor {} (metric in info), symmetric, zero diagonal",
        "range/*": "(c, 2) shared histogram bin range (lo, hi) of each column of {}, from the training shapes",
        **{f"learnt/{k}": v for k, v in _LEARNT.items()},
    },
    "vocabulary": {
        "*/words": "(W, f) k-means words of {} in standardised feature space",
        "*/mean": "(f,) mean of the training features (standardisation)",
        "*/scale": "(f,) standard deviation of the training features (standardisation)",
        "*/sigma": "soft-assignment width: median distance of a training feature to its nearest word",
    },
    "index": {
        "ids": "(N,) mesh ids of the collection, then those appended by owks add: the row order of every X",
        "labels": "(N,) class of each shape (empty for a shape added without a label)",
        "sha256": "(N,) sha256 of each mesh file's bytes: a query is matched by its content, never by its name",
        "added": "(N,) 1 for a shape appended by owks add (no tuning saw it), 0 for the collection's",
        "X/*": "descriptor {} of each shape, one row per id (metric and histogram block length in info)",
        "range/*": "(c, 2) shared histogram bin range (lo, hi) of each column of {}, from the training shapes",
        "vocabulary/*/words": "(W, f) k-means words of {} in standardised feature space",
        "vocabulary/*/mean": "(f,) mean of the training features (standardisation)",
        "vocabulary/*/scale": "(f,) standard deviation of the training features (standardisation)",
        "vocabulary/*/sigma": "soft-assignment width: median distance of a training feature to its nearest word",
        "fusion/weights": "(m,) owks-fused weight of each component (info: fusion.components, in order)",
        "fusion/scales": "(m,) median training distance of each component: its distances are divided by it",
        **{f"learnt/{k}": v for k, v in _LEARNT.items()},
    },
    "fusion": {
        "gbest": "(R, T+1, k) global-best weights of the kept components (info: kept) of each MPSO run after each "
                 "iteration, on the whole training split (R = 0 when one component alone was kept)",
        "gbest_fitness": "(R, T+1) their fitness, 1 - training score (lower is better)",
        "weights": "(m,) weights kept for owks-fused, one per component (info: components, in order; the learnt "
                   "metric last when it is one)",
        "scales": "(m,) median training distance of each component: D_j is divided by it",
        "seeds": "(R,) seed of each run",
    },
}


def description(stage: str, name: str) -> str | None:
    """The ``description`` of dataset ``name`` of a ``stage`` artefact (see :data:`DESCRIPTIONS`)."""
    table = DESCRIPTIONS.get(stage, {})
    if name in table:
        return table[name]
    parts = name.split("/")
    for pattern, text in table.items():
        want = pattern.split("/")
        if "*" in want and len(want) == len(parts) and all(w in ("*", p) for w, p in zip(want, parts)):
            return text.replace("{}", parts[want.index("*")])
    return None

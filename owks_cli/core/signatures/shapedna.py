"""ShapeDNA (Reuter, Wolter and Peinecke 2006): the first eigenvalues of the unit-area shape as its descriptor.

The eigenvalues already computed for every other signature cost nothing more; isometric shapes have equal
spectra, so the spectrum is pose-invariant by construction (docs/method.md §13).
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.signatures.wks import nonzero_spectrum
from owks_cli.errors import ParameterError, check_int

#: ``raw``: lambda_1..lambda_N; ``log``: their logarithms; ``scaled``: lambda_i / i, which Weyl's law
#: (lambda_i ~ 4 pi i / area) makes of one order of magnitude, so no few large eigenvalues dominate a distance.
FORMS = ("raw", "log", "scaled")


def shape_dna(evals: np.ndarray, n: int, form: str = "scaled") -> np.ndarray:
    """The first ``n`` nonzero eigenvalues of a unit-area shape, in the comparison form ``form``; all > 0.

    Parameters
    ----------
    evals : (k,) float array, ascending, lambda_0 ~ 0 included (as ``eigen.h5`` stores them)
    n : int >= 1, eigenvalues kept; at most the number of nonzero ones
    form : {"raw", "log", "scaled"}, see :data:`FORMS`

    Returns
    -------
    (n,) float array
    """
    if form not in FORMS:
        raise ParameterError(f"form: expected one of {FORMS}, got {form!r}")
    E = np.asarray(evals, dtype=float)[nonzero_spectrum(evals)]
    check_int("n", n, 1, E.size)
    E = E[:n]
    if form == "log":
        return np.log(E)
    if form == "scaled":
        return E / np.arange(1, n + 1)
    return E

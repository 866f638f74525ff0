"""Compiled joins of float32 byte planes (``eigen.h5``'s eigenvectors, :data:`owks_cli.io.artefacts.PLANES`).

numpy's strided copies of the three planes into one buffer took 2.8 ms a SHREC'11 mesh's (9.4k, 300) values; one
pass forming each little-endian word ``low | mid << 16 | top << 24`` takes 0.4 ms. The arrays are flat and C-ordered
(the caller's views); numba compiles it on first use (:func:`owks_cli.core.compiled.compiled`), imported only where
an artefact's planes are read.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled


@compiled
def join_planes(low, mid, top, out):  # pragma: no cover (compiled; tested through read_artefact)
    """``out[i] = low[i] | mid[i] << 16 | top[i] << 24``: (m,) uint16, uint8, uint8 in, (m,) uint32 out."""
    for i in range(low.size):
        out[i] = np.uint32(low[i]) | (np.uint32(mid[i]) << 16) | (np.uint32(top[i]) << 24)

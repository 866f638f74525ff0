"""The project's exception hierarchy.

Every expected failure raises an :class:`OwksError`; the command line prints its
message on one line and exits non-zero. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations


class OwksError(Exception):
    """Base class of every error owks reports to the user."""


class ParameterError(OwksError, ValueError):
    """An argument has the wrong shape, type or value."""


class MeshError(OwksError):
    """A mesh file is unreadable or has a defect that cannot be repaired."""

    def __init__(self, path, defect: str):
        self.path = str(path)
        self.defect = defect
        super().__init__(f"{self.path}: {defect}")


class NumericalError(OwksError):
    """A computation finished but failed its own accuracy check."""


class ArtefactError(OwksError):
    """An artefact is missing, corrupt, or from an incompatible schema."""


class ConfigError(OwksError):
    """A configuration file or override is invalid."""


def check_array(name: str, a, *, ndim: int | None = None, shape=None, finite: bool = True):
    """Raise ParameterError unless ``a`` is an array of the expected form.

    ``shape`` may contain ``None`` for free axes. Returns ``numpy.asarray(a)``.
    """
    import numpy as np

    arr = np.asarray(a)
    if ndim is not None and arr.ndim != ndim:
        raise ParameterError(f"{name}: expected a {ndim}-D array, got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
            want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
            raise ParameterError(f"{name}: expected shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite values, got NaN or inf")
    return arr


def check_int(name: str, value, minimum: int | None = 1, maximum: int | None = None) -> int:
    """Return ``value`` as an int when it is an integer (not a bool) in ``[minimum, maximum]``, else raise
    ParameterError naming ``name``, the range and the value. ``None`` leaves that side open."""
    from numbers import Integral

    ok = isinstance(value, Integral) and not isinstance(value, bool)
    ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if not ok:
        want = (f"in [{minimum}, {maximum}]" if minimum is not None and maximum is not None else
                f">= {minimum}" if minimum is not None else f"<= {maximum}")
        raise ParameterError(f"{name}: expected an integer {want}, got {value!r}")
    return int(value)

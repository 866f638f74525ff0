"""Fuzzed mesh readers: random and mutated files never hang or crash with anything but owks' own errors."""

import os
import tempfile

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from owks_cli.core.mesh.validate import clean_mesh
from owks_cli.errors import OwksError
from owks_cli.io.mesh_io import read_mesh

from conftest import icosphere

V0, F0 = icosphere(1)
VALID_OFF = ("OFF\n%d %d 0\n" % (len(V0), len(F0)) + "".join("%g %g %g\n" % tuple(v) for v in V0)
             + "".join("3 %d %d %d\n" % tuple(f) for f in F0)).encode()
VALID_OBJ = ("".join("v %g %g %g\n" % tuple(v) for v in V0)
             + "".join("f %d %d %d\n" % tuple(f + 1) for f in F0)).encode()
from owks_cli.io.mesh_io import write_ply  # noqa: E402

with tempfile.TemporaryDirectory() as _d:
    write_ply(os.path.join(_d, "v.ply"), V0, F0)
    with open(os.path.join(_d, "v.ply"), "rb") as _fh:
        VALID_PLY = _fh.read()
TOKENS = [b" ", b"\n", b"-", b"1", b"0", b"nan", b"inf", b"1e308", b"3", b"4", b"#", b"OFF", b"-1", b"99999", b"0.5"]

FUZZ = settings(max_examples=int(os.environ.get("OWKS_FUZZ_EXAMPLES", 150)), deadline=2000,
                suppress_health_check=[HealthCheck.too_slow])


def read_and_clean(data: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "fuzz" + suffix)
        with open(path, "wb") as fh:
            fh.write(data)
        try:
            V, polys = read_mesh(path, max_vertices=10_000)
            mesh = clean_mesh(path, V, polys)
        except OwksError as exc:
            assert "\n" not in str(exc) and path in str(exc)
            return
        assert np.isfinite(mesh.V).all() and mesh.F.min() >= 0 and mesh.F.max() < len(mesh.V)


@FUZZ
@given(st.binary(max_size=400), st.sampled_from([".off", ".obj", ".ply", ".stl"]))
def test_random_bytes(data, suffix):
    read_and_clean(data, suffix)


@FUZZ
@given(st.lists(st.tuples(st.integers(0, len(VALID_OFF) - 1), st.sampled_from(TOKENS), st.integers(0, 4)),
                min_size=1, max_size=6))
def test_mutated_off(edits):
    data = bytearray(VALID_OFF)
    for pos, token, cut in edits:
        pos = min(pos, len(data))
        data[pos:pos + cut] = token
    read_and_clean(bytes(data), ".off")


def mutations(valid: bytes):
    return st.lists(st.tuples(st.integers(0, len(valid) - 1), st.sampled_from(TOKENS), st.integers(0, 4)),
                    min_size=1, max_size=6).map(lambda edits: _apply(valid, edits))


def _apply(valid: bytes, edits) -> bytes:
    data = bytearray(valid)
    for pos, token, cut in edits:
        pos = min(pos, len(data))
        data[pos:pos + cut] = token
    return bytes(data)


@FUZZ
@given(mutations(VALID_OBJ))
def test_mutated_obj(data):
    read_and_clean(data, ".obj")


@FUZZ
@given(mutations(VALID_PLY))
def test_mutated_ply(data):
    read_and_clean(data, ".ply")

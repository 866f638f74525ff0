"""Compiled splits and joins of float32 byte planes (``eigen.h5``'s eigenvectors,
:data:`owks_cli.io.artefacts.PLANES`).

A little-endian float32 word is ``low | mid << 16 | top << 24``: ``low`` (bytes 0-1) and ``mid`` (byte 2) are mantissa
bits, stored raw (they do not compress), and ``top`` (sign and 7 exponent bits) takes few values: on SHREC'11's
eigenvectors 24 to 30, the 15 commonest 99.76-99.99 % of them (entropy 2.5-3.2 bits). ``top`` is stored as 4-bit codes,
two a byte (value i in the low nibble of byte i // 2 when i is even, else the high one): code c < 15 is ``table[c]``,
code :data:`ESCAPE` the next byte of ``escapes``. Against the Huffman-only zlib stream it replaced: 0.50 instead of
0.36 bytes a value (a SHREC'11 mesh's eigen.h5 +0.4 MB), and each direction is one compiled pass (the split after a
count of the top bytes): on 20 SHREC'11 meshes zlib's Huffman coder took 32.6 ms for the top plane alone and its
decoding 12.2 ms; the split of all three planes takes 7.1 ms (the count 2.3), the decoding joined with the other
planes 3.9 ms (T300, one core).

The arrays are flat and C-ordered (the caller's views); numba compiles the loops on first use
(:func:`owks_cli.core.compiled.compiled`), imported only where an artefact's planes are written or read.
"""

from __future__ import annotations

import numpy as np

from owks_cli.core.compiled import compiled

#: The code of a top byte that is not in the table: the next byte of the escapes.
ESCAPE = 15


def split_words(words: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The planes of (m,) uint32 words: ``low`` (m,) uint16, ``mid`` (m,) uint8, ``codes`` (ceil(m / 2),) uint8,
    ``table`` (15,) uint8 (the commonest top bytes, most frequent first; unused entries 0) and ``escapes`` (e,)
    uint8."""
    counts = _top_counts(words)
    order = np.argsort(-counts, kind="stable")[:ESCAPE]
    used = order[counts[order] > 0]  # most frequent first, so the present bytes lead the table
    table = np.zeros(ESCAPE, np.uint8)
    table[:len(used)] = used
    code_of = np.full(256, ESCAPE, np.uint8)
    code_of[used] = np.arange(len(used), dtype=np.uint8)
    low, mid = np.empty(words.size, np.uint16), np.empty(words.size, np.uint8)
    codes, escapes = np.empty((words.size + 1) // 2, np.uint8), np.empty(words.size, np.uint8)
    e = _split(words, code_of, low, mid, codes, escapes)
    return low, mid, codes, table, escapes[:e].copy()


def join_words(low: np.ndarray, mid: np.ndarray, codes: np.ndarray, table: np.ndarray,
               escapes: np.ndarray) -> np.ndarray:
    """The (m,) uint32 words of :func:`split_words`' planes; ValueError where they do not fit together."""
    m = low.size
    if not (low.dtype == np.uint16 and mid.dtype == codes.dtype == table.dtype == escapes.dtype == np.uint8):
        raise ValueError(f"expected uint16 low and uint8 mid, codes, table and escapes, got {low.dtype}, {mid.dtype}, "
                         f"{codes.dtype}, {table.dtype} and {escapes.dtype}")
    if mid.size != m or codes.size != (m + 1) // 2 or table.size != ESCAPE:
        raise ValueError(f"expected {m} mid bytes, {(m + 1) // 2} code bytes and a table of {ESCAPE}, got {mid.size}, "
                         f"{codes.size} and {table.size}")
    words = np.empty(m, np.uint32)
    used = _join(low, mid, codes, table, escapes, words)
    if used < 0:
        raise ValueError(f"the codes call for more escaped bytes than the {escapes.size} stored")
    if used != escapes.size:
        raise ValueError(f"the codes use {used} of the {escapes.size} escaped bytes stored")
    return words


@compiled
def _top_counts(words):  # pragma: no cover (compiled; tested through split_words)
    counts = np.zeros(256, np.int64)
    for i in range(words.size):
        counts[words[i] >> 24] += 1
    return counts


@compiled
def _split(words, code_of, low, mid, codes, escapes):  # pragma: no cover (compiled; tested through split_words)
    e = 0
    for i in range(words.size):
        w = words[i]
        low[i] = w & 0xFFFF
        mid[i] = (w >> 16) & 0xFF
        top = w >> 24
        c = code_of[top]
        if c == ESCAPE:
            escapes[e] = top
            e += 1
        if i & 1:
            codes[i >> 1] |= c << 4
        else:
            codes[i >> 1] = c
    return e


@compiled
def _join(low, mid, codes, table, escapes, out):  # pragma: no cover (compiled; tested through join_words)
    """Fills out; returns the escapes used, or -1 when the codes call for more than are stored."""
    e = 0
    for i in range(low.size):
        c = (codes[i >> 1] >> ((i & 1) << 2)) & 15
        if c == ESCAPE:
            if e == escapes.size:
                return -1
            top = escapes[e]
            e += 1
        else:
            top = table[c]
        out[i] = np.uint32(low[i]) | (np.uint32(mid[i]) << 16) | (np.uint32(top) << 24)
    return e


@compiled
def join_planes(low, mid, top, out):  # pragma: no cover (compiled; tested through read_artefact)
    """``out[i] = low[i] | mid[i] << 16 | top[i] << 24``: (m,) uint16, uint8, uint8 in, (m,) uint32 out (the planes
    of the encodings before :func:`split_words`', whose top plane is a byte a value)."""
    for i in range(low.size):
        out[i] = np.uint32(low[i]) | (np.uint32(mid[i]) << 16) | (np.uint32(top[i]) << 24)

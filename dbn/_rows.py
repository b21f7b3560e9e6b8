"""Per-row extremes of (N, P) arrays with short rows, the passes' bookkeeping.

numpy reduces along a short last axis one row at a time (some 100 ns per row of 56,
whatever the row holds), while a reduction along the leading axis of a contiguous
array is one elementwise ufunc call per row of the result, vectorised over all N
columns.  So the rows are copied, a chunk of about 256 kB at a time (in cache), into
a transposed buffer (P, rows) and reduced along its first axis there: 2 to 5 times
faster for P from 8 to 56, 50 times for P = 2 (a long sequence of a 2-state chain).
Rows longer than 64 are reduced in place, where numpy's own per-row loop is faster than
the copy.  The numbers are the same as ``a.max(axis=1)``'s (a maximum or minimum is
exact).

The smallest positive entry uses the bit patterns: non-negative floats order as
their patterns do and 0.0 is the pattern 0, so the integer minimum of the patterns
minus one skips the zeros (it wraps to the largest), with no mask.
"""

from __future__ import annotations

import numpy as np

__all__ = ["row_extremes", "row_min_positive"]

#: entries of the transposed buffer, about 256 kB (it and the chunk stay in cache)
_CHUNK = 1 << 15
#: up to this many columns the columns are reduced into one row directly (no copy)
_FEW = 8
#: above this many columns the rows are reduced in place (measured: the copy costs more)
_WIDE = 64
_ONE = np.uint64(1)


def _chunks(N: int, P: int):
    rows = max(1, _CHUNK // max(P, 1))
    for start in range(0, N, rows):
        yield start, min(start + rows, N)


def row_extremes(a: np.ndarray, top: bool = True, low: bool = True):
    """(max (N,) or None, min (N,) or None) of the rows of ``a`` (N, P), P >= 1,
    exactly as ``a.max(axis=1)`` and ``a.min(axis=1)`` (NaN propagates alike)."""
    N, P = a.shape
    if P > _WIDE:
        return (a.max(axis=1) if top else None), (a.min(axis=1) if low else None)
    hi, lo = np.empty(N), np.empty(N)
    if P <= _FEW:  # one call per column over all rows
        hi[...] = a[:, 0]
        lo[...] = a[:, 0]
        for j in range(1, P):
            if top:
                np.maximum(hi, a[:, j], out=hi)
            if low:
                np.minimum(lo, a[:, j], out=lo)
        return (hi if top else None), (lo if low else None)
    buf = np.empty((P, min(N, max(1, _CHUNK // P))), dtype=a.dtype)
    for s, e in _chunks(N, P):
        b = buf[:, : e - s]
        b[...] = a[s:e].T
        if top:
            np.maximum.reduce(b, axis=0, out=hi[s:e])
        if low:
            np.minimum.reduce(b, axis=0, out=lo[s:e])
    return (hi if top else None), (lo if low else None)


def row_min_positive(a: np.ndarray, top: bool = False):
    """The smallest positive entry of each row of ``a`` (N, P) >= 0 (no NaN, no -0.0),
    0 where a row has none; with ``top`` also the rows' maxima: (low (N,), max (N,) or
    None)."""
    N, P = a.shape
    bits = a.view(np.uint64)
    low, hi = np.empty(N, np.uint64), np.empty(N)
    if P > _WIDE:  # row by row in place, a chunk at a time through one buffer
        buf = np.empty((min(N, max(1, _CHUNK // P)), P), np.uint64)
        for s, e in _chunks(N, P):
            np.minimum.reduce(np.subtract(bits[s:e], _ONE, out=buf[: e - s]), axis=1, out=low[s:e])
            if top:
                np.maximum.reduce(a[s:e], axis=1, out=hi[s:e])
        low += _ONE
        return low.view(np.float64), (hi if top else None)
    buf = np.empty((P, min(N, max(1, _CHUNK // P))), np.uint64)
    for s, e in _chunks(N, P):
        b = buf[:, : e - s]
        b[...] = bits[s:e].T
        if top:  # as patterns, before the shift: the same order for floats >= 0
            np.maximum.reduce(b, axis=0, out=hi.view(np.uint64)[s:e])
        b -= _ONE
        np.minimum.reduce(b, axis=0, out=low[s:e])
    low += _ONE
    return low.view(np.float64), (hi if top else None)

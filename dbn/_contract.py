"""Compiled tensor contractions for the hot loop of inference.

``numpy.einsum`` re-plans every call (tens of microseconds), and its C kernel does not
use BLAS; inference calls the same few contractions at every time step.  A
:class:`Contraction` is planned once for a signature (labels of each operand, which
operands carry the batch axis, the output labels): a greedy pairwise order, and for
each pair the transposes and reshapes that turn it into one batched ``matmul``.  Calls
then cost a handful of numpy operations each.

Label 0 is the batch axis (its length may change between calls: the active prefix of
a batch of sequences shrinks over time); every other label has a fixed cardinality.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from math import prod

import numpy as np

__all__ = ["Contraction"]

BATCH = 0
_NOMINAL_BATCH = 32  # only used to rank pairwise orders


class _Pair:
    """Contract operand x with operand y over the labels not needed later: one batched
    ``matmul`` after transposing x to (shared, x-only, summed) and y to (shared, summed,
    y-only) axes."""

    def __init__(self, lx, ly, needed):
        sx, sy = set(lx), set(ly)
        # labels of one operand only and not needed later are summed out first
        self.reduce_x = tuple(i for i, l in enumerate(lx) if l not in sy and l not in needed)
        self.reduce_y = tuple(i for i, l in enumerate(ly) if l not in sx and l not in needed)
        lx = tuple(l for l in lx if l in sy or l in needed)
        ly = tuple(l for l in ly if l in sx or l in needed)
        b = [l for l in lx if l in ly and l in needed]
        k = [l for l in lx if l in ly and l not in needed]
        m = [l for l in lx if l not in ly]
        n = [l for l in ly if l not in lx]
        self.perm_x = tuple(lx.index(l) for l in (*b, *m, *k))
        self.perm_y = tuple(ly.index(l) for l in (*b, *k, *n))
        self.nb, self.nm, self.nk = len(b), len(m), len(k)
        self.out_labels = (*b, *m, *n)
        if self.perm_x == tuple(range(len(lx))):
            self.perm_x = None
        if self.perm_y == tuple(range(len(ly))):
            self.perm_y = None

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.reduce_x:
            x = x.sum(axis=self.reduce_x)
        if self.reduce_y:
            y = y.sum(axis=self.reduce_y)
        xt = x if self.perm_x is None else x.transpose(self.perm_x)
        yt = y if self.perm_y is None else y.transpose(self.perm_y)
        nb, nbm = self.nb, self.nb + self.nm
        lead = xt.shape[:nbm]
        tail = yt.shape[nb + self.nk :]
        shape_x = (prod(xt.shape[:nb]), prod(xt.shape[nb:nbm]), prod(xt.shape[nbm:]))
        shape_y = (shape_x[0], shape_x[2], prod(tail))
        if self.nk:
            res = np.matmul(xt.reshape(shape_x), yt.reshape(shape_y))
        else:  # nothing summed: a broadcast product beats a matmul of 1 x 1 matrices
            res = xt.reshape(shape_x) * yt.reshape(shape_y)
        return res.reshape(lead + tail)


class Contraction:
    """sum over all labels not in ``out`` of the product of the operands.

    Parameters
    ----------
    operands : sequence of tuple of int
        Labels of each operand's axes (0 = the batch axis).
    out : tuple of int
        Labels of the result's axes.
    cards : mapping int -> int
        Cardinality of every non-batch label.
    """

    def __init__(
        self, operands: Sequence[tuple[int, ...]], out: tuple[int, ...], cards: Mapping[int, int]
    ):
        self.n_operands = len(operands)
        self.operands = [tuple(o) for o in operands]
        self.out = tuple(out)
        labels = [tuple(o) for o in operands]
        live = list(range(len(labels)))
        self.steps: list[tuple[int, int, _Pair]] = []
        slots = list(labels)

        def est(ls):
            return float(np.prod([_NOMINAL_BATCH if l == BATCH else cards[l] for l in ls]))

        while len(live) > 1:
            best = None
            for a_i, a in enumerate(live):
                for b in live[a_i + 1 :]:
                    needed = set(self.out)
                    for c in live:
                        if c not in (a, b):
                            needed |= set(slots[c])
                    pair = _Pair(slots[a], slots[b], needed)
                    cost = est(pair.out_labels) + est(slots[a]) * 1e-3
                    if best is None or cost < best[0]:
                        best = (cost, a, b, pair)
            _, a, b, pair = best
            self.steps.append((a, b, pair))
            slots[a] = pair.out_labels
            live.remove(b)
        self.final_labels = slots[live[0]] if live else ()
        self.result_slot = live[0] if live else None
        fl = self.final_labels
        self.final_reduce = tuple(i for i, l in enumerate(fl) if l not in self.out)
        kept = [l for l in fl if l in self.out]
        self.final_perm = tuple(kept.index(l) for l in self.out if l in kept)
        self.missing = tuple(l for l in self.out if l not in kept)
        self.cards = dict(cards)

    def __call__(self, *arrays: np.ndarray) -> np.ndarray:
        slots = list(arrays)
        for a, b, pair in self.steps:
            slots[a] = pair(slots[a], slots[b])
        res = slots[self.result_slot]
        if self.final_reduce:
            res = res.sum(axis=self.final_reduce)
        if self.final_perm != tuple(range(len(self.final_perm))):
            res = res.transpose(self.final_perm)
        return res

"""The 1.5-slice network flattened into one matrix: the interface algorithm as a chain.

When the slice's discrete configurations are few, the junction tree of the 1.5-slice
network collapses into one product per step: with J the joint configuration of every
discrete node of slice t (the interface I_t first, the others after), K(i, J) the
product of the slice's CPD tables given I_{t-1} = i, and e_t(J) the product of the
frame's evidence indicators and likelihood factors,

    alpha_t(J) = sum_i alpha_{t-1}(i) K(i, J) e_t(J),   alpha_t(I) = sum_H alpha_t(I, H),
    beta_{t-1}(i) = sum_J K(i, J) e_t(J) beta_t(I(J)),
    xi_t(i, J) = alpha_{t-1}(i) K(i, J) e_t(J) beta_t(I(J)) / z_t.

One matrix product per step and direction (batched over sequences), and the expected
transition counts sum_t xi_t as one product per step (the Baum-Welch form), from which
every family's counts are marginals.  The results equal the junction tree's (tested).

The log-domain versions (for sequences the scaled pass cannot certify, and the online
filter) use :func:`log_matmul`, which splits the log message into bands of 300 nats and
multiplies each band in the probability domain: exact unless an entry of K is below
~1e-170 (a product of such a tiny transition probability with a band's smallest entry
could flush; CPD tables that small do not arise from EM with the default priors).

References
----------
.. [1] K. P. Murphy (2002). Dynamic Bayesian Networks: Representation, Inference and
   Learning. PhD thesis, UC Berkeley, sec. 3.2 (the "flattened" forwards operator) and
   3.4.
.. [2] L. R. Rabiner (1989). A tutorial on hidden Markov models. Proc. IEEE 77(2),
   eqs. (37)-(40) (the expected transition counts).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Chain", "ChainMatrices", "log_matmul"]

#: the chain is used when K (|I| x |J|) has at most this many entries
MAX_CHAIN_ENTRIES = 1 << 21
#: width of the bands of :func:`log_matmul`, in nats
_BAND = 300.0


def log_matmul(L: np.ndarray, K: np.ndarray) -> np.ndarray:
    """log(exp(L) @ K) without flushing: L (n, I) log values (-inf allowed), K (I, J) >= 0.

    The entries of each row of L are grouped into bands of 300 nats below the row's
    maximum; each band is exponentiated within its own scale and multiplied by K, and the
    bands' products are added in the log domain.  One matrix product per band present.
    """
    peak = L.max(axis=1, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    depth = peak - L  # >= 0, inf where L is -inf
    finite = np.isfinite(depth)
    if not (depth[finite] >= _BAND).any():  # one band: one product
        with np.errstate(divide="ignore"):
            return np.log(np.exp(-depth) @ K) + peak
    band = np.where(finite, np.floor(depth / _BAND), -1.0)
    out = np.full((L.shape[0], K.shape[1]), -np.inf)
    with np.errstate(divide="ignore"):
        for k in np.unique(band[finite]):
            part = np.exp(np.where(band == k, k * _BAND - depth, -np.inf)) @ K
            out = np.logaddexp(out, np.log(part) - k * _BAND)
    return out + peak


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    peak = a.max(axis=1)
    safe = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.exp(a - safe[:, None]).sum(axis=1)) + safe


class ChainMatrices(NamedTuple):
    """The chain's parameters for one set of CPDs (see :meth:`Chain.matrices`).

    Attributes
    ----------
    K0 : ndarray (|J|,)
        The product of the slice-0 CPD tables.
    K : ndarray (|I|, |J|)
        The product of the slice-t CPD tables given I_{t-1}.
    log_min_K0, log_min_K : float
        log of their smallest positive entries (for the scaled pass's bound).
    """

    K0: np.ndarray
    K: np.ndarray
    log_min_K0: float
    log_min_K: float


class Chain:
    """The flattened 1.5-slice network of an :class:`~dbn.interface.InterfaceEngine`.

    Attributes
    ----------
    slice_vars : tuple of str
        The discrete nodes of a slice in the order of J (the interface first).
    J_shape : tuple of int
    n_I, n_H : int
        |I| and |J| / |I|.
    """

    def __init__(self, engine):
        dbn = engine.dbn
        self.engine = engine
        self.interface = engine.interface
        others = [v for v in engine.hidden if v not in self.interface]
        self.slice_vars = (*self.interface, *others)
        self.cards = {v: dbn.variables[v].card for v in self.slice_vars}
        self.J_shape = tuple(self.cards[v] for v in self.slice_vars)
        self.n_I = int(np.prod([self.cards[v] for v in self.interface], dtype=np.int64))
        self.n_J = int(np.prod(self.J_shape, dtype=np.int64))
        self.n_H = self.n_J // self.n_I

    @staticmethod
    def eligible(engine) -> bool:
        """Whether the chain applies: K small enough, and every likelihood factor over
        slice-t nodes only (no continuous node with a previous-slice parent)."""
        dbn = engine.dbn
        if not engine.interface:
            return False
        if Chain.size(engine) > MAX_CHAIN_ENTRIES:
            return False
        return all(not dbn.previous[n] for n in engine.continuous)

    @staticmethod
    def size(engine) -> int:
        """|I| x |J|: the entries of K, the work of one step per sequence."""
        dbn = engine.dbn
        n_J = int(np.prod([dbn.variables[v].card for v in engine.hidden], dtype=np.int64))
        n_I = int(np.prod([dbn.variables[v].card for v in engine.interface], dtype=np.int64))
        return n_I * n_J

    @staticmethod
    def preferred(engine) -> bool:
        """The cost model of ``inference_path = "auto"``: the chain when it is eligible
        and its step (|I| x |J| multiply-adds per sequence) costs no more than twice the
        junction tree's (the sum of its cliques' sizes), or is tiny (per-step overhead
        then dominates, and the chain has the fewest numpy calls).  A factored model
        (an HHMM: cliques of 11,400 entries against 144,400 for K) keeps the trees."""
        if not Chain.eligible(engine):
            return False
        tree = engine.slice1.tree
        cliques = sum(tree.size(i) for i in range(len(tree.cliques)))
        return Chain.size(engine) <= max(2 * cliques, 4096)

    # -------------------------------------------------------------- the model
    def _labels(self):
        labels = {v: i for i, v in enumerate(self.slice_vars)}
        prev = {v: len(labels) + i for i, v in enumerate(self.interface)}
        return labels, prev

    def matrices(self, tables0, tables1) -> ChainMatrices:
        """K0 and K from the engine's factor lists of CPD tables."""
        dbn = self.engine.dbn
        labels, prev = self._labels()
        out = []
        for part, tables, sl in (
            (0, tables0, self.engine.slice0),
            (1, tables1, self.engine.slice1),
        ):
            ops = []
            for node in self.slice_vars:
                table = tables[sl.layout.table_of[node]]
                pa = dbn.family_parents(node, part)
                n_prev = len(dbn.previous[node]) if part == 1 else 0
                sub = [prev[p] if i < n_prev else labels[p] for i, p in enumerate(pa)]
                ops += [table, [*sub, labels[node]]]
            target = [prev[v] for v in self.interface] if part == 1 else []
            target += [labels[v] for v in self.slice_vars]
            K = np.einsum(*ops, target)
            out.append(K.reshape(-1) if part == 0 else K.reshape(self.n_I, self.n_J))
        with np.errstate(divide="ignore"):
            low = [float(np.log(np.where(k > 0, k, np.inf).min())) for k in out]
        return ChainMatrices(out[0], out[1], *low)

    def frame_factors(self, inputs, batch, log: bool) -> np.ndarray:
        """e_t(J) for every frame: (T, B, |J|) (log e_t with ``log``)."""
        T, B = batch.T, batch.B
        e = np.zeros((T, B, *self.J_shape)) if log else np.ones((T, B, *self.J_shape))
        axis = {v: 2 + i for i, v in enumerate(self.slice_vars)}
        for node, ind in inputs.evidence.items():
            shape = [T, B] + [1] * len(self.slice_vars)
            shape[axis[node]] = ind.shape[-1]
            if log:
                with np.errstate(divide="ignore"):
                    e = e + np.log(ind).reshape(shape)
            else:
                e = e * ind.reshape(shape)
        lik = inputs.lik
        dbn = self.engine.dbn
        for node in lik.log:
            arr = lik.log[node] if log else lik.scaled[node]
            e = _combine(e, arr, dbn.family_parents(node, 1), axis, log, T, B)
        for node in lik.log0:  # slice-0 factors of their own
            arr = (lik.log0 if log else lik.scaled0)[node]
            first = e[:1]
            e[:1] = _combine(first, arr[None], dbn.family_parents(node, 0), axis, log, 1, B)
        return e.reshape(T, B, self.n_J)

    # -------------------------------------------------------------- passes
    def interface_of(self, a: np.ndarray) -> np.ndarray:
        """(n, |J|) over J -> (n, |I|) summed over the non-interface nodes."""
        return a.reshape(len(a), self.n_I, self.n_H).sum(axis=2)

    def marginal(self, a: np.ndarray, node: str) -> np.ndarray:
        """(n, |J|) normalised -> (n, card) marginal of ``node``."""
        full = a.reshape(len(a), *self.J_shape)
        axis = 1 + self.slice_vars.index(node)
        other = tuple(k for k in range(1, full.ndim) if k != axis)
        return full.sum(axis=other) if other else full

    def family(self, xi: np.ndarray, node: str, part: int) -> np.ndarray:
        """Counts (P, card) of ``node``'s family from xi: (|I|, |J|) for slices t >= 1
        (previous parents on the I axis) or (|J|,) for slice 0."""
        dbn = self.engine.dbn
        if part == 0:
            full = xi.reshape(self.J_shape)
            names = list(self.slice_vars)
        else:
            full = xi.reshape(*[self.cards[v] for v in self.interface], *self.J_shape)
            names = [("prev", v) for v in self.interface] + list(self.slice_vars)
        pa = dbn.family_parents(node, part)
        n_prev = len(dbn.previous[node]) if part == 1 else 0
        want = [("prev", p) if i < n_prev else p for i, p in enumerate(pa)] + [node]
        other = tuple(k for k, v in enumerate(names) if v not in want)
        m = full.sum(axis=other) if other else full
        kept = [v for v in names if v in want]
        m = m.transpose([kept.index(v) for v in want])
        return m.reshape(-1, self.cards[node])

    def scope_marginal(self, a: np.ndarray, scope) -> np.ndarray:
        """(n, |J|) -> (n, P) marginal over the nodes ``scope`` (in that order)."""
        full = a.reshape(len(a), *self.J_shape)
        other = tuple(1 + k for k, v in enumerate(self.slice_vars) if v not in scope)
        m = full.sum(axis=other) if other else full
        kept = [v for v in self.slice_vars if v in scope]
        m = m.transpose([0, *(1 + kept.index(v) for v in scope)])
        return m.reshape(len(a), -1)

    def log_step(self, K0, K, log_e_t: np.ndarray, log_alpha_prev) -> tuple:
        """One exact forward step: (normalised log alpha over J (n, |J|), log c_t (n,))."""
        if log_alpha_prev is None:
            with np.errstate(divide="ignore"):
                a = np.log(K0)[None] + log_e_t
        else:
            a = log_matmul(log_alpha_prev, K) + log_e_t
        log_c = _logsumexp_rows(a)
        return a - np.where(np.isfinite(log_c), log_c, 0.0)[:, None], log_c

    def log_interface(self, log_a: np.ndarray) -> np.ndarray:
        """(n, |J|) log -> (n, |I|) log, summed over the non-interface nodes."""
        if self.n_H == 1:
            return log_a
        r = log_a.reshape(len(log_a) * self.n_I, self.n_H)
        return _logsumexp_rows(r).reshape(len(log_a), self.n_I)


def _combine(e, arr, scope, axis, log, T, B):
    """e (T, B, *J) times (plus, in logs) a factor (T, B, *scope cards)."""
    order = sorted(range(len(scope)), key=lambda i: axis[scope[i]])
    arr = arr.transpose((0, 1) + tuple(2 + i for i in order))
    shape = [T, B] + [1] * (e.ndim - 2)
    for i in order:
        shape[axis[scope[i]]] = arr.shape[2 + order.index(i)]
    arr = arr.reshape(shape)
    return e + arr if log else e * arr

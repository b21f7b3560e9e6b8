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

Two reductions make the chain small where the structure allows it (:class:`Chain`):

* only the configurations reachable through the CPDs' supports are states (fixed
  zeros pruned, free zeros kept since EM may make them positive): with an HHMM's
  grammar a task's sub-model reaches only its children, and copy rows cost nothing;
* interface nodes with no previous-slice parents, no evidence and no likelihood factor
  (an HHMM's finish flags) are summed into the next step's transition,
  K(i, j) = sum_x D(i, x) Kx(i, x, j), as a hand-written flat chain over the Q's does;
  their marginals and counts come from the pairs (i, x, j) of the step after them
  (and from the interface at a sequence's last frame).

The scaled passes apply the step's product through :class:`dbn._factored.StepOperator`:
where the numbers of K = sum_x D(i, x) Kx(i, x, .) break into blocks (a copied node) or
a low-rank term (a node redrawn from few parents), and its cost model finds that
cheaper for the batch, the product is taken in that form (an HHMM's step then costs
K J^2 + 2 K J per sequence instead of (K J)^2, Murphy and Paskin 2001).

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

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

__all__ = ["Chain", "ChainMatrices", "ChainStepper", "deferrable", "log_matmul", "support"]

#: the chain is used when K over the reachable states has at most this many entries
MAX_CHAIN_ENTRIES = 1 << 21
#: and when the full product of the CPDs (|I| x |J|, formed once per call) is no larger
MAX_FULL_ENTRIES = 1 << 23
#: :meth:`_Groups.sum` as a product with a 0/1 matrix up to this many entries of it
_INDICATOR_ENTRIES = 1 << 22
#: the online step uses :class:`_LogProduct` up to this many positive entries of K
_SPARSE_LOG_ENTRIES = 1 << 16
#: the largest k-step prediction matrix (n_I x n_J entries) a stepper forms
_PREDICT_ENTRIES = 1 << 20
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


class _LogProduct:
    """L -> log(exp(L) @ K) for one row L (1, I) and a fixed K (I, J) >= 0: the
    log-sum-exp over i of L_i + log K_ij, each column taken at its own maximum, so
    exact however far apart the entries of L are (an online stream's log alpha spans
    thousands of nats).  Over K's positive entries only (an HHMM's chain has a few
    per row), sorted by column: a handful of numpy calls on arrays of nnz(K)."""

    def __init__(self, K: np.ndarray):
        rows, cols = np.nonzero(K.T)  # column-major: entries grouped by column of K
        self.rows, self.J = cols, K.shape[1]
        with np.errstate(divide="ignore"):
            self.log_k = np.log(K.T[rows, cols])
        self.cols = np.unique(rows)
        self.starts = np.searchsorted(rows, self.cols)
        self.sizes = np.diff(np.r_[self.starts, len(rows)])

    def __call__(self, L: np.ndarray) -> np.ndarray:
        out = np.full(self.J, -np.inf)
        if not self.rows.size:
            return out[None]
        x = L[0][self.rows] + self.log_k
        peak = np.maximum.reduceat(x, self.starts)
        peak[~np.isfinite(peak)] = 0.0  # a column whose every term is zero
        x -= np.repeat(peak, self.sizes)
        total = np.add.reduceat(np.exp(x), self.starts)
        log_total = np.log(total, out=np.full_like(total, -np.inf), where=total > 0)
        out[self.cols] = log_total + peak
        return out[None]


class _CheckedProduct:
    """L -> log(exp(L) @ K) for one row L (1, I), for a dense K (I, J) >= 0: one
    product in the probability domain at the row's maximum m, exact in every column
    whose result is at least e^-600: the terms that product can lose (entries of
    exp(L - m) or products below what a float holds, e^-708 each, K <= 1) are then
    below 2 I e^-108 of it.  Only when some column falls below that (every term of
    it deep under the row's best) is the step redone by :func:`log_matmul`."""

    _DEEP = -600.0

    def __init__(self, K: np.ndarray):
        self.K = K
        #: columns with a positive entry (the others are -inf whatever L is)
        self.live = K.any(axis=0)
        self.all_live = bool(self.live.all())

    def __call__(self, L: np.ndarray) -> np.ndarray:
        m = L.max()
        if not np.isfinite(m):
            return np.full((1, self.K.shape[1]), -np.inf)
        y = np.exp(L - m) @ self.K
        if (y if self.all_live else y[:, self.live]).min() >= np.exp(self._DEEP):
            with np.errstate(divide="ignore"):
                return np.log(y) + m
        return log_matmul(L, self.K)


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    peak = a.max(axis=1)
    safe = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.exp(a - safe[:, None]).sum(axis=1)) + safe


class ChainMatrices(NamedTuple):
    """The chain's parameters for one set of CPDs (see :meth:`Chain.matrices`), over
    its reachable states (S configurations of the kept interface, R of the slice).

    Attributes
    ----------
    K0 : ndarray (R,)
        The product of the slice-0 CPD tables.
    K : ndarray (S, R)
        The product of the slice-t CPD tables given I_{t-1}, the deferred nodes of
        slice t-1 summed in (K = sum_x D(i, x) Kx(i, x, j)).
    log_min_K0, log_min_K : float
        log of their smallest positive entries (of the summands D Kx for K: every
        product a pass forms is at least that; for the scaled pass's bound).
    chain : Chain
        The reachable states these matrices are over.
    D : ndarray (S, X)
        P(deferred nodes | kept interface) (a column of ones when nothing is deferred).
    DK : ndarray (S, X, R) or None
        D(i, x) Kx(i, x, j), when nodes are deferred.
    """

    K0: np.ndarray
    K: np.ndarray
    log_min_K0: float
    log_min_K: float
    chain: Chain
    D: np.ndarray
    DK: np.ndarray | None


class _Groups:
    """Sums of the columns of (n, m) arrays by a code (m,) in range(size): the index
    work of marginals, done with one gather and one ``reduceat`` (no matrix product)."""

    def __init__(self, code: np.ndarray, size: int):
        self.size = size
        self.code = code
        perm = np.argsort(code, kind="stable")
        sorted_code = code[perm]
        self.starts = np.flatnonzero(np.r_[True, sorted_code[1:] != sorted_code[:-1]])
        self.uniq = sorted_code[self.starts]
        self.perm = None if np.array_equal(perm, np.arange(len(code))) else perm
        self.identity = self.perm is None and len(code) == size and len(self.uniq) == size
        self._indicator = None
        #: (outer, inner) when the code is one axis of a full grid of states,
        #: code.reshape(outer, size, inner)[o, c, i] == c: sums and gathers are then
        #: reshapes (every state of a product reachable, the code one node's axis)
        self.grid = None
        inner = int(np.argmax(code != code[0])) if (code != code[0]).any() else len(code)
        if code[0] == 0 and len(code) % (size * inner) == 0:
            outer = len(code) // (size * inner)
            want = np.broadcast_to(np.arange(size)[None, :, None], (outer, size, inner))
            if np.array_equal(code.reshape(outer, size, inner), want):
                self.grid = (outer, inner)

    def gather(self, f: np.ndarray) -> np.ndarray:
        """(..., size) -> (..., m): each state's entry, f[..., code] (maybe a view)."""
        if self.identity:
            return f
        if self.grid is None:  # take: the same gather as f[..., code], about 20 % faster
            return np.take(f, self.code, axis=-1)
        outer, inner = self.grid
        lead = f.shape[:-1]
        wide = np.broadcast_to(f[..., None, :, None], (*lead, outer, self.size, inner))
        return wide.reshape(*lead, -1)

    def sum(self, a: np.ndarray) -> np.ndarray:
        if self.identity:
            return a
        if self.grid is not None:  # a reshape and a sum along the grid's other axes
            outer, inner = self.grid
            n = a.shape[0]
            if outer == 1:
                return (a.reshape(n * self.size, inner) @ np.ones(inner)).reshape(n, self.size)
            return np.einsum("nosi->ns", a.reshape(n, outer, self.size, inner))
        if len(self.code) * self.size <= _INDICATOR_ENTRIES:
            # one product with the 0/1 matrix of the code: BLAS, several times faster
            # than a gather and a reduceat along the rows
            if self._indicator is None:
                G = np.zeros((len(self.code), self.size))
                G[np.arange(len(self.code)), self.code] = 1.0
                self._indicator = G
            return a @ self._indicator
        src = a if self.perm is None else a[:, self.perm]
        part = np.add.reduceat(src, self.starts, axis=1)
        if len(self.uniq) == self.size:
            return part
        out = np.zeros((len(a), self.size))
        out[:, self.uniq] = part
        return out

    def logsum(self, a: np.ndarray) -> np.ndarray:
        """log of the sums of exp(a) (no state is reached twice when identity)."""
        if self.identity:
            return a
        src = a if self.perm is None else a[:, self.perm]
        part = np.logaddexp.reduceat(src, self.starts, axis=1)
        if len(self.uniq) == self.size:
            return part
        out = np.full((len(a), self.size), -np.inf)
        out[:, self.uniq] = part
        return out


def support(cpd) -> np.ndarray:
    """Where a discrete CPD's table may be positive now or after any EM update: its
    positive entries, and every entry EM may change (a zero that is neither fixed nor
    frozen can become positive, e.g. through a prior).  Unknown CPD types: everywhere."""
    from .cpds.tabular import TabularCPD

    table = cpd.table
    if getattr(cpd, "frozen", False):
        return table > 0
    if isinstance(cpd, TabularCPD):
        return (table > 0) | ~cpd.fixed if cpd.fixed is not None else np.ones(table.shape, bool)
    return np.ones(table.shape, bool)


def deferrable(engine) -> tuple[str, ...]:
    """Interface nodes that can be summed into the next step's transition instead of
    being carried in the chain's state (an HHMM's finish flags: P(F_t | Q_t) multiplies
    into the step t -> t+1, as a flat chain over the Q's does).

    A node x qualifies when it has no previous-slice parents and one CPD for every
    slice, its parents are interface nodes, no likelihood factor involves it, and its
    same-slice children qualify too; evidence on x (checked per batch) disables it."""
    dbn = engine.dbn
    interface = set(engine.interface)
    in_lik = set()
    for c in engine.continuous:
        for part in (0, 1):
            in_lik.update(dbn.family_parents(c, part))
    out = {
        x
        for x in engine.interface
        if not dbn.previous[x]
        and dbn.cpd_at(x, 0) is dbn.cpd_at(x, 1)
        and set(dbn.parents[x]) <= interface
        and x not in in_lik
    }
    children = {x: [c for c in dbn.order if x in dbn.parents[c]] for x in out}
    changed = True
    while changed:
        changed = False
        for x in sorted(out):
            if any(c not in out for c in children[x]):
                out.discard(x)
                changed = True
    if len(out) == len(interface):  # keep something to carry
        return ()
    return tuple(v for v in engine.interface if v in out)


class Chain:
    """The flattened 1.5-slice network of an :class:`~dbn.interface.InterfaceEngine`,
    over the configurations its CPDs' supports can reach.

    The state of the chain is the joint configuration J of the slice's discrete nodes
    minus the *deferred* ones (:func:`deferrable`), restricted to the configurations
    reachable through the supports (:func:`support`) of the CPDs: a configuration is
    reachable at slice 0 if the slice-0 tables give it positive probability, and
    later if a reachable one reaches it through the transition's support (a fixed
    point).  Unreachable states have probability exactly zero under any parameters EM
    can produce, so dropping them changes no number; an HHMM's grammar (a task calls
    only its children) and its copy rows then cost nothing.

    Attributes
    ----------
    deferred : tuple of str
        Interface nodes summed into the next step (their distribution given the kept
        interface, ``D``, multiplies the transition).
    interface : tuple of str
        The kept interface nodes (I' = I minus ``deferred``).
    slice_vars : tuple of str
        The chain's nodes in the order of J (the kept interface first).
    R_J, R_I : ndarray of int
        Flat indices of the reachable configurations of ``slice_vars`` and of
        ``interface`` (sorted); n_J, n_I their numbers.
    """

    def __init__(self, engine, defer: bool, supports: tuple[list, list]):
        dbn = engine.dbn
        self.engine = engine
        self.deferred = deferrable(engine) if defer else ()
        self.interface = tuple(v for v in engine.interface if v not in self.deferred)
        others = [v for v in engine.hidden if v not in engine.interface]
        self.slice_vars = (*self.interface, *others)
        self.cards = {v: dbn.variables[v].card for v in engine.hidden}
        self.J_shape = tuple(self.cards[v] for v in self.slice_vars)
        self.I_shape = tuple(self.cards[v] for v in self.interface)
        self.X_shape = tuple(self.cards[v] for v in self.deferred)
        self.n_X = int(np.prod(self.X_shape, dtype=np.int64))
        self.full_I = int(np.prod(self.I_shape, dtype=np.int64))
        self.full_J = int(np.prod(self.J_shape, dtype=np.int64))
        self.full_H = self.full_J // self.full_I
        K0, Kx, D = self._products(*supports)
        reach = K0 > 0
        step = np.einsum("ix,ixj->ij", D, Kx) > 0
        while True:
            rows = reach.reshape(self.full_I, self.full_H).any(axis=1)
            new = reach | step[rows].any(axis=0)
            if (new == reach).all():
                break
            reach = new
        self.R_J = np.flatnonzero(reach)
        self.R_I = np.unique(self.R_J // self.full_H)
        self.n_J, self.n_I = len(self.R_J), len(self.R_I)
        self.j_to_i = np.searchsorted(self.R_I, self.R_J // self.full_H)
        self._to_interface = _Groups(self.j_to_i, self.n_I)
        codes = np.unravel_index(self.R_J, self.J_shape)
        self._codes = dict(zip(self.slice_vars, codes, strict=True))
        self._groups: dict = {}
        #: the step's operators (:meth:`InterfaceEngine.step_operator`), by form, batch
        #: size and the matrices' numbers
        self.operators: dict = {}

    @staticmethod
    def eligible(engine) -> bool:
        """Whether the chain applies: the full products small enough to form, and every
        likelihood factor over slice-t nodes only (no continuous node with a
        previous-slice parent)."""
        dbn = engine.dbn
        if not engine.interface:
            return False
        if Chain.size(engine) > MAX_FULL_ENTRIES:
            return False
        return all(not dbn.previous[n] for n in engine.continuous)

    @staticmethod
    def size(engine) -> int:
        """|I| x |J| before pruning: the entries of the full product of the CPDs."""
        dbn = engine.dbn
        n_J = int(np.prod([dbn.variables[v].card for v in engine.hidden], dtype=np.int64))
        n_I = int(np.prod([dbn.variables[v].card for v in engine.interface], dtype=np.int64))
        return n_I * n_J

    @property
    def step_cost(self) -> int:
        """Multiply-adds of one step per sequence: n_I x n_J (the deferred nodes'
        marginals need n_X times that on the way back)."""
        return self.n_I * self.n_J

    def preferred(self) -> bool:
        """The cost model of ``inference_path = "auto"``: the chain when its step
        (n_I x n_J multiply-adds per sequence, over the reachable states) costs at most
        four times the junction tree's cliques (the sum of their sizes: the trees
        touch every clique several times per step, in several numpy calls each), or is
        small (per-step overhead then dominates, and the chain has the fewest numpy
        calls)."""
        if self.step_cost > MAX_CHAIN_ENTRIES:
            return False
        tree = self.engine.slice1.tree
        cliques = sum(tree.size(i) for i in range(len(tree.cliques)))
        return self.step_cost <= max(4 * cliques, 4096)

    # -------------------------------------------------------------- the model
    def _products(self, tables0, tables1):
        """Full (unpruned) K0 (|J|,), Kx (|I'|, |X|, |J|) and D (|I'|, |X|) from factor
        lists of tables (or of supports, as booleans)."""
        dbn = self.engine.dbn
        sl0, sl1 = self.engine.slice0, self.engine.slice1
        labels = {v: i for i, v in enumerate(self.slice_vars)}
        prev_nodes = (*self.interface, *self.deferred)
        prev = {v: len(labels) + i for i, v in enumerate(prev_nodes)}

        def table(tables, sl, node):
            return np.asarray(tables[sl.layout.table_of[node]], dtype=float)

        ops = []
        for node in self.slice_vars:
            pa = dbn.family_parents(node, 0)
            ops += [table(tables0, sl0, node), [*(labels[p] for p in pa), labels[node]]]
        K0 = np.einsum(*ops, [labels[v] for v in self.slice_vars]).reshape(-1)
        ops = []
        for node in self.slice_vars:
            pa = dbn.family_parents(node, 1)
            n_prev = len(dbn.previous[node])
            sub = [prev[p] if i < n_prev else labels[p] for i, p in enumerate(pa)]
            ops += [table(tables1, sl1, node), [*sub, labels[node]]]
        target = [prev[v] for v in prev_nodes] + [labels[v] for v in self.slice_vars]
        Kx = np.einsum(*ops, target, optimize=True)
        Kx = Kx.reshape(self.full_I, self.n_X, self.full_J)
        if not self.deferred:
            return K0, Kx, np.ones((self.full_I, 1))
        ops = []
        for node in self.deferred:  # slice t-1's nodes: every label a previous one
            pa = dbn.family_parents(node, 1)
            ops += [table(tables1, sl1, node), [*(prev[p] for p in pa), prev[node]]]
        # an interface node no deferred node depends on: D is constant along it
        used = {i for sub in ops[1::2] for i in sub}
        for v in prev_nodes:
            if prev[v] not in used:
                ops += [np.ones(dbn.variables[v].card), [prev[v]]]
        D = np.einsum(*ops, [prev[v] for v in prev_nodes], optimize=True)
        return K0, Kx, D.reshape(self.full_I, self.n_X)

    def matrices(self, tables0, tables1) -> ChainMatrices:
        """K0, K (and D, D Kx) over the reachable states from the engine's factor lists
        of CPD tables."""
        K0, Kx, D = self._products(tables0, tables1)
        K0 = K0[self.R_J]
        Kx = Kx[self.R_I][:, :, self.R_J]
        D = D[self.R_I]
        if self.deferred:
            DK = D[:, :, None] * Kx
            K = DK.sum(axis=1)
        else:
            DK, K = None, Kx[:, 0]
        with np.errstate(divide="ignore"):
            low = [
                float(np.log(np.where(k > 0, k, np.inf).min()))
                for k in (K0, K if DK is None else DK)
            ]
        return ChainMatrices(K0, K, *low, self, D, DK)

    def frame_factors(self, inputs, batch, log: bool) -> np.ndarray:
        """e_t(J) for every frame over the reachable states: (T, B, n_J) (log e_t with
        ``log``), cached on ``inputs`` (the forward and backward passes share it).

        Each factor (an evidence indicator, a likelihood over its parents) is gathered
        at the reachable states' codes of its scope: one indexing per factor."""
        cache = inputs.frames
        if log in cache:
            return cache[log]
        T, B = batch.T, batch.B
        dbn = self.engine.dbn
        lik = inputs.lik
        # (scope, factor, slice 0 only, in the probability domain)
        parts = [((node,), ind, False, True) for node, ind in inputs.evidence.items()]
        for node in lik.log:
            arr = lik.log[node] if log else lik.scaled[node]
            parts.append((dbn.family_parents(node, 1), arr, False, not log))
        for node in lik.log0:  # slice-0 factors of their own
            arr = (lik.log0 if log else lik.scaled0)[node]
            parts.append((dbn.family_parents(node, 0), arr[None], True, not log))
        e = None
        for scope, arr, first, prob in parts:
            group = self._group(scope)
            f = arr.reshape(1 if first else T, B, -1)
            if not group.identity:  # the states' configurations of the scope
                f = group.gather(f)
            if log and prob:
                with np.errstate(divide="ignore"):
                    f = np.log(f)
            if e is None:
                if not first:
                    e = f  # maybe a view of the caller's array: never written in place
                    owned = f is not arr and not np.shares_memory(f, arr)
                    continue
                e = np.zeros((T, B, self.n_J)) if log else np.ones((T, B, self.n_J))
                owned = True
            if first:
                if not owned:
                    e, owned = e.copy(), True
                e[:1] = e[:1] + f if log else e[:1] * f
            else:
                e = e + f if log else e * f
                owned = True
        if e is None:
            e = np.zeros((T, B, self.n_J)) if log else np.ones((T, B, self.n_J))
        cache[log] = e
        return e

    # -------------------------------------------------------------- passes
    def _group(self, scope) -> _Groups:
        scope = tuple(scope)
        if scope not in self._groups:
            cards = [self.cards[v] for v in scope]
            code = np.ravel_multi_index([self._codes[v] for v in scope], cards)
            self._groups[scope] = _Groups(code, int(np.prod(cards, dtype=np.int64)))
        return self._groups[scope]

    def interface_of(self, a: np.ndarray) -> np.ndarray:
        """(n, n_J) over the reachable J -> (n, n_I) summed over the other nodes."""
        return self._to_interface.sum(a)

    @property
    def expand_is_identity(self) -> bool:
        return self._to_interface.identity

    def expand(self, b: np.ndarray) -> np.ndarray:
        """(n, n_I) over the interface -> (n, n_J): each J's interface entry."""
        return b if self._to_interface.identity else b[:, self.j_to_i]

    def marginal(self, a: np.ndarray, node: str) -> np.ndarray:
        """(n, n_J) normalised -> (n, card) marginal of a node of ``slice_vars``."""
        return self._group((node,)).sum(a)

    def marginals(
        self, a: np.ndarray, nodes, divisor: np.ndarray | None = None, out=None, total=False
    ) -> dict:
        """{node: (n, card)} marginals of (n, n_J) normalised beliefs for several nodes
        of ``slice_vars``: over a full grid of states one reshaped sum each, else one
        product with their stacked 0/1 matrices (one pass over a, which is large:
        every frame of a batch).  With ``divisor`` (n, 1) the beliefs are a's rows divided
        by it (a unnormalised: the marginals, narrower than a, are divided).  ``out``
        (n, sum of the cards), used when the product is taken (:meth:`stacks`), receives
        it: the marginals are then its columns, in the order of ``nodes``; with ``total``
        it has one column more, the rows' sums (the same product: one more column of
        ones)."""
        nodes = tuple(nodes)
        if not self.stacks(nodes):
            if divisor is None:
                return {v: self.marginal(a, v) for v in nodes}
            return {v: np.divide(self.marginal(a, v), divisor) for v in nodes}
        key = ("stacked", nodes, total)
        if key not in self._groups:
            cards = [self.cards[v] for v in nodes]
            at = np.cumsum([0, *cards]).tolist()
            G = np.zeros((self.n_J, at[-1] + total))
            for v, start in zip(nodes, at, strict=False):
                G[np.arange(self.n_J), start + self._codes[v]] = 1.0
            if total:
                G[:, -1] = 1.0
            self._groups[key] = (G, at)
        G, at = self._groups[key]
        m = np.matmul(a, G, out=out)
        if divisor is not None:
            m /= divisor
        return {v: m[:, at[k] : at[k + 1]] for k, v in enumerate(nodes)}

    def stacks(self, nodes) -> bool:
        """Whether :meth:`marginals` takes ``nodes``' marginals as one product."""
        return len(nodes) >= 2 and any(self._group((v,)).grid is None for v in nodes)

    def deferred_marginals(self, a_I: np.ndarray, D: np.ndarray, nodes) -> dict:
        """Marginals {node: (n, card)} of deferred ``nodes`` at a frame whose interface
        belief (n, n_I) is ``a_I`` and whose future adds nothing (the filter; a
        sequence's last frame): sum_i a(i) D(i, x)."""
        px = (a_I @ D).reshape(len(a_I), *self.X_shape)
        return self.deferred_of(px, nodes)

    def deferred_of(self, px: np.ndarray, nodes) -> dict:
        """{node: (n, card)} from (n, *X_shape) joint probabilities of the deferred."""
        out = {}
        for v in nodes:
            k = 1 + self.deferred.index(v)
            other = tuple(a for a in range(1, px.ndim) if a != k)
            out[v] = px.sum(axis=other) if other else px
        return out

    def scope_marginal(self, a: np.ndarray, scope) -> np.ndarray:
        """(n, n_J) -> (n, P) marginal over the nodes ``scope`` (in that order)."""
        return self._group(scope).sum(a)

    def _full(self, x: np.ndarray, rows, cols) -> np.ndarray:
        """Scatter a reduced array onto the full configurations."""
        out = np.zeros((self.full_I if rows else 1, self.n_X, self.full_J if cols else 1))
        r = self.R_I if rows else [0]
        c = self.R_J if cols else [0]
        out[np.ix_(r, np.arange(self.n_X), c)] = x.reshape(len(r), self.n_X, len(c))
        return out

    def counts(self, xi: np.ndarray, xi0: np.ndarray, last: np.ndarray | None, D) -> dict:
        """Expected family counts {(node, slice): (P, card)} from xi (n_I, n_X, n_J)
        (the pairs (I'_{t-1}, X_{t-1}, J_t) summed over t >= 1), xi0 (n_J,) (slice 0)
        and ``last`` (n_I,) (the interface at each sequence's last frame, where the
        deferred nodes have no step after them)."""
        dbn = self.engine.dbn
        icards = [self.cards[v] for v in self.interface]
        xcards = [self.cards[v] for v in self.deferred]
        full = self._full(xi, True, True).reshape(*icards, *xcards, *self.J_shape)
        names = [("prev", v) for v in (*self.interface, *self.deferred)] + list(self.slice_vars)
        out: dict = {}

        def add(key, c):
            out[key] = out[key] + c if key in out else c

        for node in self.slice_vars:
            for part in (0, 1):
                key = (node, dbn.stats_slice(node, part))
                pa = dbn.family_parents(node, part)
                if part == 0:
                    x0 = np.zeros(self.full_J)
                    x0[self.R_J] = xi0
                    add(key, _family(x0.reshape(self.J_shape), list(self.slice_vars), pa, node))
                else:
                    n_prev = len(dbn.previous[node])
                    want = [("prev", p) if i < n_prev else p for i, p in enumerate(pa)]
                    add(key, _family(full, names, want, node))
        if self.deferred:
            tail = self._full(last[:, None] * D, True, False).reshape(*icards, *xcards)
            tail_names = names[: len(icards) + len(xcards)]
            for node in self.deferred:
                key = (node, dbn.stats_slice(node, 1))
                want = [("prev", p) for p in dbn.family_parents(node, 1)]
                add(key, _family(full, names, want, ("prev", node)))
                add(key, _family(tail, tail_names, want, ("prev", node)))
        return {k: v.reshape(-1, self.cards[k[0]]) for k, v in out.items()}

    def log_step(self, K0, K, log_e_t: np.ndarray, log_alpha_prev) -> tuple:
        """One exact forward step: (normalised log alpha over J (n, n_J), log c_t (n,))."""
        if log_alpha_prev is None:
            with np.errstate(divide="ignore"):
                a = np.log(K0)[None] + log_e_t
        else:
            a = log_matmul(log_alpha_prev, K) + log_e_t
        log_c = _logsumexp_rows(a)
        return a - np.where(np.isfinite(log_c), log_c, 0.0)[:, None], log_c

    def log_interface(self, log_a: np.ndarray) -> np.ndarray:
        """(n, n_J) log -> (n, n_I) log, summed over the non-interface nodes."""
        return self._to_interface.logsum(log_a)


class ChainStepper:
    """The online step over the chain (see ``InterfaceEngine.stepper``): per frame,
    the frame's log factor log e_t(J) over the reachable states and one exact product
    log(exp(log alpha_{t-1}) K) in the log domain: a log-sum-exp over K's positive
    entries when they are few (:class:`_LogProduct`, an HHMM's grammar), else one
    checked product in the probability domain (:class:`_CheckedProduct`).

    The chain carries every interface node (nothing deferred), so that evidence on any
    node in any frame is one more indicator in e_t.  The likelihoods of the diagonal
    Gaussian-family nodes are one batched evaluation at the reachable states
    (:class:`dbn.cpds.gmm.StackedDiagonal`); other continuous nodes are evaluated by
    their CPDs and gathered at the states' parent configurations.  Fixed lag: beta
    over the newest frame's interface is 1 and, going back,
    beta_{s-1}(i) = sum_J K(i, J) e_s(J) beta_s(I(J)); a frame's belief is
    alpha_s(J) beta_s(I(J)), normalised (Rabiner 1989, eqs. 24-27, over the chain).

    Parameters
    ----------
    engine : InterfaceEngine
    chain : Chain
        The engine's chain without deferred nodes over the current supports.
    """

    def __init__(self, engine, chain: Chain):
        from .cpds.gmm import StackedDiagonal

        if chain.deferred:
            raise ValueError("the stepper's chain must carry every interface node")
        dbn = engine.dbn
        self.engine, self.chain = engine, chain
        self.nodes = list(engine.hidden)
        mats = chain.matrices(*engine.tables())
        self.K, self.KT = mats.K, np.ascontiguousarray(mats.K.T)
        # the exact log-sum-exp over K's positive entries when they are few (no bands,
        # a fixed number of numpy calls); else one checked product in the probability
        # domain (dense K: every column gets the row's best term)
        nnz = np.count_nonzero(mats.K)
        sparse = nnz <= _SPARSE_LOG_ENTRIES and nnz <= mats.K.size // 4
        product = _LogProduct if sparse else _CheckedProduct
        self._prod, self._prod_T = product(mats.K), product(self.KT)
        with np.errstate(divide="ignore"):
            self.log_K0 = np.log(mats.K0)
        stacked, self.others = [], []
        for node in engine.continuous:
            cpd = dbn.cpd_at(node, 1)
            code = chain._group(dbn.family_parents(node, 1)).code
            weight = float(dbn.weights.get(node, 1.0))
            if StackedDiagonal.accepts(cpd):
                stacked.append((cpd, weight, code))
            else:
                self.others.append((node, cpd, weight, code))
        self.stacked = StackedDiagonal(*zip(*stacked, strict=True)) if stacked else None
        self._at = self.stacked.offsets if stacked else {}
        # every hidden node's marginal in one product: p (n_J,) @ G (n_J, sum of cards)
        cards = [chain.cards[v] for v in self.nodes]
        G = np.zeros((chain.n_J, sum(cards)))
        at = np.cumsum([0, *cards[:-1]]).tolist()
        for v, a in zip(self.nodes, at, strict=True):
            G[np.arange(chain.n_J), a + chain._codes[v]] = 1.0
        self._marginals = G
        self._split = [(v, a, a + c) for v, a, c in zip(self.nodes, at, cards, strict=True)]
        #: the k-step matrices of predict, by k
        self._ahead: dict[int, np.ndarray] = {}

    def _log_factor(self, frame: Mapping, t: int) -> np.ndarray:
        """log e_t (n_J,) of one frame {node: value}."""
        from .errors import EvidenceError
        from .variables import encode_column, frame_vector

        dbn = self.engine.dbn
        log_e = np.zeros(self.chain.n_J)
        if not frame:  # nothing observed: a frame of pure prediction
            return log_e
        x = np.full(self.stacked.dim, np.nan) if self.stacked is not None else None
        values = {}
        for node, value in frame.items():
            var = dbn.variables.get(node)
            if var is None:
                raise EvidenceError(f"frame {t}: unknown node '{node}'")
            if var.discrete:
                code = int(encode_column(var, [value], 1, f"frame {t}: ")[0])
                if code >= 0:
                    log_e[self.chain._codes[node] != code] = -np.inf
                continue
            vec = frame_vector(var, value, t)
            at = self._at.get(node)
            if at is not None:
                x[at : at + var.dim] = vec
            else:
                values[node] = vec
        if x is not None:
            if np.isinf(x).any():  # one check for every stacked node; then name it
                values.update({n: x[a : a + dbn.variables[n].dim] for n, a in self._at.items()})
            else:
                log_e += self.stacked.log_likelihood(x)
        for node, vec in values.items():
            if np.isinf(vec).any():
                raise EvidenceError(f"frame {t}: '{node}' contains infinite values")
        for node, cpd, weight, code in self.others:
            if node in values and not np.isnan(values[node]).all():
                log_e += weight * cpd.log_likelihood(values[node][None])[0][code]
        return log_e

    def forward(self, frame: Mapping, t: int, carried):
        """Absorb ``frame`` {node: value}, the stream's frame ``t``, after the normalised
        log alpha ``carried`` (1, n_I) (None at t = 0): a
        :class:`~dbn.interface.StreamStep` whose ``joint`` is the normalised log alpha
        over the reachable slice states (1, n_J).

        Raises
        ------
        EvidenceError
            An unknown node or a bad value.
        ZeroProbabilityError
            The frame's evidence is impossible given the stream so far."""
        from .errors import ZeroProbabilityError
        from .interface import StreamStep

        first = t == 0
        log_e = self._log_factor(frame, t)
        if first:
            a = log_e + self.log_K0
        else:
            a = log_e + self._prod(carried)[0]
        peak = a.max()
        if np.isfinite(peak):
            log_c = float(np.log(np.exp(a - peak).sum())) + peak
            a -= log_c
        else:
            log_c = -np.inf
        if not np.isfinite(log_c):
            raise ZeroProbabilityError(
                f"frame {t}: the evidence has probability zero under the model (nodes "
                f"observed in that frame: {sorted(frame)})",
                node=sorted(frame)[0] if frame else None,
                frame=t,
            )
        a = a[None]
        return StreamStep(log_e[None], first, carried, self.chain.log_interface(a), log_c, a)

    def _beliefs(self, log_a: np.ndarray) -> dict[str, np.ndarray]:
        """{node: (card,)} marginals of an unnormalised log belief (1, n_J)."""
        p = np.exp(log_a[0] - log_a.max())
        m = p @ self._marginals
        m /= m[: self._split[0][2]].sum()
        return {v: m[a:b] for v, a, b in self._split}

    def filtered(self, step) -> dict[str, np.ndarray]:
        """P(X_t | y_{0:t}) {node: (card,)} of every hidden node at a frame just
        absorbed."""
        return self._beliefs(step.joint)

    def predict(self, carried, t: int, ahead: int) -> dict[str, np.ndarray]:
        """The beliefs {node: (card,)} ``ahead`` >= 1 unobserved frames after the
        normalised log alpha ``carried`` (1, n_I) of the stream's frame t - 1 (None at
        t = 0: the prior of frame ahead - 1).

        One product with the k-step matrix M_k = K (P K)^(k-1) (n_I, n_J), P the 0/1
        map of each reachable slice state to its interface state: without evidence
        the forward recursion is linear, and in the probability domain exact (every
        term non-negative, no cancellation; carried is normalised, so nothing that
        matters underflows).  M_k is formed once per k while n_I n_J is small, else
        the frames are stepped one by one."""
        if carried is None or self.chain.n_I * self.chain.n_J > _PREDICT_ENTRIES:
            return predict_by_steps(self, carried, t, ahead)
        M = self._ahead.get(ahead)
        if M is None:
            P = np.zeros((self.chain.n_J, self.chain.n_I))
            P[np.arange(self.chain.n_J), self.chain.j_to_i] = 1.0
            PK = P @ self.K
            M = self.K
            for _ in range(ahead - 1):
                M = M @ PK
            self._ahead[ahead] = M
        p = np.exp(carried[0] - carried.max()) @ M
        m = p @ self._marginals
        m /= m[: self._split[0][2]].sum()
        return {v: m[a:b] for v, a, b in self._split}

    def smoothed(self, window, first: int, count: int) -> list[dict[str, np.ndarray]]:
        """The beliefs {node: (card,)} of ``window[first:first + count]`` given every
        frame of the window (oldest first), by a backward pass from its newest frame."""
        chain = self.chain
        out = []
        log_beta = None
        for j in range(len(window) - 1, first - 1, -1):
            step = window[j]
            lb = 0.0 if log_beta is None else chain.expand(log_beta)
            if j < first + count:
                out.append(self._beliefs(step.joint + lb))
            if j > first:
                w = step.frame + lb
                b = self._prod_T(w)
                total = _logsumexp_rows(b)
                log_beta = b - np.where(np.isfinite(total), total, 0.0)[:, None]
        return out[::-1]


def _family(full: np.ndarray, names: list, want: list, node) -> np.ndarray:
    """The marginal of ``full`` (axes ``names``) over ``want`` + [node], in that order."""
    want = [*want, node]
    other = tuple(k for k, v in enumerate(names) if v not in want)
    m = full.sum(axis=other) if other else full
    kept = [v for v in names if v in want]
    return m.transpose([kept.index(v) for v in want])


def predict_by_steps(stepper, carried, t: int, ahead: int) -> dict[str, np.ndarray]:
    """A stepper's beliefs ``ahead`` >= 1 frames after the log alpha ``carried`` of
    frame t - 1 (None at t = 0), by ``ahead`` steps on frames with nothing observed
    (the forward recursion with every evidence factor 1)."""
    step = None
    for k in range(ahead):
        step = stepper.forward({}, t + k, carried)
        carried = step.log_alpha
    return stepper.filtered(step)

"""The interface algorithm: exact, batched inference in a 2TBN over time.

Murphy (2002, ch. 3): the forward interface I_t (the slice-t nodes with children in
slice t+1) d-separates the past from the future.  One junction tree is compiled for
slice 0 and one for the 1.5-slice network (I_{t-1} plus slice t); both are run at every
time step on a batch of sequences (the rows of every factor array), sorted by length so
that the active sequences at step t are a prefix of the batch.

Forward (filtering):  alpha_t(I_t) = P(I_t | y_{1:t}) is the root belief of J_t with
alpha_{t-1} entered as a factor on I_{t-1}; its normaliser c_t = P(y_t | y_{1:t-1}) and
log P(y_{1:T}) = sum_t log c_t.
Backward (smoothing): beta_t(I_t) is entered as a factor on I_t, J_t is calibrated, and
beta_{t-1} is the Shafer-Shenoy message towards the alpha factor; clique beliefs then
give every family's smoothed marginal (what EM needs).  Only the alphas are stored, so
memory is O(T x |I|): clique potentials are recomputed on the way back.
Viterbi: the same recursion in max-product, with a traceback that re-solves J_t with
I_t clamped to the already decoded value.

References
----------
.. [1] K. P. Murphy (2002). Dynamic Bayesian Networks: Representation, Inference and
   Learning. PhD thesis, UC Berkeley, sec. 3.4 (the interface algorithm).
.. [2] K. P. Murphy, M. A. Paskin (2001). Linear time inference in hierarchical HMMs.
   NIPS 14.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ZeroProbabilityError
from .junction_tree import JunctionTree
from .network import indicator, layout_families

__all__ = ["InterfaceEngine", "EncodedBatch", "prev_name", "encode_batch", "marginal_of"]


def prev_name(node: str) -> str:
    """Name of a node's copy in the previous slice inside the 1.5-slice network."""
    return f"{node}[t-1]"


@dataclass
class EncodedBatch:
    """Sequences encoded once, sorted by decreasing length.

    Attributes
    ----------
    lengths : ndarray (B,)
        Lengths in sorted order.
    order : ndarray (B,)
        ``order[k]`` is the caller's index of the k-th sorted sequence.
    codes : dict node -> ndarray (T, B) int
        Discrete observations, -1 unobserved (and beyond a sequence's end).
    values : dict node -> ndarray (T, B, dim) float
        Continuous observations, NaN missing (and beyond the end).
    """

    lengths: np.ndarray
    order: np.ndarray
    codes: dict
    values: dict

    @property
    def T(self) -> int:
        return int(self.lengths[0]) if len(self.lengths) else 0

    @property
    def B(self) -> int:
        return len(self.lengths)

    def active(self, t: int) -> int:
        """Number of sequences with a frame at time ``t`` (a prefix of the batch)."""
        return int(np.searchsorted(-self.lengths, -t, side="left"))

    def valid(self) -> np.ndarray:
        """(T, B) mask of real frames."""
        return np.arange(self.T)[:, None] < self.lengths[None, :]


class _Slice:
    """One compiled junction tree (slice 0, or the 1.5-slice network) and its layout."""

    def __init__(self, dbn, first: bool, heuristic: str):
        self.first = first
        interface = dbn.interface
        nodes, cards = [], {}
        if not first:
            for v in interface:
                cards[prev_name(v)] = dbn.variables[v].card
        for n in dbn.order:
            var = dbn.variables[n]
            if var.discrete:
                cards[n] = var.card
            if first:
                pa = tuple(dbn.parents[n])
            else:
                pa = tuple(prev_name(p) for p in dbn.previous[n]) + tuple(dbn.parents[n])
            nodes.append((n, pa, var.discrete))
        I_prev = tuple(prev_name(v) for v in interface)
        I_now = tuple(interface)
        extra = [I_now] if first else [I_prev, I_now]
        self.layout = layout_families(nodes, extra=extra)
        n_scopes = len(self.layout.scopes)
        self.beta_index = n_scopes - 1
        self.alpha_index = None if first else n_scopes - 2
        required = [I_now] if first else [I_prev, I_now]
        self.tree = JunctionTree(
            cards,
            self.layout.scopes,
            self.layout.batched,
            cliques_required=required,
            root=I_now,
            heuristic=heuristic,
        )
        self.I_prev, self.I_now = I_prev, I_now


class InterfaceEngine:
    """Compiled inference for a :class:`~dbn.dynamic.DynamicBayesianNetwork`.

    The junction trees depend only on the structure; parameters are read from the
    network's CPDs at every call (``prepare``), so one engine serves all EM iterations.
    """

    def __init__(self, dbn, heuristic: str = "min_fill"):
        self.dbn = dbn
        self.interface = tuple(dbn.interface)
        self.I_shape = tuple(dbn.variables[v].card for v in self.interface)
        self.slice0 = _Slice(dbn, True, heuristic)
        self.slice1 = _Slice(dbn, False, heuristic)
        self.hidden = [n for n in dbn.order if dbn.variables[n].discrete]
        self.continuous = [n for n in dbn.order if not dbn.variables[n].discrete]

    # -------------------------------------------------------------- parameters
    def tables(self) -> tuple[list, list]:
        """CPD tables as factor arrays for slice 0 and for slices t >= 1."""
        out = []
        for sl in (self.slice0, self.slice1):
            factors = [None] * len(sl.layout.scopes)
            for node, k in sl.layout.table_of.items():
                cpd = self.dbn.cpd_at(node, 0 if sl.first else 1)
                factors[k] = cpd.table.reshape(cpd.parent_cards + (cpd.card,))
            out.append(factors)
        return out[0], out[1]

    def likelihoods(self, batch: EncodedBatch) -> tuple[dict, np.ndarray]:
        """Scaled likelihood factors of the continuous nodes for every frame.

        Nodes with the same parents, or parents contained in another node's, are
        multiplied into one factor (kept under the first node of the largest scope; the
        others get none; see :meth:`_merge_sub_scopes`), which saves work at every step
        and keeps the underflow rescue exact.  Each node's
        log-likelihood is multiplied by its emission weight (tempering; 1 by default).

        Returns ({node: (T, B, *parent_cards)}, log scales (T, B)); the dict also holds
        ``("log", node)``, the unscaled log-likelihoods, and ``("peak", node)``, the
        scale of each factor, for :meth:`_rescue`.
        """
        T, B = batch.T, batch.B
        out: dict = {}
        log_scale = np.zeros((T, B))
        valid = batch.valid()
        groups: dict = {}
        alone: list = []
        for node in self.continuous:
            vals = batch.values.get(node)
            if vals is None:
                continue
            weight = self.dbn.weights.get(node, 1.0)
            observed = valid & ~np.all(np.isnan(vals), axis=2)
            cpd1 = self.dbn.cpd_at(node, 1)
            cpd0 = self.dbn.cpd_at(node, 0)
            if cpd0.parent_cards != cpd1.parent_cards:  # slice 0 has fewer parents
                rows = np.flatnonzero(observed[0])
                ll0 = np.zeros((B, cpd0.n_parent_configs))
                if rows.size:
                    ll0[rows] = weight * cpd0.log_likelihood(vals[0, rows])
                peak0 = ll0.max(axis=1)
                out[(node, 0)] = np.exp(ll0 - peak0[:, None]).reshape(B, *cpd0.parent_cards)
                log_scale[0] += peak0
                observed = observed.copy()
                observed[0] = False
            ll = np.zeros((T, B, cpd1.n_parent_configs))
            if cpd0 is cpd1:  # one CPD for every slice: one evaluation over all frames
                parts = ((observed, cpd1),)
            else:
                first, later = observed.copy(), observed.copy()
                first[1:], later[0] = False, False
                parts = ((first, cpd0), (later, cpd1))
            for mask, cpd in parts:
                if mask.any():
                    ll[mask] = weight * cpd.log_likelihood(vals[mask])
            scope = self.dbn.family_parents(node, 1)
            if (node, 0) in out:  # its own slice-0 factor: kept as a factor of its own
                alone.append((node, ll))
            elif scope in groups:
                groups[scope][1][...] += ll
            else:
                groups[scope] = (node, ll)
        self._merge_sub_scopes(groups)
        for node, ll in [*groups.values(), *alone]:
            peak = ll.max(axis=2)
            shape = (T, B, *self.dbn.cpd_at(node, 1).parent_cards)
            out[node] = np.exp(ll - peak[..., None]).reshape(shape)
            out[("log", node)] = ll.reshape(shape)
            out[("peak", node)] = peak
            log_scale += peak
        return out, log_scale

    def _merge_sub_scopes(self, groups: dict) -> None:
        """Add each group's log-likelihood (T, B, P) whose parent scope is contained in
        another group's scope into the largest such group, in place.

        One factor per step instead of several, and, above all, the rescue of
        :meth:`_rescue` is exact only per factor: two factors that each peak where the
        other is ~745 nats down underflow in their product however each is scaled.
        """
        cards = {v: self.dbn.variables[v].card for s in groups for v in s}
        for small in sorted(groups, key=len):
            bigger = [s for s in groups if set(small) < set(s)]
            if not bigger:
                continue
            big = max(bigger, key=len)
            _, ll = groups.pop(small)
            T, B = ll.shape[:2]
            src = ll.reshape((T, B) + tuple(cards[v] for v in small))
            # the small scope's axes in the big scope's order, size 1 on the others
            order = sorted(range(len(small)), key=lambda i: big.index(small[i]))
            src = src.transpose((0, 1) + tuple(2 + i for i in order))
            shape = (T, B) + tuple(cards[v] if v in small else 1 for v in big)
            target = groups[big][1].reshape((T, B) + tuple(cards[v] for v in big))
            target += src.reshape(shape)

    def _rescue(self, sl: _Slice, factors, inputs, t: int, n: int, rows: np.ndarray):
        """Re-scale the likelihood factors of rows whose step normaliser underflowed.

        A factor is scaled by its maximum over all parent configurations; when every
        configuration the propagated belief still allows lies ~745 nats below that
        maximum, the product underflows although the probability is positive.  For those
        rows each factor is re-scaled by its maximum over the configurations its
        predicted belief (all other factors of the step) allows, and set to zero
        outside them (they have probability zero anyway).  Updates ``inputs`` in place,
        so the backward pass sees the same factors.  Returns the new factor list.
        """
        lik, lik_scale = inputs[2], inputs[3]
        cal = sl.tree.calibrate(factors, n, full=True, log_z=False)
        factors = list(factors)
        for node, k in sl.layout.likelihood_of.items():
            if factors[k] is None or ("log", node) not in lik or (sl.first and (node, 0) in lik):
                continue
            pred = cal.belief(sl.layout.scopes[k], exclude=(k,))[rows]
            ll = lik[("log", node)][t, rows]
            support = pred > 0
            axes = tuple(range(1, ll.ndim))
            best = np.where(support, ll, -np.inf).max(axis=axes)
            best = np.where(np.isfinite(best), best, lik[("peak", node)][t, rows])
            shaped = best.reshape((-1,) + (1,) * (ll.ndim - 1))
            new = np.where(support, np.exp(np.minimum(ll - shaped, 0.0)), 0.0)
            lik[node][t, rows] = new
            lik_scale[t, rows] += best - lik[("peak", node)][t, rows]
            lik[("peak", node)][t, rows] = best
            factors[k] = lik[node][t, :n]
        return factors

    def _step(self, sl, factors, inputs, t, n, batch, full=False):
        """One forward calibration with the underflow rescue; returns (cal, log c_t)."""
        cal = sl.tree.calibrate(factors, n, full=full)
        log_c = cal.log_z + inputs[3][t, :n]
        bad = np.flatnonzero(~np.isfinite(log_c))
        if bad.size and self.continuous:
            factors = self._rescue(sl, factors, inputs, t, n, bad)
            cal = sl.tree.calibrate(factors, n, full=full)
            log_c = cal.log_z + inputs[3][t, :n]
        self._check(log_c, t, batch)
        return cal, log_c

    def inputs(self, batch: EncodedBatch) -> tuple:
        """Everything a pass needs that does not change over time steps: the CPD tables
        of both slices, the continuous likelihoods and the discrete evidence factors."""
        tables0, tables1 = self.tables()
        lik, lik_scale = self.likelihoods(batch)
        return tables0, tables1, lik, lik_scale, self.evidence(batch)

    def evidence(self, batch: EncodedBatch) -> dict:
        """Indicator factors (T, B, card) of discrete nodes observed in some frame."""
        out = {}
        for node in self.hidden:
            codes = batch.codes.get(node)
            if codes is None or not (codes >= 0).any():
                continue
            card = self.dbn.variables[node].card
            out[node] = indicator(codes.reshape(-1), card).reshape(codes.shape + (card,))
        return out

    def _factors(self, inputs, t: int, n: int, carried=None, beta=None):
        """The slice and the factor list of step ``t`` for the first ``n`` sequences.

        ``carried`` is the message from step t-1 over I_{t-1} (alpha or delta), ``beta``
        the message from the future over I_t (or a clamp); both None when absent.
        """
        tables0, tables1, lik, _, ev = inputs
        sl = self.slice0 if t == 0 else self.slice1
        factors = list(tables0 if t == 0 else tables1)
        for node, k in sl.layout.evidence_of.items():
            if node in ev:
                factors[k] = ev[node][t, :n]
        for node, k in sl.layout.likelihood_of.items():
            if sl.first and (node, 0) in lik:
                factors[k] = lik[(node, 0)][:n]
            elif node in lik:
                factors[k] = lik[node][t, :n]
        if sl.alpha_index is not None:
            factors[sl.alpha_index] = carried
        factors[sl.beta_index] = beta
        return sl, factors

    def _check(self, log_c: np.ndarray, t: int, batch: EncodedBatch) -> None:
        bad = np.flatnonzero(~np.isfinite(log_c))
        if bad.size:
            k = int(bad[0])
            seq = int(batch.order[k])
            observed = [n for n, c in batch.codes.items() if c[t, k] >= 0]
            observed += [n for n, v in batch.values.items() if not np.all(np.isnan(v[t, k]))]
            raise ZeroProbabilityError(
                f"sequence {seq}, frame {t}: the evidence has probability zero under the model "
                f"(nodes observed in that frame: {sorted(observed)})",
                node=sorted(observed)[0] if observed else None,
                frame=t,
                sequence=seq,
            )

    # -------------------------------------------------------------- forward
    def forward(self, batch: EncodedBatch, beliefs: Sequence[str] = (), _inputs=None):
        """Filtering.

        Returns
        -------
        alpha : ndarray (T, B, *I_shape)
            P(I_t | y_{1:t}) (zero beyond a sequence's end).
        log_c : ndarray (T, B)
            log P(y_t | y_{1:t-1}) (zero beyond the end).
        filtered : dict node -> ndarray (T, B, card)
            P(X_t | y_{1:t}) for the nodes in ``beliefs``.
        """
        T, B = batch.T, batch.B
        inputs = _inputs or self.inputs(batch)
        alpha = np.zeros((T, B, *self.I_shape))
        log_c = np.zeros((T, B))
        filtered = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        out_of_interface = [v for v in beliefs if v not in self.interface]
        for t in range(T):
            n = batch.active(t)
            sl, factors = self._factors(inputs, t, n, alpha[t - 1, :n] if t else None)
            cal, log_c[t, :n] = self._step(
                sl, factors, inputs, t, n, batch, full=bool(out_of_interface)
            )
            alpha[t, :n] = cal.belief(self.interface)
            for v in beliefs:
                filtered[v][t, :n] = (
                    marginal_of(alpha[t, :n], self.interface, v)
                    if v in self.interface
                    else cal.belief((v,))
                )
        return alpha, log_c, filtered

    # -------------------------------------------------------------- backward
    def smooth(self, batch: EncodedBatch, beliefs: Sequence[str] = (), stats: bool = False):
        """Forward-backward.

        Returns
        -------
        log_lik : ndarray (B,)
            log P(y_{1:T}) per sequence (sorted order).
        smoothed : dict node -> (T, B, card)
            P(X_t | y_{1:T}) for ``beliefs``.
        counts : dict
            If ``stats``: expected family counts, ``{(node, 0 | 1): (P, card)}`` for
            discrete nodes (slice 0 and slices t >= 1 summed over time and batch), and
            ``{(node, 0 | 1): (N, P)}`` parent posteriors of continuous nodes for every
            frame where they are observed (in the order of ``frame_index``).
        """
        T, B = batch.T, batch.B
        inputs = self.inputs(batch)
        alpha, log_c, _ = self.forward(batch, _inputs=inputs)
        smoothed = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        counts: dict = {}
        parent_post: dict = {}
        if stats:
            for node in self.continuous:
                if node in batch.values:
                    cpd = self.dbn.cpd_at(node, 1)
                    parent_post[node] = np.zeros((T, B, cpd.n_parent_configs))
        beta = np.ones((B, *self.I_shape))
        for t in range(T - 1, -1, -1):
            n = batch.active(t)
            sl, factors = self._factors(inputs, t, n, alpha[t - 1, :n] if t else None, beta[:n])
            cal = sl.tree.calibrate(factors, n, full=True, log_z=False)
            for v in beliefs:
                if v in self.interface:
                    smoothed[v][t, :n] = marginal_of(alpha[t, :n] * beta[:n], self.interface, v)
                else:
                    smoothed[v][t, :n] = cal.belief((v,))
            if stats:
                part = 0 if t == 0 else 1
                for node, fam in sl.layout.family.items():
                    if self.dbn.variables[node].discrete:
                        key = (node, self.dbn.stats_slice(node, part))
                        c = cal.belief(fam).sum(axis=0).reshape(-1, self.dbn.variables[node].card)
                        counts[key] = counts.get(key, 0.0) + c
                    elif node in parent_post:
                        parent_post[node][t, :n] = cal.belief(fam).reshape(n, -1)
            if t:
                beta_prev = cal.belief(sl.I_prev, exclude=(sl.alpha_index,))
                beta = np.ones((B, *self.I_shape))
                beta[:n] = beta_prev
        log_lik = log_c.sum(axis=0)
        if stats:
            for node, post in parent_post.items():
                counts[("posterior", node)] = post
        return log_lik, smoothed, counts

    # -------------------------------------------------------------- viterbi
    def viterbi(self, batch: EncodedBatch):
        """The most probable joint path of every hidden discrete node.

        Returns ({node: (T, B) int}, log P(path, y) (B,)).
        """
        T, B = batch.T, batch.B
        inputs = self.inputs(batch)
        lik_scale = inputs[3]
        delta = np.zeros((T, B, *self.I_shape))
        log_m = np.zeros((T, B))
        for t in range(T):
            n = batch.active(t)
            sl, factors = self._factors(inputs, t, n, delta[t - 1, :n] if t else None)
            table, log_scale = sl.tree.max_marginal(factors, n, self.interface)
            bad = np.flatnonzero(~np.isfinite(log_scale + lik_scale[t, :n]))
            if bad.size and self.continuous:
                factors = self._rescue(sl, factors, inputs, t, n, bad)
                table, log_scale = sl.tree.max_marginal(factors, n, self.interface)
            log_m[t, :n] = log_scale + lik_scale[t, :n]
            self._check(log_m[t, :n], t, batch)
            delta[t, :n] = table
        path = {v: np.full((T, B), -1, dtype=np.int64) for v in self.hidden}
        current = np.zeros((B, len(self.interface)), dtype=np.int64)
        ends = batch.lengths - 1
        for t in range(T - 1, -1, -1):
            n = batch.active(t)
            ending = np.flatnonzero(ends[:n] == t)
            if ending.size:
                flat = delta[t, ending].reshape(ending.size, -1).argmax(axis=1)
                current[ending] = np.stack(np.unravel_index(flat, self.I_shape), axis=1)
            clamp = np.zeros((n, *self.I_shape))
            clamp[(np.arange(n), *current[:n].T)] = 1.0
            sl, factors = self._factors(inputs, t, n, delta[t - 1, :n] if t else None, clamp)
            assignment, _ = sl.tree.mpe(factors, n)
            for v in self.hidden:
                path[v][t, :n] = assignment[v]
            if t:
                current[:n] = np.stack([assignment[prev_name(v)] for v in self.interface], axis=1)
        return path, log_m.sum(axis=0)


def marginal_of(table: np.ndarray, interface: Sequence[str], node: str) -> np.ndarray:
    """Normalised marginal of ``node`` from a (B, *I) table over the interface."""
    axis = 1 + list(interface).index(node)
    other = tuple(a for a in range(1, table.ndim) if a != axis)
    m = table.sum(axis=other) if other else table
    total = m.sum(axis=1, keepdims=True)
    return m / np.where(total > 0, total, 1.0)


def encode_batch(dbn, sequences: Sequence[Mapping]) -> EncodedBatch:
    """Encode a list of sequences {node: array over T} (see DynamicBayesianNetwork)."""
    from .errors import EvidenceError
    from .variables import check_names, encode_column

    lengths = []
    encoded = []
    for i, seq in enumerate(sequences):
        if not isinstance(seq, Mapping):
            raise EvidenceError(f"sequence {i}: must be a dict {{node: array over frames}}")
        check_names(dbn.variables, list(seq), f"sequence {i}: ")
        cols = {}
        T = None
        for node, vals in seq.items():
            var = dbn.variables[node]
            arr = encode_column(var, vals, 0, f"sequence {i}: ")
            if T is not None and len(arr) != T:
                raise EvidenceError(
                    f"sequence {i}: '{node}' has {len(arr)} frames but other nodes have {T}"
                )
            T = len(arr)
            cols[node] = arr
        if not T:
            raise EvidenceError(f"sequence {i}: has no frames (give at least one node's values)")
        lengths.append(T)
        encoded.append(cols)
    if not encoded:
        raise EvidenceError("the batch holds no sequence")
    lengths = np.asarray(lengths, dtype=np.int64)
    order = np.argsort(-lengths, kind="stable")
    lengths_sorted = lengths[order]
    T, B = int(lengths_sorted[0]), len(order)
    codes, values = {}, {}
    names = {k for cols in encoded for k in cols}
    for node in names:
        var = dbn.variables[node]
        if var.discrete:
            arr = np.full((T, B), -1, dtype=np.int64)
        else:
            arr = np.full((T, B, var.dim), np.nan)
        for k, i in enumerate(order):
            col = encoded[i].get(node)
            if col is not None:
                arr[: len(col), k] = col
        (codes if var.discrete else values)[node] = arr
    return EncodedBatch(lengths_sorted, order, codes, values)

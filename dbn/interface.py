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

Exactness under underflow.  The scaled pass (one scale per sequence and message) flushes
to zero any configuration more than ~745 nats below the best one, which is harmless
unless later evidence brings it back (two long runs that favour different states; a
tracker glitch that makes the right task look impossible for a while).  Every scaled
pass therefore carries a bound on the mass it may have lost, and a sequence it cannot
certify is recomputed in the log domain (:meth:`JunctionTree.calibrate_log`, or the
chain's banded products), exact however far apart the hypotheses are, so probability
zero is only ever said of evidence that is truly impossible.

Forward.  With the factors scaled to maximum 1 the step operator never increases the
L1 norm, so the relative error r_t of alpha_t obeys r_t <= (r_{t-1} + delta_t) / z_t,
where z_t <= 1 is the scaled step total and delta_t (1e-300, generous: a flushed
product is below 1e-308) is charged only at steps whose smallest positive product may
underflow (every step of a junction tree, whose products are not seen).  Filtering and
log P(y) are certified when r_T <= 1e-9.

Smoothing.  Flushing only loses mass, so the error of every smoothed marginal, relative
to P(y), is at most the share of P(y) of the mass the two passes flushed.  Mass flushed
forward at step s has the share (its product with the true beta_s) at most
delta_s (max beta^_s + Q_s) / (z_s alpha^_s . beta^_s), where Q_s bounds the backward
pass's own error (the backward step never increases the max norm, so Q obeys the
forward's recursion with the backward's totals); mass flushed backward has at most
(1 + r_{s-1}) delta_s / z^b_s.  The cross terms matter: a hypothesis can be flushed by
the forward pass before it matters and by the backward pass after, and then both
passes agree on a wrong answer (three runs, the middle one deciding: see
tests/test_underflow.py).  Long recordings stay certified, since nothing here grows
with T unless the two passes disagree.  Smoothing also checks that log P(y) through
every step (sum_I alpha_t beta_t against the step totals) agrees with the forward's.
Viterbi and the online filter run in the log domain throughout.

References
----------
.. [1] K. P. Murphy (2002). Dynamic Bayesian Networks: Representation, Inference and
   Learning. PhD thesis, UC Berkeley, sec. 3.4 (the interface algorithm).
.. [2] K. P. Murphy, M. A. Paskin (2001). Linear time inference in hierarchical HMMs.
   NIPS 14.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ._chain import (
    MAX_CHAIN_ENTRIES,
    Chain,
    ChainMatrices,
    ChainStepper,
    _logsumexp_rows,
    log_matmul,
    predict_by_steps,
    support,
)
from ._factored import FORMS, StepOperator
from ._layout import indicator, layout_families
from ._rows import row_extremes, row_min_positive
from .errors import ParameterError, ZeroProbabilityError
from .junction_tree import JunctionTree

__all__ = [
    "InterfaceEngine",
    "EncodedBatch",
    "Likelihoods",
    "StepInputs",
    "ForwardResult",
    "SmoothResult",
    "StreamStep",
    "TreeStepper",
    "prev_name",
    "encode_batch",
    "marginal_of",
]

#: what one scaled step can flush to zero, relative to the message's total (generous:
#: a flushed entry loses at most the smallest subnormal, 5e-324, per entry and factor)
_LOG_FLUSH = np.log(1e-300)
#: relative L1 error of alpha (or disagreement of log P(y) in nats) above which a
#: sequence is recomputed in the log domain
_LOG_TOLERANCE = np.log(1e-9)
_CHECK_TOLERANCE = 1e-9
#: the smallest positive float (a subnormal): max(total, _TINY) is the total itself
#: unless it is zero
_TINY = 5e-324
#: entries per chunk of the passes over every frame that run chunk by chunk
#: (:func:`_log_min_positive`, :func:`_scale_rows`): about 1 MB, in cache
_CHUNK_ENTRIES = 1 << 17


class _Factor(NamedTuple):
    """A likelihood factor of :meth:`InterfaceEngine.likelihoods` being formed: the
    node it is kept under and its log-likelihoods (T, B, P)."""

    node: str
    ll: np.ndarray


class _Part(NamedTuple):
    """The frames ``mask`` (T, B) a node's ``cpd`` evaluates (slice 0's, or the
    others')."""

    mask: np.ndarray
    cpd: Any


#: work buffers larger than this (bytes) are not kept between calls (:class:`_Scratch`)
_SCRATCH_BYTES = 64 << 20


class _Scratch:
    """Work buffers an engine keeps between its calls, by name: the passes' large
    arrays that no result refers to (the forward's alphas inside smoothing, the
    backward's betas).  A fresh array of a few MB is a fresh mapping from the system
    (glibc returns large blocks), and its first write faults in every page: some 2,500
    faults per smoothing call of 40 x 300 frames over 56 states, about a tenth of its
    time.  A kept buffer is mapped once.

    The contents are whatever the last call left (``np.empty``'s contract).  An
    engine is not to be run from two threads at once (nor is the rest of it)."""

    def __init__(self) -> None:
        self._bufs: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: tuple) -> np.ndarray:
        """An uninitialised float array of ``shape``, the same memory as the last call's
        ``name`` when it was as large (a fresh one above :data:`_SCRATCH_BYTES`)."""
        size = int(np.prod(shape, dtype=np.int64))
        if 8 * size > _SCRATCH_BYTES:
            return np.empty(shape)
        buf = self._bufs.get(name)
        if buf is None or buf.size < size:
            buf = self._bufs[name] = np.empty(size)
        return buf[:size].reshape(shape)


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

    def active_counts(self) -> list[int]:
        """:meth:`active` for every t, as a list."""
        return np.searchsorted(-self.lengths, -np.arange(self.T), side="left").tolist()

    def valid(self) -> np.ndarray:
        """(T, B) mask of real frames."""
        return np.arange(self.T)[:, None] < self.lengths[None, :]

    def subset(self, rows: np.ndarray) -> EncodedBatch:
        """The sequences ``rows`` (increasing indices of the sorted order)."""
        lengths = self.lengths[rows]
        T = int(lengths[0]) if len(lengths) else 0
        codes = {k: v[:T, rows] for k, v in self.codes.items()}
        values = {k: v[:T, rows] for k, v in self.values.items()}
        return EncodedBatch(lengths, self.order[rows], codes, values)


class Likelihoods(NamedTuple):
    """The continuous nodes' likelihood factors of a batch (see
    :meth:`InterfaceEngine.likelihoods`).

    Attributes
    ----------
    log : dict node -> ndarray (T, B, *parent cards)
        log-likelihoods (emission weight applied), one factor per merged group.
    scaled : dict node -> ndarray (T, B, *parent cards)
        ``exp(log - peak)``: the factor the scaled pass uses.
    log0, scaled0 : dict node -> ndarray (B, *slice-0 parent cards)
        The same for nodes whose slice-0 CPD has other parents (their own factor).
    log_scale : ndarray (T, B)
        Sum of the peaks subtracted at every frame.
    log_floor : ndarray (T, B)
        log of a lower bound on every positive product of the scaled factors at a
        frame (the sum of each factor's smallest finite log entry, peak subtracted): a
        step whose products stay above what a float holds cannot flush (the scaled
        factors themselves may have flushed entries, which this counts).
    """

    log: dict
    scaled: dict
    log0: dict
    scaled0: dict
    log_scale: np.ndarray
    log_floor: np.ndarray

    def subset(self, rows: np.ndarray, T: int) -> Likelihoods:
        return Likelihoods(
            {k: v[:T, rows] for k, v in self.log.items()},
            {k: v[:T, rows] for k, v in self.scaled.items()},
            {k: v[rows] for k, v in self.log0.items()},
            {k: v[rows] for k, v in self.scaled0.items()},
            self.log_scale[:T, rows],
            self.log_floor[:T, rows],
        )


@dataclass
class StepInputs:
    """Everything a pass needs that does not change over time steps: the CPD tables of
    both slices (and their logs), the likelihood factors and the discrete evidence
    indicators ``{node: (T, B, card)}``."""

    tables0: list
    tables1: list
    lik: Likelihoods
    evidence: dict
    #: the flattened chain's matrices, when the engine uses it
    chain: ChainMatrices | None = None
    _log_tables: tuple | None = field(default=None, repr=False)
    #: the chain's frame factors {log: (T, B, n_J)}, computed once per batch
    frames: dict = field(default_factory=dict, repr=False)

    def log_tables(self) -> tuple[list, list]:
        if self._log_tables is None:
            with np.errstate(divide="ignore"):
                self._log_tables = tuple(
                    [None if f is None else np.log(f) for f in tables]
                    for tables in (self.tables0, self.tables1)
                )
        return self._log_tables

    def subset(self, rows: np.ndarray, T: int) -> StepInputs:
        return StepInputs(
            self.tables0,
            self.tables1,
            self.lik.subset(rows, T),
            {k: v[:T, rows] for k, v in self.evidence.items()},
            self.chain,
            self._log_tables,
        )


class ForwardResult(NamedTuple):
    """Filtering (:meth:`InterfaceEngine.forward`).

    Attributes
    ----------
    alpha : ndarray (T, B, *I_shape), or (T, B, n_I) on the chain
        P(I_t | y_{1:t}) (zero beyond a sequence's end); the chain's is over its kept
        interface's reachable configurations (see :class:`dbn._chain.Chain`).
    log_c : ndarray (T, B)
        log P(y_t | y_{1:t-1}) (zero beyond the end).
    filtered : dict node -> ndarray (T, B, card)
        P(X_t | y_{1:t}) for the requested nodes.
    uncertain : ndarray (B,) bool
        Sequences the scaled pass could not certify (recomputed in the log domain
        unless the caller asked for the scaled pass only).
    log_flush : ndarray (T, B)
        log of what step t may have flushed, relative to alpha_{t-1}'s total (-inf
        where no product of the step can underflow).
    log_error : ndarray (T, B)
        log of the bound r_t on ||alpha_t - alpha^_t||_1 / ||alpha^_t||_1 (see the
        module docstring).
    """

    alpha: np.ndarray
    log_c: np.ndarray
    filtered: dict
    uncertain: np.ndarray
    log_flush: np.ndarray
    log_error: np.ndarray
    #: the chain's alpha over its reachable slice states (T, B, n_J), when they are
    #: more than the interface's
    joint: np.ndarray | None = None
    #: log of alpha's smallest positive entry per frame (T, B), when the pass formed it
    #: (the chain's; its backward pass needs it for the same bound)
    log_min_alpha: np.ndarray | None = None


class SmoothResult(NamedTuple):
    """Forward-backward (:meth:`InterfaceEngine.smooth`).

    Attributes
    ----------
    log_lik : ndarray (B,)
        log P(y_{1:T}) per sequence (sorted order).
    smoothed : dict node -> ndarray (T, B, card)
        P(X_t | y_{1:T}) for the requested nodes.
    counts : dict (node, 0 | 1) -> ndarray (P, card)
        Expected family counts of discrete nodes (slice 0 and slices t >= 1, summed
        over time and batch), when statistics were requested.
    posteriors : dict node -> ndarray (T, B, P)
        Parent posteriors of continuous nodes in every frame, when requested.
    """

    log_lik: np.ndarray
    smoothed: dict
    counts: dict
    posteriors: dict


class BackwardResult(NamedTuple):
    """A scaled backward pass (:meth:`InterfaceEngine._backward`): the smoothed
    marginals {node: (T, B, card)}, the expected counts {(node, slice): (P, card)}
    (empty without statistics), the continuous nodes' parent posteriors
    {node: (T, B, P)}, and which sequences (B,) the pass cannot certify."""

    smoothed: dict
    counts: dict
    posteriors: dict
    uncertain: np.ndarray


class ChainBackward(NamedTuple):
    """The backward pass over the chain (:meth:`InterfaceEngine._chain_backward`):
    as :class:`BackwardResult`, with the transition pairs xi (n_I, n_X, n_J) summed
    over t >= 1, the slice-0 beliefs xi0 (n_J,) and ``last`` (n_I,), the interface at
    each sequence's last frame (summed), in place of the counts."""

    smoothed: dict
    xi: np.ndarray
    xi0: np.ndarray
    last: np.ndarray
    posteriors: dict
    uncertain: np.ndarray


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
    network's CPDs at every call (:meth:`inputs`), so one engine serves all EM iterations.
    """

    def __init__(self, dbn, heuristic: str = "min_fill", path: str = "auto"):
        self.dbn = dbn
        self.interface = tuple(dbn.interface)
        self.I_shape = tuple(dbn.variables[v].card for v in self.interface)
        self.slice0 = _Slice(dbn, True, heuristic)
        self.slice1 = _Slice(dbn, False, heuristic)
        self.hidden = [n for n in dbn.order if dbn.variables[n].discrete]
        self.continuous = [n for n in dbn.order if not dbn.variables[n].discrete]
        #: the flattened 1.5-slice network over its reachable states when it is small
        #: (one matrix product per step); None: the junction trees are used.  Each
        #: call rebuilds it if the CPDs' supports changed or a deferred node is observed
        #: (:meth:`_chain_for`)
        self._chains: dict = {}
        #: how the chain's step is applied: "auto" (the cost model of
        #: :class:`dbn._factored.StepOperator`), "dense" or "factored" (tests run all)
        self.step_form = "auto"
        self._scratch = _Scratch()
        chain = self._chain_for(True) if path != "tree" and Chain.eligible(self) else None
        if path == "chain" and chain is None:
            raise ParameterError("this network cannot be flattened into a chain (see dbn._chain)")
        use = path == "chain" or (path == "auto" and chain is not None and chain.preferred())
        self.chain = chain if use else None

    def _supports(self) -> tuple[list, list]:
        """:func:`dbn._chain.support` of every CPD table, in the layout of
        :meth:`tables` (every entry possible for a node without parameters yet)."""
        out = []
        for sl in (self.slice0, self.slice1):
            factors = [None] * len(sl.layout.scopes)
            for node, k in sl.layout.table_of.items():
                part = 0 if sl.first else 1
                try:
                    cpd = self.dbn.cpd_at(node, part)
                except ParameterError:
                    cpd = None
                if cpd is None or not hasattr(cpd, "table"):
                    cards = [
                        self.dbn.variables[p].card for p in self.dbn.family_parents(node, part)
                    ]
                    factors[k] = np.ones((*cards, self.dbn.variables[node].card), bool)
                else:
                    factors[k] = support(cpd).reshape(cpd.parent_cards + (cpd.card,))
            out.append(factors)
        return out[0], out[1]

    def _chain_for(self, defer: bool) -> Chain | None:
        """The chain over the states the current CPDs' supports reach (deferring what
        :func:`dbn._chain.deferrable` allows when ``defer``); None when it is too large."""
        supports = self._supports()
        key = (defer, *(s.tobytes() for part in supports for s in part if s is not None))
        if key not in self._chains:
            if len(self._chains) >= 8:  # supports rarely change; keep the cache small
                self._chains.clear()
            chain = Chain(self, defer, supports)
            self._chains[key] = chain if chain.step_cost <= MAX_CHAIN_ENTRIES else None
        return self._chains[key]

    def step_operator(self, mats: ChainMatrices, n: int) -> StepOperator:
        """The chain step a -> a K (and back) for ``n`` sequences per step, in the form
        :attr:`step_form` asks for; cached on the chain by the matrices' numbers (the
        same between EM iterations' passes and across calls with unchanged CPDs)."""
        if self.step_form not in FORMS:
            raise ParameterError(f"step_form must be one of {FORMS} (got {self.step_form!r})")
        terms = mats.K[None] if mats.DK is None else mats.DK.transpose(1, 0, 2)
        cache = mats.chain.operators
        key = (self.step_form, n, terms.shape, hashlib.blake2b(terms.tobytes()).digest())
        if key not in cache:
            if len(cache) >= 4:
                cache.clear()
            cache[key] = StepOperator(terms, n, self.step_form)
        return cache[key]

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

    def likelihoods(self, batch: EncodedBatch, chain: Chain | None = None) -> Likelihoods:
        """Likelihood factors of the continuous nodes for every frame.

        With the ``chain`` the pass runs on, a CPD that can (``evaluates_subsets``)
        is evaluated only at the parent configurations the chain's reachable states
        give it; the others get log-likelihood -inf (scaled factor 0), which no pass
        over the chain reads (it gathers its states' configurations).

        Nodes with the same parents, or parents contained in another node's, are
        multiplied into one factor (kept under the first node of the largest scope; the
        others get none; see :meth:`_merge_sub_scopes`), which saves work at every step.
        Each node's log-likelihood is multiplied by its emission weight (tempering; 1
        by default).
        """
        T, B = batch.T, batch.B
        log, scaled, log0, scaled0 = {}, {}, {}, {}
        log_scale = np.zeros((T, B))
        log_floor = np.zeros((T, B))
        valid = batch.valid()
        groups: dict = {}
        alone: list = []
        reached_of: dict = {}  # scope -> the configurations reachable states give it
        compact: dict = {}  # scope -> (T B, C) log-likelihoods over those
        for node in self.continuous:
            vals = batch.values.get(node)
            if vals is None:
                continue
            weight = self.dbn.weights.get(node, 1.0)
            if vals.size and not np.isnan(np.min(vals)):
                # no NaN anywhere (np.min propagates it, in one fast pass): every frame
                observed = valid
            else:
                observed = valid & ~np.all(np.isnan(vals), axis=2)
            cpd1 = self.dbn.cpd_at(node, 1)
            cpd0 = self.dbn.cpd_at(node, 0)
            if cpd0.parent_cards != cpd1.parent_cards:  # slice 0 has fewer parents
                rows = np.flatnonzero(observed[0])
                ll0 = np.zeros((B, cpd0.n_parent_configs))
                if rows.size:
                    ll0[rows] = weight * cpd0.log_likelihood(vals[0, rows])
                peak0 = ll0.max(axis=1)
                peak0 = np.where(np.isfinite(peak0), peak0, 0.0)
                log_floor[0] += _min_finite(ll0, axes=(1,)) - peak0
                log0[node] = ll0.reshape(B, *cpd0.parent_cards)
                scaled0[node] = np.exp(ll0 - peak0[:, None]).reshape(B, *cpd0.parent_cards)
                log_scale[0] += peak0
                observed = observed.copy()
                observed[0] = False
            if cpd0 is cpd1:  # one CPD for every slice: one evaluation over all frames
                parts = (_Part(observed, cpd1),)
            else:
                first, later = observed.copy(), observed.copy()
                first[1:], later[0] = False, False
                parts = (_Part(first, cpd0), _Part(later, cpd1))
            scope = self.dbn.family_parents(node, 1)
            P = cpd1.n_parent_configs
            reached = None
            if chain is not None:
                reached = np.unique(chain._group(scope).code)
                if len(reached) == P:
                    reached = None
            subsets = reached is not None and all(
                getattr(c, "evaluates_subsets", False) for _, c in parts
            )
            # added into its group's factor in place (one array per scope; over the
            # reached configurations only, (T B, C), when the CPDs evaluate subsets)
            if node in log0:  # its own slice-0 factor: kept as a factor of its own
                ll = np.zeros((T, B, P))
                alone.append((node, ll))
            elif scope in groups:
                ll = groups[scope].ll
            elif len(parts) == 1 and not subsets and parts[0].mask.all() and parts[0].mask.size:
                # the first node over this scope, every frame observed: its own
                # evaluation becomes the group's array (no zeros to add it into)
                ll = None
            else:
                ll = np.zeros((T, B, P))
                groups[scope] = _Factor(node, ll)
            flat = None if ll is None else ll.reshape(T * B, P)
            if reached is not None and node not in log0:
                reached_of.setdefault(scope, reached)
            if subsets and node not in log0:
                if scope not in compact:
                    compact[scope] = np.zeros((T * B, len(reached)))
                flat = compact[scope]
            for mask, cpd in parts:
                if not mask.any():
                    continue
                # every frame observed: the values as they are (a view, no gather)
                x = vals.reshape(T * B, -1) if mask.all() else vals[mask]
                if flat is not None and flat.shape[1] < P:
                    ll_rows = cpd.log_likelihood(x, reached)
                else:
                    ll_rows = cpd.log_likelihood(x)
                if flat is None:
                    # a CPD may hand out an array it keeps: the group's array is
                    # written later (other nodes, bounds), so it must be this call's own
                    if weight != 1.0:
                        own = weight * ll_rows
                    elif getattr(cpd, "log_likelihood_fresh", False) and ll_rows.dtype == float:
                        own = ll_rows
                    else:
                        own = np.array(ll_rows, dtype=float)
                    groups[scope] = _Factor(node, own.reshape(T, B, P))
                    continue
                if weight != 1.0:  # a new array: a CPD may hand out one it keeps
                    ll_rows = weight * ll_rows
                if mask.all():  # every frame observed: no gather and scatter
                    flat += ll_rows
                else:
                    flat[np.flatnonzero(mask.reshape(-1))] += ll_rows
        for scope, reached in reached_of.items():  # never read by the chain: -inf (bounds)
            flat = groups[scope].ll.reshape(T * B, -1)
            if scope in compact:
                flat[:, reached] += compact[scope]
            cols = np.ones(flat.shape[1], bool)
            cols[reached] = False
            flat[:, cols] = -np.inf
        self._merge_sub_scopes(groups)
        for node, ll in [*groups.values(), *alone]:
            shape = (T, B, *self.dbn.cpd_at(node, 1).parent_cards)
            factor, peak, low = _scale_rows(ll.reshape(T * B, -1))
            scaled[node] = factor.reshape(shape)
            log[node] = ll.reshape(shape)
            log_scale += peak.reshape(T, B)
            log_floor += (low - peak).reshape(T, B)
        return Likelihoods(log, scaled, log0, scaled0, log_scale, log_floor)

    def _merge_sub_scopes(self, groups: dict) -> None:
        """Add each group's log-likelihood (T, B, P) whose parent scope is contained in
        another group's scope into the largest such group, in place (one factor per
        step instead of several)."""
        cards = {v: self.dbn.variables[v].card for s in groups for v in s}
        for small in sorted(groups, key=len):
            bigger = [s for s in groups if set(small) < set(s)]
            if not bigger:
                continue
            big = max(bigger, key=len)
            ll = groups.pop(small).ll
            T, B = ll.shape[:2]
            src = ll.reshape((T, B) + tuple(cards[v] for v in small))
            # the small scope's axes in the big scope's order, size 1 on the others
            order = sorted(range(len(small)), key=lambda i: big.index(small[i]))
            src = src.transpose((0, 1) + tuple(2 + i for i in order))
            shape = (T, B) + tuple(cards[v] if v in small else 1 for v in big)
            target = groups[big].ll.reshape((T, B) + tuple(cards[v] for v in big))
            target += src.reshape(shape)

    def inputs(self, batch: EncodedBatch) -> StepInputs:
        """The CPD tables of both slices, the likelihoods and the discrete evidence."""
        tables0, tables1 = self.tables()
        evidence = self.evidence(batch)
        chain = model = None
        if self.chain is not None:
            # evidence on a deferred node: carry it in the state for this batch
            model = self._chain_for(not any(x in evidence for x in self.chain.deferred))
            chain = model.matrices(tables0, tables1) if model is not None else None
        return StepInputs(tables0, tables1, self.likelihoods(batch, model), evidence, chain)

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

    def factors(self, inputs: StepInputs, t: int, n: int, carried=None, beta=None, log=False):
        """The slice and the factor list of step ``t`` for the first ``n`` sequences.

        ``carried`` is the message from step t-1 over I_{t-1} (alpha or delta), ``beta``
        the message from the future over I_t (or a clamp); both None when absent.  With
        ``log`` every factor is a log factor (and so must ``carried`` and ``beta`` be).
        """
        sl = self.slice0 if t == 0 else self.slice1
        if log:
            factors = list(inputs.log_tables()[0 if t == 0 else 1])
        else:
            factors = list(inputs.tables0 if t == 0 else inputs.tables1)
        ev, lik = inputs.evidence, inputs.lik
        for node, k in sl.layout.evidence_of.items():
            if node in ev:
                if log:
                    with np.errstate(divide="ignore"):
                        factors[k] = np.log(ev[node][t, :n])
                else:
                    factors[k] = ev[node][t, :n]
        for node, k in sl.layout.likelihood_of.items():
            if sl.first and node in lik.log0:
                factors[k] = (lik.log0 if log else lik.scaled0)[node][:n]
            elif node in lik.log:
                factors[k] = (lik.log if log else lik.scaled)[node][t, :n]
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

    # -------------------------------------------------------------- streaming
    def stepper(self, lag: int = 0) -> ChainStepper | TreeStepper:
        """The online step of this engine, for a stream read one frame at a time with
        beliefs ``lag`` frames back (:class:`dbn.dynamic.OnlineFilter` drives it).

        On the chain path a :class:`~dbn._chain.ChainStepper` (one banded product per
        frame, the likelihoods of every diagonal Gaussian-family node in one batched
        evaluation over the reachable states); otherwise a :class:`TreeStepper` (one
        junction-tree calibration per frame).  Both take the CPDs as they are now and
        run in the log domain (exact: no later pass could certify a scaled one)."""
        if self.chain is not None:
            chain = self._chain_for(False)  # any node may be observed in a frame
            if chain is not None:
                return ChainStepper(self, chain)
        return TreeStepper(self, lag)

    # -------------------------------------------------------------- the log domain
    def log_step(self, inputs: StepInputs, t: int, n: int, carried=None, full=False):
        """One exact forward step: (log calibration, normalised log alpha_t, log c_t).

        ``carried`` is log alpha_{t-1} (B, *I_shape) normalised, None at t = 0."""
        sl, factors = self.factors(inputs, t, n, carried, log=True)
        cal = sl.tree.calibrate_log(factors, n, full=full)
        return cal, cal.belief(self.interface), cal.log_z

    def _exact_forward(self, batch, inputs, beliefs):
        """Filtering in the log domain: (log alpha (T, B, *I), log_c (T, B), filtered)."""
        if inputs.chain is not None:
            return self._chain_exact_forward(batch, inputs, beliefs)
        T, B = batch.T, batch.B
        log_alpha = np.full((T, B, *self.I_shape), -np.inf)
        log_c = np.zeros((T, B))
        filtered = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        full = any(v not in self.interface for v in beliefs)
        for t in range(T):
            n = batch.active(t)
            prev = log_alpha[t - 1, :n] if t else None
            cal, log_alpha[t, :n], log_c[t, :n] = self.log_step(inputs, t, n, prev, full)
            self._check(log_c[t, :n], t, batch)
            for v in beliefs:
                filtered[v][t, :n] = np.exp(
                    marginal_of_log(log_alpha[t, :n], self.interface, v)
                    if v in self.interface
                    else cal.belief((v,))
                )
        return log_alpha, log_c, filtered

    def _exact_smooth(self, batch, inputs, beliefs, stats):
        """Forward-backward in the log domain; returns a :class:`SmoothResult` whose
        counts are summed, {key: (P, card)}."""
        if inputs.chain is not None:
            return self._chain_exact_smooth(batch, inputs, beliefs, stats)
        T, B = batch.T, batch.B
        log_alpha, log_c, _ = self._exact_forward(batch, inputs, ())
        smoothed = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        counts: dict = {}
        posteriors = self._posterior_arrays(batch) if stats else {}
        log_beta = np.zeros((B, *self.I_shape))
        for t in range(T - 1, -1, -1):
            n = batch.active(t)
            prev = log_alpha[t - 1, :n] if t else None
            sl, factors = self.factors(inputs, t, n, prev, log_beta[:n], log=True)
            cal = sl.tree.calibrate_log(factors, n, full=True)
            for v in beliefs:
                smoothed[v][t, :n] = np.exp(cal.belief((v,)))
            if stats:
                self._accumulate(sl, t, n, np.ones(n), _exp_of(cal.belief), counts, posteriors)
            if t:
                log_beta = np.zeros((B, *self.I_shape))
                log_beta[:n] = cal.belief(sl.I_prev, exclude=(sl.alpha_index,))
        return SmoothResult(log_c.sum(axis=0), smoothed, counts, posteriors)

    # -------------------------------------------------------------- forward
    def forward(self, batch: EncodedBatch, beliefs: Sequence[str] = (), _inputs=None):
        """Filtering: a scaled pass, with the sequences it cannot certify recomputed in
        the log domain.  Returns a :class:`ForwardResult` (``alpha`` holds the scaled
        pass's alphas)."""
        inputs = _inputs or self.inputs(batch)
        res = self._scaled_forward(batch, inputs, beliefs)
        rows = np.flatnonzero(res.uncertain)
        if rows.size:
            sub = batch.subset(rows)
            log_alpha, log_c, filtered = self._exact_forward(
                sub, inputs.subset(rows, sub.T), beliefs
            )
            T = sub.T
            res.log_c[:, rows] = 0.0
            res.log_c[:T, rows] = log_c
            res.alpha[:, rows] = 0.0
            res.alpha[:T, rows] = np.exp(log_alpha)
            for v in beliefs:
                res.filtered[v][:, rows] = 0.0
                res.filtered[v][:T, rows] = filtered[v]
        return res

    def _scaled_forward(self, batch, inputs, beliefs=(), scratch=False) -> ForwardResult:
        """The scaled pass with its error bound (see the module docstring); with
        ``scratch`` the chain's alphas are in the engine's work buffers (the caller reads
        them before its next call and hands them to no one)."""
        if inputs.chain is not None:
            return self._chain_forward(batch, inputs, beliefs, scratch)
        T, B = batch.T, batch.B
        alpha = np.zeros((T, B, *self.I_shape))
        log_z = np.zeros((T, B))
        filtered = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        full = any(v not in self.interface for v in beliefs)
        for t in range(T):
            n = batch.active(t)
            sl, factors = self.factors(inputs, t, n, alpha[t - 1, :n] if t else None)
            cal = sl.tree.calibrate(factors, n, full=full)
            log_z[t, :n] = cal.log_z
            alpha[t, :n] = cal.belief(self.interface)
            for v in beliefs:
                filtered[v][t, :n] = (
                    marginal_of(alpha[t, :n], self.interface, v)
                    if v in self.interface
                    else cal.belief((v,))
                )
        # inside a tree the products are not seen: every step is charged
        log_flush = np.where(batch.valid(), _LOG_FLUSH, -np.inf)
        return _certified(alpha, log_z, filtered, log_flush, batch, inputs.lik.log_scale)

    # -------------------------------------------------------------- backward
    def _posterior_arrays(self, batch, allocate: bool = True) -> dict:
        """{continuous node observed in the batch: zeros (T, B, P)} (None without
        ``allocate``)."""
        out = {}
        for node in self.continuous:
            if node in batch.values:
                cpd = self.dbn.cpd_at(node, 1)
                shape = (batch.T, batch.B, cpd.n_parent_configs)
                out[node] = np.zeros(shape) if allocate else None
        return out

    def _accumulate(self, sl, t, n, weight, belief, counts, posteriors) -> None:
        """Add step ``t``'s family marginals, weighted per sequence by ``weight`` (n,),
        to ``counts`` {key: (P, card)}, and store the parent posteriors of continuous
        nodes; ``belief(family) -> (n, *cards)``."""
        part = 0 if t == 0 else 1
        for node, fam in sl.layout.family.items():
            if self.dbn.variables[node].discrete:
                key = (node, self.dbn.stats_slice(node, part))
                c = weight @ belief(fam).reshape(n, -1)
                c = c.reshape(-1, self.dbn.variables[node].card)
                counts[key] = counts[key] + c if key in counts else c
            elif node in posteriors:
                posteriors[node][t, :n] = belief(fam).reshape(n, -1)

    def _tree_backward(self, batch, inputs, fwd, beliefs, stats, weight) -> BackwardResult:
        """The scaled backward pass over the junction trees; see :meth:`_chain_backward`."""
        T, B = batch.T, batch.B
        alpha = fwd.alpha
        smoothed = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        counts: dict = {}
        posteriors = self._posterior_arrays(batch) if stats else {}
        lik_scale = inputs.lik.log_scale
        log_z, log_dot, log_top = np.zeros((T, B)), np.zeros((T, B)), np.zeros((T, B))
        beta = np.ones((B, *self.I_shape))
        for t in range(T - 1, -1, -1):
            n = batch.active(t)
            sl, factors = self.factors(inputs, t, n, alpha[t - 1, :n] if t else None, beta[:n])
            cal = sl.tree.calibrate(factors, n, full=True, log_z=True)
            log_z[t, :n] = cal.log_z
            with np.errstate(divide="ignore"):
                log_dot[t, :n] = np.log((alpha[t, :n] * beta[:n]).reshape(n, -1).sum(axis=1))
                log_top[t, :n] = np.log(beta[:n].reshape(n, -1).max(axis=1))
            for v in beliefs:
                if v in self.interface:
                    smoothed[v][t, :n] = marginal_of(alpha[t, :n] * beta[:n], self.interface, v)
                else:
                    smoothed[v][t, :n] = cal.belief((v,))
            if stats:
                self._accumulate(sl, t, n, weight[:n], cal.belief, counts, posteriors)
            if t:
                beta = np.ones((B, *self.I_shape))
                beta[:n] = cal.belief(sl.I_prev, exclude=(sl.alpha_index,))
        log_flush = np.where(batch.valid(), _LOG_FLUSH, -np.inf)  # every step charged
        uncertain = _smoothing_uncertain(
            BackwardTotals(log_z, log_dot, log_top, log_flush), fwd, batch, lik_scale
        )
        return BackwardResult(smoothed, counts, posteriors, uncertain)

    def _backward(self, batch, inputs, fwd, beliefs, stats, weight) -> BackwardResult:
        """The scaled backward pass by the chain or the trees."""
        if inputs.chain is None:
            return self._tree_backward(batch, inputs, fwd, beliefs, stats, weight)
        bw = self._chain_backward(batch, inputs, fwd, beliefs, stats, weight)
        counts = inputs.chain.chain.counts(bw.xi, bw.xi0, bw.last, inputs.chain.D) if stats else {}
        return BackwardResult(bw.smoothed, counts, bw.posteriors, bw.uncertain)

    def smooth(self, batch: EncodedBatch, beliefs: Sequence[str] = (), stats: bool = False):
        """Forward-backward: a scaled pass, with the sequences it cannot certify (error
        bound, or disagreement of log P(y) across time steps) recomputed in the log
        domain.  Returns a :class:`SmoothResult`."""
        inputs = self.inputs(batch)
        fwd = self._scaled_forward(batch, inputs, scratch=True)
        # the certificate of smoothing is the agreement of log P(y) through every step
        # (see the module docstring); the forward bound alone is too loose for it
        dead = ~np.isfinite(fwd.log_c).all(axis=0)
        weight = (~dead).astype(float)
        smoothed, counts, posteriors, uncertain = self._backward(
            batch, inputs, fwd, beliefs, stats, weight
        )
        redo = dead | uncertain
        if stats and (redo & ~dead).any():
            # a sequence failed the check after its statistics were added: add again
            # without it (rare: the check almost always fails with the bound)
            counts = self._backward(batch, inputs, fwd, (), stats, (~redo).astype(float)).counts
        log_lik = fwd.log_c.sum(axis=0)
        rows = np.flatnonzero(redo)
        if rows.size:
            sub = batch.subset(rows)
            exact = self._exact_smooth(sub, inputs.subset(rows, sub.T), beliefs, stats)
            log_lik[rows] = exact.log_lik
            for v in beliefs:
                smoothed[v][:, rows] = 0.0
                smoothed[v][: sub.T, rows] = exact.smoothed[v]
            for node, post in exact.posteriors.items():  # arrays may be shared
                posteriors[node][:, rows] = 0.0
                posteriors[node][: sub.T, rows] = post
            for key, c in exact.counts.items():
                counts[key] = counts[key] + c if key in counts else c
        return SmoothResult(log_lik, smoothed, counts, posteriors)

    # -------------------------------------------------------------- the chain
    def _chain_forward(self, batch, inputs, beliefs, scratch=False) -> ForwardResult:
        """The scaled pass over the flattened chain (see :mod:`dbn._chain`); ``alpha``
        is over the chain's reachable interface states (T, B, n_I), ``joint`` over its
        reachable slice states (T, B, n_J) when they differ.  The loop over time does
        one product and a normalisation per step; everything else is done after it,
        over all frames at once."""
        mats = inputs.chain
        chain, K0 = mats.chain, mats.K0
        T, B = batch.T, batch.B
        e = chain.frame_factors(inputs, batch, log=False)
        same = chain.n_J == chain.n_I  # J is the interface: one array serves both
        counts = batch.active_counts()
        if scratch:  # the rows of ended sequences zeroed here, the others all written
            joint = self._scratch.get("joint", (T, B, chain.n_J))
            alpha = joint if same else self._scratch.get("alpha", (T, B, chain.n_I))
            ended = np.arange(B) >= np.asarray(counts)[:, None]  # (T, B)
            joint[ended] = 0.0
            if not same:
                alpha[ended] = 0.0
        else:
            joint = np.zeros((T, B, chain.n_J))
            alpha = joint if same else np.zeros((T, B, chain.n_I))
        z = np.ones((T, B))
        a = None
        step = self.step_operator(mats, B)
        dense = step.dense
        # per-step buffers and bound ufuncs: at (B, n_J) per step the numpy calls'
        # overhead is most of the cost (np.dot: the same BLAS product as np.matmul for
        # C-contiguous 2-D operands, with a microsecond less of dispatch).  Row sums by
        # a reduction, not a product with ones: a row's sum must not depend on the
        # batch it is in (BLAS's may)
        col = np.empty((B, 1))
        matmul, multiply, divide, maximum = np.dot, np.multiply, np.divide, np.maximum
        add = np.add.reduce
        for t, n in enumerate(counts):
            out = joint[t] if n == B else joint[t, :n]  # in place: the fewest calls
            e_t = e[t] if n == B else e[t, :n]
            if t:
                prev = a if len(a) == n else a[:n]
                if dense is not None:
                    matmul(prev, dense, out=out)
                else:
                    step.forward(prev, out)
                multiply(out, e_t, out=out)
            else:
                multiply(K0, e_t, out=out)
            total = add(out, axis=1, out=z[t] if n == B else z[t, :n])
            # a zero total (impossible evidence) divides a zero row by the smallest
            # subnormal (every positive total is at least that): it stays zero
            c = col if n == B else col[:n]
            divide(out, maximum(total[:, None], _TINY, out=c), out=out)
            a = out if same else chain.interface_of(out)
            if not same:
                alpha[t, :n] = a
        filtered = self._chain_beliefs(mats, joint, alpha, beliefs)
        # a step can flush only if its smallest positive product underflows
        low_alpha = _log_min_positive(alpha, axis=2)
        floor = inputs.lik.log_floor + np.concatenate([np.zeros((1, B)), low_alpha[:-1]])
        floor += np.where(np.arange(T)[:, None] > 0, mats.log_min_K, mats.log_min_K0)
        log_flush = np.where(batch.valid() & (floor < _LOG_FLUSH), _LOG_FLUSH, -np.inf)
        with np.errstate(divide="ignore"):
            log_z = np.log(z)
        res = _certified(alpha, log_z, filtered, log_flush, batch, inputs.lik.log_scale)
        return res._replace(joint=None if same else joint, log_min_alpha=low_alpha)

    def _chain_beliefs(self, mats, joint, alpha, beliefs) -> dict:
        """{node: (T, B, card)} marginals of normalised beliefs over J (T, B, n_J) and
        their interface sums (T, B, n_I); deferred nodes through D (no future)."""
        chain = mats.chain
        T, B = joint.shape[:2]
        out = {}
        flat_J, flat_I = joint.reshape(T * B, -1), alpha.reshape(T * B, -1)
        later = [v for v in beliefs if v in chain.deferred]
        kept = [v for v in beliefs if v not in chain.deferred]
        for v, m in chain.marginals(flat_J, kept).items():
            out[v] = m.reshape(T, B, -1)
        if later:
            for v, m in chain.deferred_marginals(flat_I, mats.D, later).items():
                out[v] = m.reshape(T, B, -1)
        return out

    def _chain_backward(self, batch, inputs, fwd, beliefs, stats, weight) -> ChainBackward:
        """The scaled backward pass over the chain (a :class:`ChainBackward`); ``weight``
        (B,) selects the sequences whose statistics are summed.

        gamma_t(J) is the forward's alpha_t(J) times beta_t(I(J)), normalised, so the
        loop does one product per step (w_t K^T); the marginals, the certificate's
        totals and the smallest products are formed after it over all frames.  A
        deferred node x of frame t-1 is summed at step t: its smoothed marginal is
        sum_i alpha_{t-1}(i) D(i, x) b_x(i) / z_t with b_x = Kx(., x, .) w_t (one
        product for every configuration of the deferred nodes, whose sum is beta), and
        at a sequence's last frame sum_i gamma(i) D(i, x)."""
        mats = inputs.chain
        chain, K0, K, D, DK = mats.chain, mats.K0, mats.K, mats.D, mats.DK
        T, B = batch.T, batch.B
        e = chain.frame_factors(inputs, batch, log=False)
        later = [v for v in beliefs if v in chain.deferred]
        xi, xi0 = np.zeros((chain.n_I, chain.n_J)), np.zeros(chain.n_J)
        step = self.step_operator(mats, B)
        dense_T = step.dense_T
        px_all = np.zeros((T, B, chain.n_X)) if later else None
        z = np.ones((T, B))
        alpha = fwd.alpha
        joint = alpha if fwd.joint is None else fwd.joint
        counts = batch.active_counts()
        norm = np.zeros((T, B))  # sum of beta~_{t-1} before normalisation, at t
        expand = not chain.expand_is_identity
        # per-step buffers: at one short row per step, allocations are part of the cost
        w_buf, nb_buf = np.empty((B, chain.n_J)), np.empty((B, chain.n_I))
        col = np.empty((B, 1))
        matmul, multiply, divide, maximum = np.dot, np.multiply, np.divide, np.maximum
        add = np.add.reduce
        kept = [v for v in beliefs if v not in chain.deferred]
        # the parent scopes of the continuous nodes, whose posteriors EM reads
        scopes = [(v,) for v in kept]
        for node in self._posterior_arrays(batch, allocate=False) if stats else ():
            scope = tuple(self.dbn.family_parents(node, 1))
            if scope not in scopes:
                scopes.append(scope)
        # beta^ = 1 at (and beyond) a sequence's last frame: those rows are set as the
        # loop reaches them, the others written by it (no pass filling the whole array)
        if _gamma_in_place(chain, scopes):
            betas = np.empty((T, B, chain.n_I))  # becomes the smoothed beliefs
        else:
            betas = self._scratch.get("betas", (T, B, chain.n_I))
        # the common case (every sequence as long as the batch, nothing summed inside
        # the loop, the dense product): the same steps without the slicing
        tight = counts[-1] == B and not stats and not later and dense_T is not None and not expand
        if tight:
            betas[T - 1] = 1.0
            for t in range(T - 1, 0, -1):
                multiply(e[t], betas[t], out=w_buf)
                matmul(w_buf, dense_T, out=nb_buf)
                s = add(nb_buf, axis=1, out=norm[t])
                divide(nb_buf, maximum(s[:, None], _TINY, out=col), out=betas[t - 1])
            z[0] = multiply(e[0], betas[0], out=w_buf) @ K0
        for t in range(T - 1, -1, -1) if not tight else ():  # the general loop
            n = counts[t]
            if n < B or t == T - 1:  # rows of sequences that end at t or before
                betas[t, n if t < T - 1 else 0 :] = 1.0
            b_t = betas[t, :n]
            b_J = chain.expand(b_t) if expand else b_t
            w = multiply(e[t, :n], b_J, out=w_buf[:n])
            if t == 0:
                z[0, :n] = total = w @ K0
            elif later:
                bx = step.backward_pieces(w)  # (n, n_X, n_I): b_x for every x
                px_all[t - 1, :n] = np.einsum("ni,nxi->nx", alpha[t - 1, :n], bx)
                nb = bx.sum(axis=1)  # D is inside DK
            elif dense_T is not None:
                nb = matmul(w, dense_T, out=nb_buf[:n])
            else:
                nb = step.backward(w, nb_buf[:n])
            if stats:
                if t:
                    total = np.einsum("ni,ni->n", alpha[t - 1, :n], nb)
                scale = np.where(total > 0, total, 1.0)
                if t:
                    xi += (alpha[t - 1, :n] * (weight[:n] / scale)[:, None]).T @ w
                else:
                    xi0 += (weight[:n] / scale) @ (K0 * w)
            if t:
                if counts[t - 1] > n:  # sequences whose last frame is t - 1
                    betas[t - 1, n : counts[t - 1]] = 1.0
                s = add(nb, axis=1, out=norm[t, :n])
                # evidence impossible: beta~ is zero (as is alpha), and stays so
                divide(nb, maximum(s[:, None], _TINY, out=col[:n]), out=betas[t - 1, :n])
        valid = batch.valid()
        low_beta, top, dot, by_scope = _chain_gamma(chain, joint, betas, scopes)
        with np.errstate(divide="ignore"):
            low_beta = np.log(low_beta)
        low_beta[np.isinf(low_beta)] = 0.0
        # z^b_t = alpha^_{t-1} . beta~_{t-1} = norm_t (alpha^_{t-1} . beta^_{t-1})
        dot = np.where(valid, dot, 1.0)
        z[1:] = np.where(valid[1:], norm[1:] * dot[:-1], 1.0)
        smoothed = {v: by_scope[(v,)] for v in kept}
        # one array per parent scope, shared by the nodes over it (read-only for them:
        # an HHMM's observations mostly share one scope, and the arrays are large)
        posteriors = {}
        for node in self._posterior_arrays(batch, allocate=False) if stats else ():
            scope = tuple(self.dbn.family_parents(node, 1))
            m = by_scope[scope]
            shared = len(scope) == 1 and scope[0] in kept  # also a belief returned
            posteriors[node] = m.copy() if shared else m
        ends, rows = batch.lengths - 1, np.arange(B)
        last = np.zeros(chain.n_I)
        if later or (stats and chain.deferred):
            # gamma at each sequence's last frame, where beta^ = 1: the forward's joint
            j_last = joint[ends, rows]
            j_last /= np.maximum(j_last.sum(axis=1), _TINY)[:, None]
            g_last = chain.interface_of(j_last)  # (B, n_I)
            if stats:
                last = weight @ g_last
            if later:
                px_all[:-1] /= np.where(z[1:] > 0, z[1:], 1.0)[:, :, None]  # z_{t+1}
                px_all[ends, rows] = g_last @ D
                for v, m in chain.deferred_of(px_all.reshape(T * B, *chain.X_shape), later).items():
                    smoothed[v] = m.reshape(T, B, -1)
        # the certificate's totals (see BackwardTotals) and the steps that may flush
        floor = inputs.lik.log_floor + low_beta
        floor[0] += mats.log_min_K0
        low_alpha = fwd.log_min_alpha
        if low_alpha is None:
            low_alpha = _log_min_positive(alpha, axis=2)
        floor[1:] += low_alpha[:-1] + mats.log_min_K
        log_flush = np.where(valid & (floor < _LOG_FLUSH), _LOG_FLUSH, -np.inf)
        with np.errstate(divide="ignore"):
            totals = BackwardTotals(np.log(z), np.log(dot), np.log(top), log_flush)
        uncertain = _smoothing_uncertain(totals, fwd, batch, inputs.lik.log_scale)
        xi = xi[:, None, :] * (DK if DK is not None else K[:, None, :])
        return ChainBackward(smoothed, xi, xi0, last, posteriors, uncertain)

    def _chain_exact_forward(self, batch, inputs, beliefs):
        """Filtering over the chain in the log domain (log alpha over the chain's
        reachable interface states, (T, B, n_I))."""
        mats = inputs.chain
        chain, K0, K = mats.chain, mats.K0, mats.K
        T, B = batch.T, batch.B
        le = chain.frame_factors(inputs, batch, log=True)
        log_alpha = np.full((T, B, chain.n_I), -np.inf)
        log_c = np.zeros((T, B))
        filtered = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        kept = [v for v in beliefs if v not in chain.deferred]
        later = [v for v in beliefs if v in chain.deferred]
        for t in range(T):
            n = batch.active(t)
            la, log_c[t, :n] = chain.log_step(K0, K, le[t, :n], log_alpha[t - 1, :n] if t else None)
            self._check(log_c[t, :n], t, batch)
            log_alpha[t, :n] = chain.log_interface(la)
            a = np.exp(la)
            for v in kept:
                filtered[v][t, :n] = chain.marginal(a, v)
            for v, m in chain.deferred_marginals(chain.interface_of(a), mats.D, later).items():
                filtered[v][t, :n] = m
        return log_alpha, log_c, filtered

    def _chain_exact_smooth(self, batch, inputs, beliefs, stats) -> SmoothResult:
        """Forward-backward over the chain in the log domain (counts summed)."""
        mats = inputs.chain
        chain, K0, K, D, DK = mats.chain, mats.K0, mats.K, mats.D, mats.DK
        T, B = batch.T, batch.B
        log_alpha, log_c, _ = self._chain_exact_forward(batch, inputs, ())
        le = chain.frame_factors(inputs, batch, log=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_K, log_K0 = np.log(K), np.log(K0)
            # the deferred split of each pair: D Kx / K (0 where K is)
            ratio = np.where(K[:, None, :] > 0, DK / K[:, None, :], 0.0) if DK is not None else None
        smoothed = {v: np.zeros((T, B, self.dbn.variables[v].card)) for v in beliefs}
        kept = [v for v in beliefs if v not in chain.deferred]
        later = [v for v in beliefs if v in chain.deferred]
        posteriors = self._posterior_arrays(batch) if stats else {}
        xi, xi0 = np.zeros((chain.n_I, chain.n_J)), np.zeros(chain.n_J)
        last = np.zeros(chain.n_I)
        split = DK.transpose(2, 1, 0).reshape(chain.n_J, -1) if later else None
        log_beta = np.zeros((B, chain.n_I))
        rows = max(1, (1 << 22) // (chain.n_I * chain.n_J))  # rows per block of xi
        counts = batch.active_counts() + [0]
        for t in range(T - 1, -1, -1):
            n = counts[t]
            lw = le[t, :n] + chain.expand(log_beta[:n])
            lpred = log_matmul(log_alpha[t - 1, :n], K) if t else log_K0[None]
            lg = lpred + lw
            lz = _logsumexp_rows(lg)
            gamma = np.exp(lg - lz[:, None])
            for v in kept:
                smoothed[v][t, :n] = chain.marginal(gamma, v)
            ending = slice(counts[t + 1], n)
            if (later or stats and chain.deferred) and counts[t + 1] < n:
                g_I = chain.interface_of(gamma[ending])
                for v, m in chain.deferred_marginals(g_I, D, later).items():
                    smoothed[v][t, ending] = m
                if stats:
                    last += g_I.sum(axis=0)
            if stats:
                if t:
                    for s in range(0, n, rows):
                        r = slice(s, min(n, s + rows))
                        x = log_alpha[t - 1, r][:, :, None] + log_K[None] + lw[r][:, None, :]
                        xi += np.exp(x - lz[r][:, None, None]).sum(axis=0)
                else:
                    xi0 += gamma.sum(axis=0)
                for node in posteriors:
                    scope = self.dbn.family_parents(node, 1)
                    posteriors[node][t, :n] = chain.scope_marginal(gamma, scope)
            if t:
                if later:
                    # log b_x (n, n_X, n_I), each D Kx(., x, .) w: D already inside
                    lbx = log_matmul(lw, split).reshape(n, chain.n_X, chain.n_I)
                    lp = log_alpha[t - 1, :n][:, None, :] + lbx - lz[:, None, None]
                    px = np.exp(lp).sum(axis=2)
                    for v, m in chain.deferred_of(px.reshape(n, *chain.X_shape), later).items():
                        smoothed[v][t - 1, :n] = m
                    lb = np.logaddexp.reduce(lbx, axis=1)
                else:
                    lb = log_matmul(lw, K.T)
                total = _logsumexp_rows(lb)
                log_beta = np.zeros((B, chain.n_I))
                log_beta[:n] = lb - np.where(np.isfinite(total), total, 0.0)[:, None]
        xi = xi[:, None, :] * (ratio if ratio is not None else 1.0)
        counts_out = chain.counts(xi, xi0, last, D) if stats else {}
        return SmoothResult(log_c.sum(axis=0), smoothed, counts_out, posteriors)

    # -------------------------------------------------------------- viterbi
    def viterbi(self, batch: EncodedBatch):
        """The most probable joint path of every hidden discrete node, by max-product in
        the log domain (exact however far apart the paths' probabilities are).

        Returns ({node: (T, B) int}, log P(path, y) (B,)).
        """
        T, B = batch.T, batch.B
        inputs = self.inputs(batch)
        delta = np.zeros((T, B, *self.I_shape))
        log_m = np.zeros((T, B))
        for t in range(T):
            n = batch.active(t)
            sl, factors = self.factors(inputs, t, n, delta[t - 1, :n] if t else None, log=True)
            delta[t, :n], log_m[t, :n] = sl.tree.max_marginal(factors, n, self.interface, log=True)
            self._check(log_m[t, :n], t, batch)
        path = {v: np.full((T, B), -1, dtype=np.int64) for v in self.hidden}
        current = np.zeros((B, len(self.interface)), dtype=np.int64)
        ends = batch.lengths - 1
        for t in range(T - 1, -1, -1):
            n = batch.active(t)
            ending = np.flatnonzero(ends[:n] == t)
            if ending.size:
                flat = delta[t, ending].reshape(ending.size, -1).argmax(axis=1)
                current[ending] = np.stack(np.unravel_index(flat, self.I_shape), axis=1)
            clamp = np.full((n, *self.I_shape), -np.inf)
            clamp[(np.arange(n), *current[:n].T)] = 0.0
            prev = delta[t - 1, :n] if t else None
            sl, factors = self.factors(inputs, t, n, prev, clamp, log=True)
            assignment, _ = sl.tree.mpe(factors, n, log=True)
            for v in self.hidden:
                path[v][t, :n] = assignment[v]
            if t:
                current[:n] = np.stack([assignment[prev_name(v)] for v in self.interface], axis=1)
        return path, log_m.sum(axis=0)


class StreamStep(NamedTuple):
    """One frame absorbed by a stepper (:meth:`InterfaceEngine.stepper`).

    Attributes
    ----------
    frame : object
        The frame's factors in the stepper's form (a backward pass over a window of
        frames uses them again).
    first : bool
        The stream's first frame (slice 0's CPDs).
    carried : ndarray or None
        The normalised log forward message into the frame, over the previous frame's
        interface (None at the first frame).
    log_alpha : ndarray
        The normalised log forward message out of the frame (the next one's
        ``carried``): (1, *I_shape) on the trees, (1, n_I) on the chain.
    log_c : float
        log P(y_t | y_{0:t-1}).
    joint : object
        What the frame's beliefs come from: the calibration of its tree
        (:class:`TreeStepper`), or the normalised log alpha over the chain's reachable
        slice states (1, n_J) (:class:`~dbn._chain.ChainStepper`).
    """

    frame: object
    first: bool
    carried: np.ndarray | None
    log_alpha: np.ndarray
    log_c: float
    joint: object


class TreeStepper:
    """The online step over the junction trees (see :meth:`InterfaceEngine.stepper`).

    A frame is encoded as slice 1 of a two-frame batch (slice 0 at the first frame),
    so that the CPDs of its slice evaluate it; one log-domain calibration of the
    1.5-slice tree per frame (fully calibrated when beliefs outside the interface, or
    a backward pass, need it), and per window frame on the way back: beta over the
    newest frame's interface is 1, each earlier frame's beta the Shafer-Shenoy message
    of the later frame's tree towards its alpha factor (Murphy 2002, sec. 3.4)."""

    def __init__(self, engine: InterfaceEngine, lag: int = 0):
        self.engine = engine
        self.nodes = list(engine.hidden)
        self._tables = engine.tables()
        #: the tables' logs, taken once per stream (StepInputs would per frame)
        self._log_tables = StepInputs(*self._tables, None, {}).log_tables()
        self._full = lag > 0 or any(v not in engine.interface for v in self.nodes)

    def forward(self, frame: Mapping, t: int, carried) -> StreamStep:
        """Absorb ``frame`` {node: value} (missing nodes unobserved), the stream's frame
        ``t``, after the normalised log alpha ``carried`` (1, *I_shape) (None at t = 0).

        Raises
        ------
        EvidenceError
            An unknown node or a bad value.
        ZeroProbabilityError
            The frame's evidence is impossible given the stream so far."""
        from .errors import EvidenceError
        from .variables import encode_column, frame_vector

        eng = self.engine
        dbn = eng.dbn
        first = t == 0
        t_local = 0 if first else 1
        seq = {}
        for node, value in frame.items():
            if node not in dbn.variables:
                raise EvidenceError(f"frame {t}: unknown node '{node}'")
            var = dbn.variables[node]
            if var.discrete:
                code = int(encode_column(var, [value], 1, f"frame {t}: ")[0])
                seq[node] = np.array([-1] * t_local + [code])
            else:
                vec = frame_vector(var, value, t)
                if np.isinf(vec).any():
                    raise EvidenceError(f"frame {t}: '{node}' contains infinite values")
                seq[node] = np.concatenate([np.full((t_local, var.dim), np.nan), vec[None]])
        if not seq:  # nothing observed: a frame of pure prediction
            seq[self.nodes[0]] = [None] * (t_local + 1)
        batch = encode_batch(dbn, [seq])
        inputs = StepInputs(
            *self._tables,
            eng.likelihoods(batch),
            eng.evidence(batch),
            _log_tables=self._log_tables,
        )
        cal, log_alpha, log_c = eng.log_step(inputs, t_local, 1, carried, self._full)
        if not np.isfinite(log_c[0]):
            raise ZeroProbabilityError(
                f"frame {t}: the evidence has probability zero under the model (nodes "
                f"observed in that frame: {sorted(frame)})",
                node=sorted(frame)[0] if frame else None,
                frame=t,
            )
        return StreamStep(inputs, first, carried, log_alpha, float(log_c[0]), cal)

    def filtered(self, step: StreamStep) -> dict[str, np.ndarray]:
        """P(X_t | y_{0:t}) {node: (card,)} of every hidden node at a frame just
        absorbed."""
        eng = self.engine
        return {
            v: np.exp(
                marginal_of_log(step.log_alpha, eng.interface, v)
                if v in eng.interface
                else step.joint.belief((v,))
            )[0]
            for v in self.nodes
        }

    def predict(self, carried, t: int, ahead: int) -> dict[str, np.ndarray]:
        """The beliefs {node: (card,)} ``ahead`` >= 1 unobserved frames after the
        normalised log alpha ``carried`` of the stream's frame t - 1 (None at t = 0):
        ``ahead`` calibrations on frames of pure prediction."""
        return predict_by_steps(self, carried, t, ahead)

    def smoothed(
        self, window: Sequence[StreamStep], first: int, count: int
    ) -> list[dict[str, np.ndarray]]:
        """The beliefs {node: (card,)} of ``window[first:first + count]`` given every
        frame of the window (oldest first), by a backward pass from its newest frame."""
        eng = self.engine
        out = []
        log_beta = None
        for j in range(len(window) - 1, first - 1, -1):
            step = window[j]
            t_local = 0 if step.first else 1
            sl = eng.slice0 if step.first else eng.slice1
            if log_beta is None:  # the newest frame: beta = 1, its forward calibration
                cal = step.joint
            else:
                sl, factors = eng.factors(step.frame, t_local, 1, step.carried, log_beta, log=True)
                cal = sl.tree.calibrate_log(factors, 1, full=True)
            if j < first + count:
                out.append({v: np.exp(cal.belief((v,)))[0] for v in self.nodes})
            if j > first:
                log_beta = cal.belief(sl.I_prev, exclude=(sl.alpha_index,))
        return out[::-1]


def _chain_gamma(chain, joint, betas, scopes):
    """The reads of the smoothed beliefs after the chain's backward loop, in one pass
    over the frames a chunk of rows at a time (each chunk read from memory once and
    worked on in cache, where separate passes over all frames read every array
    several times; at 190 states that was about a tenth of smoothing).

    ``joint`` (T, B, n_J) is the forward's normalised alpha^ over the slice states,
    ``betas`` (T, B, n_I) the normalised beta^ (overwritten: gamma~ is formed in its
    buffer when J is the interface).  gamma~(J) = alpha^(J) beta^(I(J)) is
    unnormalised; the marginals read of it, narrower, are divided by its totals
    sum_J gamma~(J) = alpha^ . beta^ (a zero total, impossible evidence, divides
    zeros by the smallest subnormal: zeros).

    Returns (min positive beta^ (T, B) (0 where none), max beta^ (T, B), alpha^ .
    beta^ (T, B), {scope: (T, B, P) marginals}) for every parent scope in ``scopes``:
    the certificate's reading of beta^ (see :class:`BackwardTotals`) and the
    smoothed beliefs.  A lone scope whose marginal is gamma itself (an HMM's state)
    is divided in place and returned as betas' buffer (no copy)."""
    T, B, n_I = betas.shape
    N, n_J = T * B, chain.n_J
    flat_b, flat_j = betas.reshape(N, n_I), joint.reshape(N, n_J)
    expand = not chain.expand_is_identity
    nodes = [sc[0] for sc in scopes if len(sc) == 1]  # one product for them all
    others = [sc for sc in scopes if len(sc) > 1]
    in_place = _gamma_in_place(chain, scopes)
    low, top, dot = np.empty(N), np.empty(N), np.empty(N)
    rows = max(1, _CHUNK_ENTRIES // max(n_J, 1))
    out: dict = {}
    # several nodes' marginals as one product: its rows written in place, a chunk at a
    # time (the marginals are its columns)
    stacked = not in_place and chain.stacks(nodes)
    if stacked:  # and a last column: the rows' totals, from the same product
        at = np.cumsum([0, *(chain.cards[v] for v in nodes)]).tolist()
        M = np.empty((N, at[-1] + 1))
    if not in_place:
        for sc in scopes if not stacked else others:
            size = int(np.prod([chain.cards[v] for v in sc], dtype=np.int64))
            out[sc] = np.empty((N, size))
        buf = np.empty((min(rows, N), n_J)) if expand else None
    for s in range(0, N, rows):
        e = min(s + rows, N)
        lb, tp = row_min_positive(flat_b[s:e], top=True)
        low[s:e], top[s:e] = lb, tp
        if expand:  # (mode "clip": the indices are valid; "raise" with out= copies)
            g = np.take(flat_b[s:e], chain.j_to_i, axis=1, out=buf[: e - s], mode="clip")
            g *= flat_j[s:e]
        else:
            g = np.multiply(flat_j[s:e], flat_b[s:e], out=flat_b[s:e])
        if stacked:  # the marginals and the totals in one product, then divided
            chain.marginals(g, nodes, out=M[s:e], total=True)
            d = dot[s:e]
            d[...] = M[s:e, -1]
        else:
            d = np.add.reduce(g, axis=1, out=dot[s:e])
        div = np.maximum(d, _TINY)[:, None]
        if in_place:
            np.divide(g, div, out=g)
            continue
        if stacked:
            np.divide(M[s:e], div, out=M[s:e])
        else:
            for v, m in chain.marginals(g, nodes, divisor=div).items():
                out[(v,)][s:e] = m
        for sc in others:
            np.divide(chain.scope_marginal(g, sc), div, out=out[sc][s:e])
    if in_place:
        out[(nodes[0],)] = betas
    if stacked:
        out.update({(v,): M[:, at[k] : at[k + 1]] for k, v in enumerate(nodes)})
    by_scope = {sc: m.reshape(T, B, -1) for sc, m in out.items()}
    return low.reshape(T, B), top.reshape(T, B), dot.reshape(T, B), by_scope


def _gamma_in_place(chain, scopes) -> bool:
    """Whether :func:`_chain_gamma` returns the betas' buffer as the one marginal asked
    for (a lone scope whose marginal is gamma itself: an HMM's state)."""
    if not chain.expand_is_identity or len(scopes) != 1 or len(scopes[0]) != 1:
        return False
    return chain._group(scopes[0]).identity


def _certified(alpha, log_z, filtered, log_flush, batch, lik_scale) -> ForwardResult:
    """The scaled pass's :class:`ForwardResult` from its step totals log z_t (T, B)
    and charges log delta_t (T, B): r_t = (r_{t-1} + delta_t) / z_t (the module
    docstring), so with C_t = sum_{u <= t} log z_u,
    log r_t = log sum_{s <= t} exp(log delta_s + C_{s-1}) - C_t."""
    with np.errstate(divide="ignore", invalid="ignore"):
        log_c = np.where(batch.valid(), log_z + lik_scale, 0.0)
        C = np.cumsum(np.where(batch.valid(), log_z, 0.0), axis=0)
        before = np.concatenate([np.zeros((1, C.shape[1])), C[:-1]])
        log_error = np.logaddexp.accumulate(log_flush + before, axis=0) - C
    certified = np.isfinite(log_c).all(axis=0) & (log_error[-1] <= _LOG_TOLERANCE)
    return ForwardResult(alpha, log_c, filtered, ~certified, log_flush, log_error)


def _scale_rows(ll: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A likelihood factor from log-likelihoods ll (N, P): (exp(ll - peak) (N, P),
    peak (N,), smallest finite entry (N,)), peak the row's maximum (0 where no entry is
    finite: nothing explains the row) and the smallest 0 where none is finite.  One
    pass a chunk of rows (~1 MB) at a time: the chunk's extremes
    (:func:`dbn._rows.row_extremes`, short rows) and its factor are taken while it is
    in cache (ll read from memory once, not once per reduction)."""
    N, P = ll.shape
    scaled = np.empty((N, P))
    peak, low = np.empty(N), np.empty(N)
    rows = max(1, _CHUNK_ENTRIES // max(P, 1))
    for start in range(0, N, rows):
        part = slice(start, start + rows)
        src = ll[part]
        hi, lo = row_extremes(src)
        hi[~np.isfinite(hi)] = 0.0
        peak[part], low[part] = hi, _min_finite(src, axes=(1,), m=lo)
        out = np.subtract(src, hi[:, None], out=scaled[part])
        np.exp(out, out=out)
    return scaled, peak, low


def _min_finite(a: np.ndarray, axes: tuple, m: np.ndarray | None = None) -> np.ndarray:
    """Smallest finite entry over ``axes`` (0 where there is none): the plain minimum
    (``m`` when the caller has it) where it is finite (no -inf there), the masked one
    over the rest only."""
    m = a.min(axis=axes) if m is None else m
    bad = ~np.isfinite(m)
    if bad.any():
        moved = np.moveaxis(a, axes, tuple(range(a.ndim - len(axes), a.ndim)))
        sub = moved[bad].reshape(int(bad.sum()), -1)
        m[bad] = np.where(np.isfinite(sub), sub, np.inf).min(axis=1)
    return np.where(np.isfinite(m), m, 0.0)


def _log_min_positive(a: np.ndarray, axis: int, with_max: bool = False):
    """log of the smallest positive entry along the last axis (0 where there is none),
    for a >= 0 (no NaN, no -0.0); with ``with_max`` also the largest entry (the same
    pass): :func:`dbn._rows.row_min_positive` (bit patterns, no mask: an HHMM's
    beliefs are mostly zeros, where a masked minimum costs five times as much)."""
    if axis not in (-1, a.ndim - 1):
        raise ValueError("the smallest positive entry is taken along the last axis")
    low, top = row_min_positive(a.reshape(-1, a.shape[-1]), top=with_max)
    with np.errstate(divide="ignore"):
        out = np.log(low)
    out[np.isinf(out)] = 0.0
    out = out.reshape(a.shape[:-1])
    return (out, top.reshape(a.shape[:-1])) if with_max else out


class BackwardTotals(NamedTuple):
    """What a scaled backward pass measured at every step, each (T, B) in logs:
    ``log_z`` its step total z^b_t = alpha^_{t-1} . beta~_{t-1} (beta~ before
    normalisation; the slice-0 total at t = 0), ``log_dot`` alpha^_t . beta^_t,
    ``log_top`` max beta^_t, ``log_flush`` the charge delta of steps whose products
    may underflow (-inf elsewhere).  Messages are normalised to sum 1 (beta^ = 1 at a
    sequence's last frame)."""

    log_z: np.ndarray
    log_dot: np.ndarray
    log_top: np.ndarray
    log_flush: np.ndarray


def _smoothing_uncertain(bw: BackwardTotals, fwd: ForwardResult, batch, lik_scale):
    """Which sequences (B,) a scaled forward-backward pass cannot certify.

    Flushing only loses mass, so the error of every smoothed marginal and of log P(y),
    relative to P(y), is at most eps_f + eps_b, the shares of P(y) of the mass each
    pass flushed (module docstring):

    - forward, at step s: at most delta_s / z^f_s in L1 against alpha^_s, whose share
      is its product with the true beta_s <= max beta^_s + Q_s, over
      P(y) >= alpha^_s . beta^_s;
    - backward, at step s: at most delta_s / zb_s per entry against beta^_{s-1}
      (zb_s = z^b_s / alpha^_{s-1} . beta^_{s-1}), whose share is at most
      (1 + r_{s-1}) delta_s / z^b_s with r the forward's L1 bound;
    - Q_t bounds max |beta_t - beta^_t| as r_t does for alpha (the backward step
      never increases the max norm): Q_{t-1} = (Q_t + delta_t) / zb_t.

    Each pass's own error may be large where the other's is (one hypothesis flushed in
    both directions), which the cross terms r and Q carry.  Also required: log P(y)
    through every step agrees with the forward's to ``_CHECK_TOLERANCE`` nats."""
    valid = batch.valid()
    T, B = valid.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        log_zf = fwd.log_c - lik_scale
        d = np.where(valid, bw.log_z + lik_scale - fwd.log_c - bw.log_dot, 0.0)
        worst = np.abs(np.cumsum(d[::-1], axis=0)[::-1]).max(axis=0)
        # Q by a reversed scan: log Q_{t-1} = log sum_{s>=t} delta_s e^{D_{s+1}} - D_t,
        # D_t = sum_{u>=t} log zb_u
        log_zb = np.zeros((T, B))
        log_zb[1:] = np.where(valid[1:], bw.log_z[1:] - bw.log_dot[:-1], 0.0)
        D = np.concatenate([np.cumsum(log_zb[::-1], axis=0)[::-1], np.zeros((1, B))])
        terms = bw.log_flush[1:] + D[2:]
        acc = np.logaddexp.accumulate(terms[::-1], axis=0)[::-1]
        log_Q = np.full((T, B), -np.inf)
        log_Q[:-1] = acc - D[1:-1]
        eps_f = fwd.log_flush - log_zf - bw.log_dot + np.logaddexp(bw.log_top, log_Q)
        r_before = np.concatenate([np.full((1, B), -np.inf), fwd.log_error[:-1]])
        eps_b = bw.log_flush - bw.log_z + np.logaddexp(0.0, r_before)
        log_bound = np.logaddexp.reduce(
            np.where(valid, np.logaddexp(eps_f, eps_b), -np.inf), axis=0
        )
    certified = (worst <= _CHECK_TOLERANCE) & (log_bound <= _LOG_TOLERANCE)
    return ~certified


def _exp_of(log_belief):
    """A belief function returning probabilities from one returning logs."""
    return lambda variables: np.exp(log_belief(variables))


def marginal_of_log(log_table: np.ndarray, interface: Sequence[str], node: str) -> np.ndarray:
    """Normalised log marginal of ``node`` from a (B, *I) log table over the interface."""
    from .junction_tree import _logsumexp

    axis = 1 + list(interface).index(node)
    other = tuple(a for a in range(1, log_table.ndim) if a != axis)
    m = _logsumexp(log_table, other)
    total = _logsumexp(m, (1,))
    return m - np.where(np.isfinite(total), total, 0.0)[:, None]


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

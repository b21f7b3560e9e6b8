"""Dynamic Bayesian networks (2TBN): a prior slice and a transition slice.

Each node lists its parents in the same slice (``parents``) and in the previous slice
(``previous``).  CPD tables are ordered previous-slice parents first, then same-slice
parents.  The transition CPDs are tied over slices t >= 1; a node with previous-slice
parents has its own slice-0 CPD (``initial``, over its same-slice parents only); a node
without them uses its CPD in every slice, slice 0 included.  Inference is the batched
interface algorithm of :mod:`dbn.interface`.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import networkx as nx
import numpy as np

from ._base import NetworkBase
from ._frames import SequenceInput
from .cpds import CPD
from .errors import EvidenceError, ParameterError, SpecError
from .interface import InterfaceEngine, encode_batch
from .variables import Variable

__all__ = ["DynamicBayesianNetwork", "OnlineFilter"]


class StatsKey(NamedTuple):
    """The key of one CPD's expected statistics in an E-step's dict: ``part`` 0 for
    the slice-0 CPD (``initial_cpds``), 1 for the transition CPD (``cpds``)."""

    part: int
    node: str


class DynamicBayesianNetwork(NetworkBase):
    """A two-slice temporal Bayesian network.

    Parameters
    ----------
    variables : sequence of Variable
    parents : mapping node -> list of same-slice parents
    previous : mapping node -> list of previous-slice parents
    cpds : mapping node -> CPD or None
        Transition CPDs (slices t >= 1; every slice for nodes without previous parents).
        Parents ordered ``previous`` first, then ``parents``.
    initial_cpds : mapping node -> CPD or None
        Slice-0 CPDs of nodes with previous-slice parents (over ``parents`` only).
    """

    kind = "dbn"

    def __init__(
        self,
        variables: Sequence[Variable],
        parents: Mapping[str, Sequence[str]],
        previous: Mapping[str, Sequence[str]],
        cpds: Mapping[str, CPD | None],
        initial_cpds: Mapping[str, CPD | None] | None = None,
        name: str | None = None,
        spec_extra: Mapping | None = None,
    ):
        self._set_nodes(variables, parents, name, spec_extra, extra_parents=previous)
        self.previous = {n: tuple(previous.get(n, ())) for n in self.variables}
        graph = nx.DiGraph()
        graph.add_nodes_from(self.variables)
        graph.add_edges_from((p, n) for n in self.variables for p in self.parents[n])
        if not nx.is_directed_acyclic_graph(graph):
            cycle = nx.find_cycle(graph)
            raise ParameterError(
                "the slice graph has a cycle: " + " -> ".join([a for a, _ in cycle] + [cycle[0][0]])
            )
        self.order = list(nx.lexicographical_topological_sort(graph))
        has_next_child = {p for n in self.variables for p in self.previous[n]}
        self.interface = [n for n in self.order if n in has_next_child]
        for n, var in self.variables.items():
            if not var.discrete and (
                n in has_next_child or any(n in self.parents[c] for c in self.variables)
            ):
                raise ParameterError(
                    f"continuous node '{n}' has children; continuous nodes must be leaves"
                )
        initial_cpds = dict(initial_cpds or {})
        for n in self.variables:
            if not self.previous[n] and initial_cpds.get(n) is not None:
                raise ParameterError(
                    f"'{n}' has no previous-slice parents; its cpd serves slice 0 too, so it takes no 'initial'"
                )
        self.cpds = {n: self._check(n, cpds.get(n), 1) for n in self.variables}
        self.initial_cpds = {
            n: self._check(n, initial_cpds.get(n), 0) for n in self.variables if self.previous[n]
        }
        self._engine = None
        self._path = "auto"
        #: emission weights (tempering) of continuous nodes: their log-likelihoods are
        #: multiplied by the weight in inference (not in sampling nor in the M-step)
        self.weights: dict[str, float] = {}

    # -------------------------------------------------------------- structure
    def family_parents(self, node: str, part: int) -> tuple[str, ...]:
        """Parent node names of ``node``'s CPD in slice 0 (part 0) or t >= 1 (part 1).

        Parameters
        ----------
        node : str
        part : {0, 1}
            0 for slice 0, 1 for the slices t >= 1.

        Returns
        -------
        tuple of str
            In the CPD's table order: previous-slice parents first (part 1 only), then
            same-slice parents.
        """
        if part == 0 or not self.previous[node]:
            return self.parents[node]
        return self.previous[node] + self.parents[node]

    def _check(self, node: str, cpd: CPD | None, part: int) -> CPD | None:
        pa = (
            self.family_parents(node, part)
            if (part == 1 or self.previous[node])
            else self.parents[node]
        )
        return self._check_family(node, cpd, pa, "initial" if part == 0 else "cpd")

    def with_cpds(
        self,
        cpds: Mapping[str, CPD] | None = None,
        initial_cpds: Mapping[str, CPD] | None = None,
    ) -> DynamicBayesianNetwork:
        """A new network with some CPDs replaced; this one is unchanged.

        The structure, the other CPDs (immutable values) and the emission weights are
        shared or copied; the new network builds its own inference engine.

        Parameters
        ----------
        cpds, initial_cpds : mapping of str -> CPD, optional
            Replacements of transition CPDs and of slice-0 CPDs, checked as the
            constructor checks them.

        Returns
        -------
        DynamicBayesianNetwork

        Raises
        ------
        ParameterError
            An unknown node, or a CPD whose parents or states do not fit the node.
        """
        new = copy.copy(self)
        for given, part in ((cpds or {}, 1), (initial_cpds or {}, 0)):
            unknown = [n for n in given if n not in (self.cpds if part else self.initial_cpds)]
            if unknown:
                which = "node" if part else "node with an initial CPD"
                raise ParameterError(f"with_cpds: no {which} '{unknown[0]}'")
        new.cpds = {**self.cpds, **{n: self._check(n, c, 1) for n, c in (cpds or {}).items()}}
        new.initial_cpds = {
            **self.initial_cpds,
            **{n: self._check(n, c, 0) for n, c in (initial_cpds or {}).items()},
        }
        new.weights = dict(self.weights)
        new._engine = None  # an engine may hold what it derived from the old CPDs
        return new

    def cpd_at(self, node: str, part: int) -> CPD:
        """The CPD used in slice 0 (part 0) or slices t >= 1 (part 1).

        Parameters
        ----------
        node, part
            As in :meth:`family_parents`.

        Returns
        -------
        CPD
            The ``initial`` CPD for part 0 of a node with previous-slice parents, else
            the transition CPD.

        Raises
        ------
        ParameterError
            If that CPD has no parameters yet (the spec left it to :meth:`fit`).
        """
        if part == 0 and self.previous[node]:
            cpd = self.initial_cpds[node]
        else:
            cpd = self.cpds[node]
        if cpd is None:
            raise ParameterError(
                f"node '{node}' has no {'initial ' if part == 0 and self.previous[node] else ''}"
                "parameters; give them in the spec or call fit()"
            )
        return cpd

    def stats_slice(self, node: str, part: int) -> int:
        """Which CPD slice-``part`` statistics of ``node`` belong to (0: its initial CPD).

        Parameters
        ----------
        node : str
        part : {0, 1}
            The slice the statistics were gathered in, as in :meth:`family_parents`.

        Returns
        -------
        int
            0 for part 0 of a node with previous-slice parents, else 1 (the tied
            transition CPD, which nodes without previous parents use in slice 0 too).
        """
        return 0 if part == 0 and self.previous[node] else 1

    @property
    def engine(self) -> InterfaceEngine:
        if self._engine is None:
            self._engine = InterfaceEngine(self, path=self._path)
        return self._engine

    @property
    def inference_path(self) -> str:
        """How each time step is computed: ``"auto"`` (default: the flattened chain when
        the slice's discrete configurations are few, else the junction trees),
        ``"chain"`` or ``"tree"``.  Every path gives the same numbers; tests run both."""
        return self._path

    @inference_path.setter
    def inference_path(self, path: str) -> None:
        if path not in ("auto", "chain", "tree"):
            raise ParameterError(f"inference_path must be 'auto', 'chain' or 'tree' (got {path!r})")
        self._path, self._engine = path, None

    @property
    def hidden_nodes(self) -> list[str]:
        return [n for n in self.order if self.variables[n].discrete]

    # -------------------------------------------------------------- specs
    @classmethod
    def from_spec(cls, spec: Mapping, source: str | None = None) -> DynamicBayesianNetwork:
        """Build from a ``kind: dbn`` spec dict (DESIGN.md's minimum spec format).

        Parameters
        ----------
        spec : mapping
            The parsed spec; nodes may give ``previous`` parents, an ``initial`` CPD
            (required with ``previous``) and a continuous node's emission ``weight``.
        source : str, optional
            As in :meth:`BayesianNetwork.from_spec`.

        Returns
        -------
        DynamicBayesianNetwork

        Raises
        ------
        SpecError
            At the YAML path of the first problem (e.g. ``nodes.x.initial`` missing).
        """
        from .spec import build_cpd, parse_nodes

        decls = parse_nodes(spec, dynamic=True, source=source)
        cpds, initial = {}, {}
        for n, d in decls.items():
            pa_all = d.previous + d.parents
            cards = [decls[p].var.card for p in pa_all]
            cpds[n] = build_cpd(d, pa_all, cards, d.cpd, f"nodes.{n}.cpd", source)
            if d.previous:
                cards0 = [decls[p].var.card for p in d.parents]
                initial[n] = build_cpd(
                    d, d.parents, cards0, d.initial, f"nodes.{n}.initial", source
                )
                if d.initial is None and d.cpd is not None:
                    raise SpecError(
                        f"nodes.{n}.initial",
                        "missing: a node with previous-slice parents needs a slice-0 CPD over "
                        f"its same-slice parents {d.parents}",
                        source,
                    )
            elif d.initial is not None:
                raise SpecError(
                    f"nodes.{n}.initial",
                    "only nodes with previous-slice parents take 'initial' (the cpd serves slice 0)",
                    source,
                )
        model = cls._from_parts(
            lambda: cls(
                [d.var for d in decls.values()],
                {n: d.parents for n, d in decls.items()},
                {n: d.previous for n, d in decls.items()},
                cpds,
                initial,
                name=spec.get("name"),
                spec_extra=cls._extra_keys(spec),
            ),
            decls,
            source,
        )
        for n, d in decls.items():
            if "weight" in d.extra:
                w = d.extra["weight"]
                if isinstance(w, bool) or not isinstance(w, (int, float)) or not w > 0:
                    raise SpecError(f"nodes.{n}.weight", f"must be a number > 0, got {w!r}", source)
                if d.var.discrete:
                    raise SpecError(
                        f"nodes.{n}.weight",
                        "emission weights apply to continuous (gaussian, gmm) nodes",
                        source,
                    )
                model.weights[n] = float(w)
        return model

    def _node_specs(self) -> dict:
        """The ``nodes`` of :meth:`to_spec` (emission weights and initial CPDs
        included)."""
        from .spec import node_spec

        nodes = {}
        for n in self.order:
            extra = dict(self._decls[n].extra) if self._decls else {}
            if n in self.weights:
                extra["weight"] = self.weights[n]
            nodes[n] = node_spec(
                self.variables[n],
                self.parents[n],
                extra,
                self.cpds[n],
                self.previous[n],
                self.initial_cpds.get(n) if self.previous[n] else None,
            )
        return nodes

    # -------------------------------------------------------------- batches
    @staticmethod
    def _as_batch(sequences) -> tuple[list, bool]:
        if isinstance(sequences, Mapping):
            return [sequences], True
        if isinstance(sequences, (str, bytes)) or not isinstance(sequences, Sequence):
            raise EvidenceError("expected a sequence {node: array} or a list of sequences")
        return list(sequences), False

    def _unsort(self, batch, arrays: Mapping[str, np.ndarray], single: bool):
        out = [dict() for _ in range(batch.B)]
        for k, i in enumerate(batch.order):
            L = int(batch.lengths[k])
            for node, arr in arrays.items():
                out[i][node] = arr[:L, k]
        return out[0] if single else out

    # -------------------------------------------------------------- inference
    def log_probability(self, sequences) -> np.ndarray | float:
        """log P(y_{1:T}) per sequence: an array (n,) for a batch, a float for one.

        ``sequences`` may also be pandas DataFrames (see :mod:`dbn._frames`), here and in
        every method below that takes sequences.

        Parameters
        ----------
        sequences : dict {node: array over T frames} or list of such dicts
            One sequence or a batch of n (lengths may differ).  A discrete node's
            array (T,) holds state names or indices (None or -1 unobserved), a
            continuous node's (T, dim) floats (NaN unobserved); a node left out is
            unobserved in every frame.

        Returns
        -------
        float or ndarray, shape (n,)

        Raises
        ------
        EvidenceError
            For an unknown node, a bad value, or arrays of different lengths in one
            sequence (the message names the sequence).
        ParameterError
            If a CPD has no parameters yet.
        ZeroProbabilityError
            If a frame's evidence has probability zero (naming sequence and frame).
        """
        seqs, single = self._as_batch(SequenceInput.of(self.variables, sequences).sequences)
        batch = encode_batch(self, seqs)
        ll = np.empty(batch.B)
        ll[batch.order] = self.engine.forward(batch).log_c.sum(axis=0)
        return float(ll[0]) if single else ll

    def filter(self, sequences, as_frame: bool = False):
        """Filtered marginals P(X_t | y_{1:t}) of every discrete node: {node: (T, card)}
        (with ``as_frame``, a DataFrame with one column per (node, state)).

        Parameters
        ----------
        sequences
            As in :meth:`log_probability`.
        as_frame : bool
            Return a DataFrame.

        Returns
        -------
        dict str -> ndarray, shape (T, card)
            For one sequence; a list of such dicts for a batch (each of its own T).

        Raises
        ------
        EvidenceError, ParameterError, ZeroProbabilityError
            As in :meth:`log_probability`.
        """
        data = SequenceInput.of(self.variables, sequences)
        seqs, single = self._as_batch(data.sequences)
        batch = encode_batch(self, seqs)
        filtered = self.engine.forward(batch, beliefs=self.hidden_nodes).filtered
        return data.beliefs(self.variables, self._unsort(batch, filtered, single), as_frame)

    def predict_proba(self, sequences, as_frame: bool = False):
        """Smoothed marginals P(X_t | y_{1:T}) of every discrete node: {node: (T, card)}
        (with ``as_frame``, a DataFrame with one column per (node, state)).

        Parameters
        ----------
        sequences, as_frame
            As in :meth:`filter`.

        Returns
        -------
        dict str -> ndarray, shape (T, card), or a list of such dicts
            As :meth:`filter`'s, smoothed on the whole sequence (raising as it does).
        """
        data = SequenceInput.of(self.variables, sequences)
        seqs, single = self._as_batch(data.sequences)
        batch = encode_batch(self, seqs)
        smoothed = self.engine.smooth(batch, beliefs=self.hidden_nodes).smoothed
        return data.beliefs(self.variables, self._unsort(batch, smoothed, single), as_frame)

    def predict(self, sequences, names: bool = False, as_frame: bool = False):
        """Marginal MAP state per frame of every discrete node: {node: (T,) int}.

        ``names=True`` gives state names instead of indices; ``as_frame=True`` a
        DataFrame, one column per node (see :mod:`dbn._frames`).

        Parameters
        ----------
        sequences
            As in :meth:`log_probability`.
        names, as_frame : bool

        Returns
        -------
        dict str -> ndarray, shape (T,)
            The argmax of :meth:`predict_proba` per frame, for one sequence; a list of
            such dicts for a batch.

        Raises
        ------
        EvidenceError, ParameterError, ZeroProbabilityError
            As in :meth:`log_probability`.
        """
        data = SequenceInput.of(self.variables, sequences)
        proba = self.predict_proba(data.sequences)
        if isinstance(proba, dict):
            out = {k: v.argmax(axis=1) for k, v in proba.items()}
        else:
            out = [{k: v.argmax(axis=1) for k, v in p.items()} for p in proba]
        return data.paths(self.variables, out, names, as_frame)

    def viterbi(
        self,
        sequences,
        return_log_probability: bool = False,
        names: bool = False,
        as_frame: bool = False,
    ):
        """The most probable joint path of all discrete nodes: {node: (T,) int}.

        With ``return_log_probability`` also log P(path, y) per sequence; ``names`` and
        ``as_frame`` as in :meth:`predict`.

        Parameters
        ----------
        sequences
            As in :meth:`log_probability`.
        return_log_probability, names, as_frame : bool

        Returns
        -------
        dict str -> ndarray, shape (T,), or a list of such dicts
            The path; with ``return_log_probability`` the pair ``(path, log_p)``,
            ``log_p`` a float or an ndarray (n,).

        Raises
        ------
        EvidenceError, ParameterError, ZeroProbabilityError
            As in :meth:`log_probability`.
        """
        data = SequenceInput.of(self.variables, sequences)
        seqs, single = self._as_batch(data.sequences)
        batch = encode_batch(self, seqs)
        path, log_p = self.engine.viterbi(batch)
        out = data.paths(self.variables, self._unsort(batch, path, single), names, as_frame)
        if return_log_probability:
            lp = np.empty(batch.B)
            lp[batch.order] = log_p
            return out, (float(lp[0]) if single else lp)
        return out

    def online(self, lag: int = 0) -> OnlineFilter:
        """A streaming filter: ``step(frame) -> {node: (card,)}`` in O(1) memory; with
        ``lag=L`` frames the fixed-lag smoothed beliefs about frame t - L (None for the
        first L frames; :meth:`OnlineFilter.flush` gives the last L at the end) in O(L)
        memory and O(L) work per frame (see :class:`OnlineFilter`).

        Parameters
        ----------
        lag : int
            L >= 0, the frames of look-ahead.

        Returns
        -------
        OnlineFilter

        Raises
        ------
        ParameterError
            If ``lag`` is not an integer >= 0.
        """
        return OnlineFilter(self, lag)

    # -------------------------------------------------------------- sampling
    def sample(self, n: int, length: int | Sequence[int], seed: int | None = None) -> list[dict]:
        """Draw ``n`` sequences (ancestral sampling, vectorised over the sequences).

        Parameters
        ----------
        n : int
            Number of sequences, >= 1.
        length : int or sequence of n ints
            Frames of every sequence, or of each, >= 1.
        seed : int, optional
            Seed of the ``numpy.random.default_rng`` drawing them.

        Returns
        -------
        list of n dicts str -> ndarray, shape (T,) or (T, dim)
            State indices of each discrete node, values of each continuous one.

        Raises
        ------
        ParameterError
            For a bad ``n`` or ``length``, or a CPD without parameters.
        """
        if isinstance(length, (int, np.integer)):
            lengths = np.full(n, int(length))
        else:
            lengths = np.asarray(length, dtype=int)
            if len(lengths) != n:
                raise ParameterError(f"length must be an int or {n} lengths (got {len(lengths)})")
        if n < 1 or np.any(lengths < 1):
            raise ParameterError("sample needs n >= 1 and lengths >= 1")
        rng = np.random.default_rng(seed)
        T = int(lengths.max())
        draws: dict[str, list] = {v: [] for v in self.variables}
        prev: dict[str, np.ndarray] = {}
        for t in range(T):
            now: dict[str, np.ndarray] = {}
            for node in self.order:
                part = 0 if t == 0 else 1
                cpd = self.cpd_at(node, part)
                pa = self.family_parents(node, part)
                cols = [
                    prev[p] if (part == 1 and i < len(self.previous[node])) else now[p]
                    for i, p in enumerate(pa)
                ]
                now[node] = cpd.sample_given(cols, n, rng)
                draws[node].append(now[node])
            prev = now
        out = []
        for i in range(n):
            L = int(lengths[i])
            out.append({v: np.asarray([d[i] for d in draws[v][:L]]) for v in self.variables})
        return out

    # -------------------------------------------------------------- learning
    def fit(
        self,
        sequences,
        max_iter: int = 100,
        tol: float = 1e-6,
        seed: int | None = None,
        n_jobs: int = 1,
        executor=None,
        progress: bool = False,
        restarts: int = 1,
    ) -> DynamicBayesianNetwork:
        """EM over many sequences (partial evidence on any node in any frame).

        Parameters
        ----------
        sequences : list of {node: array over frames}
            Or a pandas DataFrame (a ``sequence`` column splitting it), a list of
            DataFrames, or a ``DataFrame.groupby(...)`` (see :mod:`dbn._frames`).
        max_iter, tol : EM budget and relative tolerance on the log-likelihood gain.
        seed : seeds the initialisation of CPDs the spec left without parameters.
        n_jobs : local processes for the E-step (-1: all cores).
        executor : any ``concurrent.futures.Executor`` (e.g. Dask's
            ``client.get_executor()``); the E-step is mapped over it.
        progress : show a progress bar with the log-likelihood.
        restarts : number of random initialisations (best final likelihood kept) when
            some CPDs start without parameters.

        Sets ``history_``: log-likelihood of the data before each M-step, then under the
        final parameters.

        Returns
        -------
        DynamicBayesianNetwork
            ``self``, with the final (best restart's) CPDs.

        Raises
        ------
        EvidenceError
            As in :meth:`log_probability`.
        ParameterError
            For a bad ``max_iter``, ``tol`` or ``n_jobs``.
        ZeroProbabilityError
            If a sequence has probability zero under the current parameters.
        """
        seqs, _ = self._as_batch(SequenceInput.of(self.variables, sequences).sequences)
        batch = encode_batch(self, seqs)  # validates once
        chunks = [seqs[i] for i in range(len(seqs))]
        uninitialised = [n for n in self.variables if self.cpds[n] is None] + [
            n for n, c in self.initial_cpds.items() if c is None
        ]
        rng = np.random.default_rng(seed)
        valid = batch.valid()
        complete = all(
            node in batch.codes and np.all(batch.codes[node][valid] >= 0)
            for node in self.hidden_nodes
        ) and not any(c is not None and c.has_latent for c in self.cpds.values())
        best = None
        for _ in range(max(1, restarts if uninitialised else 1)):
            start = (dict(self.cpds), dict(self.initial_cpds))
            if uninitialised:
                self._initialise(batch, rng)
            monitor = self._run_em(chunks, complete, max_iter, tol, n_jobs, executor, progress)
            if best is None or monitor.history[-1] > best[0]:
                best = (
                    monitor.history[-1],
                    dict(self.cpds),
                    dict(self.initial_cpds),
                    monitor.history,
                )
            self.cpds, self.initial_cpds = start
        _, self.cpds, self.initial_cpds, self.history_ = best
        return self

    def _all_cpds(self):
        return (*self.cpds.values(), *self.initial_cpds.values())

    def _initialise(self, batch, rng) -> None:
        from .spec import initial_cpd

        for part, store in ((1, self.cpds), (0, self.initial_cpds)):
            for node in list(store):
                if store[node] is not None:
                    continue
                decl = self._decl(node)
                pa = self.family_parents(node, part)
                cards = [self.variables[p].card for p in pa]
                values = None
                if not self.variables[node].discrete and node in batch.values:
                    v = batch.values[node].reshape(-1, self.variables[node].dim)
                    v = v[~np.all(np.isnan(v), axis=1)]
                    values = v if len(v) else None
                store[node] = initial_cpd(decl, list(pa), cards, rng, values)

    def _e_step(self, sequences) -> tuple[dict, float]:
        """Expected sufficient statistics of every CPD over a list of sequences."""
        batch = encode_batch(self, sequences)
        result = self.engine.smooth(batch, stats=True)
        counts, posteriors = result.counts, result.posteriors
        stats: dict = {}
        for node in self.variables:
            for part in (0, 1):
                cpd = self.initial_cpds.get(node) if part == 0 else self.cpds[node]
                if cpd is None or (part == 0 and not self.previous[node]):
                    continue
                stats[StatsKey(part, node)] = cpd.init_stats()
        valid = batch.valid()
        for node in self.variables:
            var = self.variables[node]
            if var.discrete:
                for part in (0, 1):
                    if (node, part) in counts:
                        key = StatsKey(part, node)
                        stats[key] = self.cpd_at(node, part).accumulate(
                            stats[key], counts[(node, part)]
                        )
            elif node in posteriors:
                post = posteriors[node]
                vals = batch.values[node]
                for part in (0, 1):
                    mask = valid.copy()
                    if self.previous[node]:
                        if part == 0:
                            mask[1:] = False
                        else:
                            mask[0] = False
                    elif part == 0:
                        continue
                    mask &= ~np.all(np.isnan(vals), axis=2)
                    if mask.any():
                        key = StatsKey(self.stats_slice(node, part), node)
                        cpd = self.cpd_at(node, part)
                        stats[key] = cpd.accumulate(stats[key], post[mask], vals[mask])
        return stats, float(result.log_lik.sum())

    def _m_step(self, stats) -> None:
        self.cpds = {
            n: (c.maximize(stats[StatsKey(1, n)]) if c is not None else None)
            for n, c in self.cpds.items()
        }
        self.initial_cpds = {
            n: (c.maximize(stats[StatsKey(0, n)]) if c is not None else None)
            for n, c in self.initial_cpds.items()
        }

    def __repr__(self) -> str:
        return f"DynamicBayesianNetwork({len(self.variables)} nodes per slice, interface {self.interface})"


class OnlineFilter:
    """Streaming filtering and fixed-lag smoothing: one frame at a time.

    ``step(frame)`` takes ``{node: value}`` for the current frame t (missing nodes
    unobserved); ``log_likelihood`` accumulates log P(y_{1:t}).

    With ``lag=0`` it returns P(X_t | y_{1:t}) for every discrete node, equal to
    :meth:`DynamicBayesianNetwork.filter`, in O(1) memory.

    With ``lag=L > 0`` it returns P(X_{t-L} | y_{1:t}) (frames counted from 0): the
    beliefs about the frame L frames back, given every frame so far, equal to
    :meth:`DynamicBayesianNetwork.predict_proba` of the prefix y_{0:t} at frame t - L.
    For the first L frames (t < L) there is no such frame yet and ``step`` returns
    None.  :meth:`flush` returns the beliefs of the frames not yet returned (the last
    L, or all of them for a stream shorter than L + 1 frames), smoothed on everything
    seen: at the end of a stream, the smoothed beliefs of its last L frames.

    Each frame is one call of the engine's public online step
    (:meth:`~dbn.interface.InterfaceEngine.stepper`): on the chain path a banded
    product over the reachable joint states with every diagonal Gaussian-family
    likelihood evaluated in one batch, otherwise a log-domain calibration of the
    1.5-slice junction tree.  Memory is O(L), independent of the stream's length: a
    window of the last L + 1 frames' steps (each frame's factors and the normalised
    log alpha carried into it).  Each step runs a backward pass over the window
    (Murphy 2002, sec. 3.4, restricted to the window): beta over the newest frame's
    interface is 1, each earlier frame's beta the message back through the later
    frame (the chain's transition, or the tree's Shafer-Shenoy message towards its
    alpha factor), and the oldest frame's alpha and beta give its smoothed beliefs.
    O(L) steps per frame, all in the log domain like the filter (so no underflow
    certificate is needed, see :mod:`dbn.interface`).  The CPDs are read when the
    stream starts (:meth:`reset`).

    Parameters
    ----------
    dbn : DynamicBayesianNetwork
        Its inference engine (and so its CPDs and emission weights) serves the stream.
    lag : int
        L >= 0, as above.

    Raises
    ------
    ParameterError
        If ``lag`` is not an integer >= 0.
    """

    def __init__(self, dbn: DynamicBayesianNetwork, lag: int = 0):
        if isinstance(lag, bool) or not isinstance(lag, int | np.integer) or lag < 0:
            raise ParameterError(f"lag: expected a number of frames >= 0, got {lag!r}")
        self.dbn = dbn
        self.engine = dbn.engine
        self.lag = int(lag)
        self.reset()

    def reset(self) -> None:
        """Start a new stream (with the network's CPDs as they are now)."""
        self.t = 0
        self.log_alpha = None
        self._last = None
        self.log_likelihood = 0.0
        #: the engine's online step (the chain's or the junction trees')
        self._stepper = self.engine.stepper(self.lag)
        #: the last lag + 1 frames' steps (oldest first, dbn.interface.StreamStep)
        self._window: deque = deque(maxlen=self.lag + 1)

    @property
    def window(self) -> int:
        """Number of frames held (at most lag + 1; 0 with ``lag=0``)."""
        return len(self._window)

    def step(self, frame: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
        """Absorb one frame; returns the beliefs {node: (card,)} about frame
        t - lag (None while t < lag).

        Parameters
        ----------
        frame : dict {node: value}
            The frame's evidence: a state name or index of a discrete node, an array
            (dim,) of a continuous one; nodes left out are unobserved.

        Returns
        -------
        dict str -> ndarray, shape (card,), or None
            Every discrete node's beliefs; None for the first ``lag`` frames.

        Raises
        ------
        EvidenceError
            For an unknown node or a bad value.
        ZeroProbabilityError
            If the frame's evidence is impossible given the stream so far.
        """
        step = self._stepper.forward(frame, self.t, self.log_alpha)
        self.log_alpha = step.log_alpha
        self.log_likelihood += step.log_c
        self._last = step  # the newest frame's step (for predict(0))
        self.t += 1
        if self.lag == 0:
            return self._stepper.filtered(step)
        self._window.append(step)
        if self.t <= self.lag:
            return None
        return self._stepper.smoothed(self._window, 0, 1)[0]

    def predict(self, ahead: int = 1) -> dict[str, np.ndarray]:
        """The beliefs {node: (card,)} about frame t - 1 + ``ahead`` given the frames
        absorbed so far (t of them): P(X_{t-1+k} | y_{0:t-1}) =
        sum_x P(X_{t-1} = x | y_{0:t-1}) P(X_{t-1+k} | X_{t-1} = x), ``ahead`` = k
        steps of the transition without evidence (Murphy 2002, sec. 3.1: prediction
        is filtering with the future frames unobserved), whatever the lag.  Before any
        frame (t = 0) it is the prior of frame k - 1.  The stream is not changed.

        Parameters
        ----------
        ahead : int
            k >= 0 (k = 0: the filtered belief of the newest frame, needs t >= 1;
            at t = 0, k >= 1).

        Returns
        -------
        dict str -> ndarray, shape (card,)
            Every discrete hidden node's beliefs.

        Raises
        ------
        ParameterError
            If ``ahead`` is not an integer >= 0, or 0 before any frame.
        """
        if (
            isinstance(ahead, bool)
            or not isinstance(ahead, int | np.integer)
            or ahead < 0
            or (ahead == 0 and self.t == 0)
        ):
            least = 1 if self.t == 0 else 0
            raise ParameterError(
                f"ahead: expected a number of frames >= {least} after {self.t} frames, "
                f"got {ahead!r}"
            )
        if ahead == 0:
            return self._stepper.filtered(self._last)
        return self._stepper.predict(self.log_alpha, self.t, int(ahead))

    def flush(self) -> list[dict[str, np.ndarray]]:
        """The beliefs {node: (card,)} of the frames ``step`` has not returned yet
        (frames max(0, t - lag) .. t - 1 after t frames), oldest first, each smoothed
        on every frame seen: the smoothed beliefs of the stream's last ``lag`` frames.
        Empty with ``lag=0``.  The stream may go on afterwards.

        Returns
        -------
        list of dicts str -> ndarray, shape (card,)
            min(t, lag) of them.
        """
        if not self._window:
            return []
        first = max(0, len(self._window) - self.lag)
        return self._stepper.smoothed(self._window, first, len(self._window) - first)

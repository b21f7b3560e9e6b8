"""Static Bayesian networks with exact junction-tree inference and EM.

Discrete nodes are variables of the junction tree; continuous nodes (Gaussian, GMM)
must be leaves with discrete parents, and enter inference as likelihood factors over
their parents (``CPD.factor(values)``), so a missing observation contributes 1.
Every query is computed for a whole batch of records at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import networkx as nx
import numpy as np

from ._base import NetworkBase
from ._frames import StaticInput
from ._layout import FamilyLayout, indicator, layout_families, scaled_likelihood
from .cpds import CPD
from .errors import EvidenceError, ParameterError, ZeroProbabilityError
from .junction_tree import JunctionTree
from .variables import Variable, check_names, encode_column

__all__ = ["BayesianNetwork", "FamilyLayout"]


class BayesianNetwork(NetworkBase):
    """A static Bayesian network of discrete and continuous (leaf) nodes.

    Parameters
    ----------
    variables : sequence of Variable
    parents : mapping str -> sequence of str
        Parents of each node, in CPD table order.
    cpds : mapping str -> CPD or None
        One CPD per node; None marks a node to be initialised by :meth:`fit`.
    name : str, optional

    Raises
    ------
    ParameterError
        If the graph has a cycle, a parent is unknown or continuous, a continuous node
        has children, or a CPD does not fit its node (parents, cardinalities).
    """

    kind = "bayesian_network"

    def __init__(
        self,
        variables: Sequence[Variable],
        parents: Mapping[str, Sequence[str]],
        cpds: Mapping[str, CPD | None],
        name: str | None = None,
        spec_extra: Mapping | None = None,
    ):
        self._set_nodes(variables, parents, name, spec_extra)
        self.graph = nx.DiGraph()
        self.graph.add_nodes_from(self.variables)
        self.graph.add_edges_from((p, n) for n, pa in self.parents.items() for p in pa)
        if not nx.is_directed_acyclic_graph(self.graph):
            cycle = nx.find_cycle(self.graph)
            raise ParameterError(
                "the graph has a cycle: " + " -> ".join([a for a, _ in cycle] + [cycle[0][0]])
            )
        self.order = list(nx.lexicographical_topological_sort(self.graph))
        self.cpds: dict[str, CPD | None] = {}
        for n in self.variables:
            self.cpds[n] = self._check_cpd(n, cpds.get(n))
        self._compile()

    # -------------------------------------------------------------- construction
    def _check_cpd(self, node: str, cpd: CPD | None) -> CPD | None:
        cpd = self._check_family(node, cpd, self.parents[node], "CPD")
        var = self.variables[node]
        if cpd is not None and not var.discrete and getattr(cpd, "dim", var.dim) != var.dim:
            raise ParameterError(f"CPD of '{node}' has dimension {cpd.dim}, the node {var.dim}")
        return cpd

    def _compile(self) -> None:
        discrete = [n for n in self.order if self.variables[n].discrete]
        for n in self.order:
            if not self.variables[n].discrete and any(True for _ in self.graph.successors(n)):
                raise ParameterError(
                    f"continuous node '{n}' has children; continuous nodes must be leaves"
                )
        self.layout = layout_families(
            [(n, self.parents[n], self.variables[n].discrete) for n in self.order]
        )
        cards = {n: self.variables[n].card for n in discrete}
        self.tree = JunctionTree(cards, self.layout.scopes, self.layout.batched) if cards else None

    @classmethod
    def from_spec(cls, spec: Mapping, source: str | None = None) -> BayesianNetwork:
        """Build from a ``kind: bayesian_network`` spec dict (see DESIGN.md, Specs).

        Parameters
        ----------
        spec : mapping
            The parsed spec: ``kind``, ``nodes`` and optional ``name``; other keys are
            kept and written back by :meth:`to_spec`.
        source : str, optional
            The file it was read from, named in errors.

        Returns
        -------
        BayesianNetwork

        Raises
        ------
        SpecError
            At the YAML path of the first problem (a node, its parents, its CPD).
        """
        from .spec import build_cpd, parse_nodes

        decls = parse_nodes(spec, dynamic=False, source=source)
        variables = [d.var for d in decls.values()]
        parents = {n: d.parents for n, d in decls.items()}
        cpds = {}
        for n, d in decls.items():
            cards = [decls[p].var.card for p in d.parents]
            cpds[n] = build_cpd(d, d.parents, cards, d.cpd, f"nodes.{n}.cpd", source)
        extra = cls._extra_keys(spec)
        return cls._from_parts(
            lambda: cls(variables, parents, cpds, name=spec.get("name"), spec_extra=extra),
            decls,
            source,
        )

    def _node_specs(self) -> dict:
        from .spec import node_spec

        return {
            n: node_spec(
                self.variables[n],
                self.parents[n],
                self._decls[n].extra if self._decls else None,
                self.cpds[n],
            )
            for n in self.order
        }

    # -------------------------------------------------------------- evidence
    def _encode_records(self, records: Sequence[Mapping]) -> tuple[dict[str, np.ndarray], int]:
        """A list of records {node: value} -> encoded columns (int -1 / float NaN missing)."""
        if isinstance(records, (str, bytes)) or not isinstance(records, Sequence):
            raise EvidenceError("evidence must be a dict {node: value} or a list of such dicts")
        n = len(records)
        for i, r in enumerate(records):
            if not isinstance(r, Mapping):
                raise EvidenceError(
                    f"record {i}: must be a dict {{node: value}}, got {type(r).__name__}"
                )
            check_names(self.variables, list(r), f"record {i}: ")
        out = {}
        for k in sorted({k for r in records for k in r}):
            var = self.variables[k]
            if var.discrete:
                vals = np.empty(n, dtype=object)
                vals[:] = [r.get(k) for r in records]
                out[k] = encode_column(var, vals, n, "evidence: ")
            else:
                vals = np.full((n, var.dim), np.nan)
                for i, r in enumerate(records):
                    if r.get(k) is not None:
                        vals[i] = encode_column(var, r[k], None, f"record {i}: ")[0]
                out[k] = vals
        return out, n

    def _encode_columns(self, columns: Mapping) -> tuple[dict[str, np.ndarray], int]:
        """A dict of columns {node: array over N records} -> encoded columns."""
        check_names(self.variables, list(columns), "data: ")
        cols = {k: encode_column(self.variables[k], v, None, "data: ") for k, v in columns.items()}
        lengths = {k: len(v) for k, v in cols.items()}
        if len(set(lengths.values())) > 1:
            raise EvidenceError(f"data: columns have different lengths {lengths}")
        return cols, (next(iter(lengths.values())) if lengths else 0)

    def _batch(self, evidence) -> tuple[dict[str, np.ndarray], int, bool]:
        """One record (a dict) or a batch (a list of dicts): (columns, N, single)."""
        if evidence is None:
            evidence = {}
        if isinstance(evidence, Mapping):
            cols, n = self._encode_records([evidence])
            return cols, n, True
        cols, n = self._encode_records(evidence)
        return cols, n, False

    def _require_parameters(self) -> None:
        missing = [n for n, c in self.cpds.items() if c is None]
        if missing:
            raise ParameterError(
                f"nodes {missing} have no parameters; give them in the spec or call fit()"
            )

    def _factors(self, cols: Mapping[str, np.ndarray], n: int, soft=None):
        """The factor list of a batch, and the factors' log scales (N,)."""
        factors: list = [None] * len(self.layout.scopes)
        log_scale = np.zeros(n)
        for node, k in self.layout.table_of.items():
            cpd = self.cpds[node]
            factors[k] = cpd.table.reshape(cpd.parent_cards + (cpd.card,))
        for node, k in self.layout.evidence_of.items():
            codes = cols.get(node)
            s = None if soft is None else soft.get(node)
            if codes is None and s is None:
                continue
            if codes is None:
                codes = np.full(n, -1, dtype=np.int64)
            if s is not None:
                s = np.broadcast_to(np.asarray(s, dtype=float), (n, self.variables[node].card))
            factors[k] = indicator(codes, self.variables[node].card, s)
        for node, k in self.layout.likelihood_of.items():
            values = cols.get(node)
            if values is None:
                continue
            cpd = self.cpds[node]
            lik, peak = scaled_likelihood(cpd, values, cpd.parent_cards)
            log_scale += peak
            factors[k] = lik
        return factors, log_scale

    def _prepare(self, evidence, soft):
        """(factors, their log scales, columns, N) of a batch of evidence."""
        self._require_parameters()
        cols, n, _ = self._batch(evidence)
        if soft is not None:
            check_names(self.variables, list(soft), "soft evidence: ")
        factors, log_scale = self._factors(cols, n, soft)
        if self.tree is None:
            raise ParameterError("the network has no discrete node to infer")
        return factors, log_scale, cols, n

    def _checked(self, log_z: np.ndarray, cols) -> np.ndarray:
        bad = np.flatnonzero(~np.isfinite(log_z))
        if bad.size:
            observed = sorted(cols)
            raise ZeroProbabilityError(
                f"the evidence of record {int(bad[0])} has probability zero under the model "
                f"(observed nodes: {observed})",
                sequence=int(bad[0]),
            )
        return log_z

    def _query(self, evidence, soft=None, scopes=None):
        """(log P(evidence) (N,), the joint marginals of ``scopes`` or None, N): the
        query path (:meth:`JunctionTree.query`, whichever of its two exact passes is
        cheaper)."""
        factors, log_scale, cols, n = self._prepare(evidence, soft)
        log_z, beliefs = self.tree.query(factors, n, scopes)
        return self._checked(log_z + log_scale, cols), beliefs, n

    # -------------------------------------------------------------- queries
    def log_probability(self, evidence, soft=None):
        """log P(evidence): a float for one record, an array (N,) for a batch.

        ``evidence`` may also be a pandas DataFrame, one record per row (see
        :mod:`dbn._frames`), here and in :meth:`marginals`, :meth:`map` and :meth:`fit`.

        Parameters
        ----------
        evidence : dict {node: value}, list of such dicts, or DataFrame
            One record, or a batch of N records; a value is a state name or index for
            a discrete node, an array (dim,) for a continuous one; a node left out (or
            None) is unobserved.
        soft : dict {node: ndarray, shape (card,) or (N, card)}, optional
            Soft (virtual) evidence: a likelihood over the states of a discrete node,
            multiplied into its family with any hard evidence.

        Returns
        -------
        float or ndarray, shape (N,)
            The log-likelihood of each record, continuous nodes as densities.

        Raises
        ------
        EvidenceError
            For an unknown node or state, or a value of the wrong shape.
        ParameterError
            If a node has no parameters yet (see :meth:`fit`).
        ZeroProbabilityError
            If a record's evidence has probability zero (it names the record).
        """
        evidence = StaticInput.of(self.variables, evidence).evidence
        single = isinstance(evidence, Mapping) or evidence is None
        log_z, _, _ = self._query(evidence, soft)
        return float(log_z[0]) if single else log_z

    def marginals(self, evidence=None, soft=None, names: bool = False, as_frame: bool = False):
        """Posterior marginals of every discrete node.

        Parameters
        ----------
        evidence, soft
            As in :meth:`log_probability` (None: the prior marginals).
        names : bool
            Key each node's probabilities by state name instead of an array.
        as_frame : bool
            Return a pandas DataFrame.

        Returns
        -------
        dict str -> ndarray (card,)   (for one record)
        list of such dicts             (for a batch)
            With ``names=True`` each ndarray is a dict {state name: probability}; with
            ``as_frame=True`` a DataFrame, one row per record and one column per
            (node, state).
        """
        data = StaticInput.of(self.variables, evidence)
        evidence = data.evidence
        single = isinstance(evidence, Mapping) or evidence is None
        nodes = tuple(self.layout.table_of)
        _, beliefs, n = self._query(evidence, soft, [(v,) for v in nodes])
        out = dict(zip(nodes, beliefs, strict=True))
        if single:
            result = {k: v[0] for k, v in out.items()}
        else:
            result = [{k: v[i] for k, v in out.items()} for i in range(n)]
        return data.marginals(self.variables, result, names, as_frame)

    def family_marginals(self, evidence=None, soft=None):
        """Posterior over each node's family: (*parent_cards, card) for discrete nodes,
        (*parent_cards) for continuous ones (their parents), per record.

        These are the posteriors EM accumulates its expected statistics from.

        Parameters
        ----------
        evidence, soft
            As in :meth:`log_probability` (None: the prior); not a DataFrame here.

        Returns
        -------
        dict str -> ndarray, shape (*parent_cards, card) or parent_cards
            For one record; a list of such dicts, one per record, for a batch.
            Axes follow the CPD's parent order, then the node's own states.
        """
        single = isinstance(evidence, Mapping) or evidence is None
        family = self.layout.family
        _, beliefs, n = self._query(evidence, soft, list(family.values()))
        out = dict(zip(family, beliefs, strict=True))
        if single:
            return {k: v[0] for k, v in out.items()}
        return [{k: v[i] for k, v in out.items()} for i in range(n)]

    def joint_marginal(self, nodes: Sequence[str], evidence=None, soft=None) -> np.ndarray:
        """The joint posterior of ``nodes`` (which must lie in one clique), axes in the
        order given.

        Parameters
        ----------
        nodes : sequence of str
            Discrete nodes that share a clique of the junction tree (e.g. a family).
        evidence, soft
            As in :meth:`log_probability` (None: the prior); not a DataFrame here.

        Returns
        -------
        ndarray, shape (card of nodes[0], card of nodes[1], ...)
            For one record; with a leading axis N for a batch.

        Raises
        ------
        EvidenceError
            For an unknown node, or nodes in no single clique.
        """
        check_names(self.variables, nodes, "joint_marginal: ")
        if self.tree is not None and not any(set(nodes) <= set(c) for c in self.tree.cliques):
            raise EvidenceError(
                f"nodes {list(nodes)} do not lie in one clique of the junction tree; "
                "query a clique-contained set"
            )
        _, (b,), _ = self._query(evidence, soft, [tuple(nodes)])
        return b[0] if isinstance(evidence, Mapping) or evidence is None else b

    def map(
        self,
        evidence=None,
        soft=None,
        return_log_probability: bool = False,
        names: bool = True,
        as_frame: bool = False,
    ):
        """The most probable explanation: a jointly most probable state of every
        unobserved discrete node, with observed nodes at their values (state names;
        indices with ``names=False``; a DataFrame, one row per record, with
        ``as_frame=True``).

        ``predict`` is the same method.

        Parameters
        ----------
        evidence, soft
            As in :meth:`log_probability`.
        return_log_probability : bool
            Also return log P(assignment, evidence), the maximised joint.
        names : bool
            State names (True) or state indices (False).
        as_frame : bool
            Return a pandas DataFrame, one row per record.

        Returns
        -------
        dict {node: state} or list of such dicts
            Every discrete node's state, for one record or each of a batch (or a
            DataFrame).  With ``return_log_probability``, the pair ``(assignment,
            log_max)``, ``log_max`` a float or an ndarray (N,).

        Raises
        ------
        EvidenceError, ParameterError
            As in :meth:`log_probability`.
        ZeroProbabilityError
            If the evidence has probability zero.
        """
        self._require_parameters()
        data = StaticInput.of(self.variables, evidence)
        cols, n, single = self._batch(data.evidence)
        factors, log_scale = self._factors(cols, n, soft)
        assignment, log_max = self.tree.mpe(factors, n)
        log_max = log_max + log_scale
        if not np.all(np.isfinite(log_max)):
            raise ZeroProbabilityError("the evidence has probability zero under the model")
        named = [
            {v: self.variables[v].states[int(a[i])] for v, a in assignment.items()}
            for i in range(n)
        ]
        result = data.assignment(self.variables, named[0] if single else named, names, as_frame)
        if return_log_probability:
            return result, (float(log_max[0]) if single else log_max)
        return result

    predict = map

    def sample(self, n: int, seed: int | None = None) -> dict[str, np.ndarray]:
        """Ancestral sampling: ``{node: (n,) int states or (n, dim) floats}``.

        Parameters
        ----------
        n : int
            Number of records.
        seed : int, optional
            Seed of the ``numpy.random.default_rng`` drawing them.

        Returns
        -------
        dict str -> ndarray, shape (n,) or (n, dim)
            State indices of each discrete node, values of each continuous one.

        Raises
        ------
        ParameterError
            If a node has no parameters yet.
        """
        self._require_parameters()
        rng = np.random.default_rng(seed)
        out: dict[str, np.ndarray] = {}
        for node in self.order:
            parents = [out[p] for p in self.parents[node]]
            out[node] = self.cpds[node].sample_given(parents, n, rng)
        return out

    # -------------------------------------------------------------- learning
    def fit(
        self,
        data,
        max_iter: int = 100,
        tol: float = 1e-6,
        seed: int | None = None,
        n_jobs: int = 1,
        executor=None,
        progress: bool = False,
        chunk_size: int = 4096,
    ) -> BayesianNetwork:
        """Maximum likelihood (complete data: one closed-form pass) or EM (any node
        missing in any record).  Sets ``history_`` (log-likelihood per iteration).

        Parameters
        ----------
        data : dict {node: array over N records}, list of records, or DataFrame
            Columns (state names or indices, None or -1 missing; continuous values
            (N, dim), NaN missing) or records as in
            :meth:`log_probability`; a node left out is missing everywhere.
        max_iter, tol, seed, n_jobs, executor, progress
            As in :meth:`DynamicBayesianNetwork.fit`.
        chunk_size : int
            Records per E-step batch; the batches are what parallel workers share.

        Returns
        -------
        BayesianNetwork
            ``self``, with its CPDs set to the final parameters.

        Raises
        ------
        EvidenceError
            For an unknown node or state, or columns of different lengths.
        ParameterError
            For a bad ``max_iter``, ``tol`` or ``n_jobs``.
        ZeroProbabilityError
            If a record has probability zero under the current parameters.
        """
        data = StaticInput.columns(self.variables, data)
        cols, n = (
            self._encode_columns(data) if isinstance(data, Mapping) else self._encode_records(data)
        )
        rng = np.random.default_rng(seed)
        for node, cpd in self.cpds.items():
            if cpd is None:
                self._initialise(node, cols.get(node), rng)
        chunks = [
            {k: v[i : i + chunk_size] for k, v in cols.items()} for i in range(0, n, chunk_size)
        ]
        complete = all(
            k in cols and np.all(cols[k] >= 0) for k in self.variables if self.variables[k].discrete
        ) and not any(c.has_latent for c in self.cpds.values())
        monitor = self._run_em(chunks, complete, max_iter, tol, n_jobs, executor, progress)
        self.history_ = monitor.history
        return self

    def _all_cpds(self):
        return self.cpds.values()

    def _initialise(self, node, values, rng) -> None:
        from .spec import initial_cpd

        decl = self._decl(node)
        cards = [self.variables[p].card for p in self.parents[node]]
        if values is not None and not self.variables[node].discrete:
            values = values[~np.all(np.isnan(values), axis=1)]
        self.cpds[node] = initial_cpd(
            decl,
            list(self.parents[node]),
            cards,
            rng,
            values if values is not None and len(values) else None,
        )

    def _e_step(self, chunks) -> tuple[dict, float]:
        """Expected sufficient statistics of every CPD over ``chunks`` (encoded columns)."""
        stats = {n: c.init_stats() for n, c in self.cpds.items()}
        total = 0.0
        for cols in chunks:
            n = len(next(iter(cols.values())))
            factors, log_scale = self._factors(cols, n)
            if self.tree is None:  # only parentless continuous nodes: no discrete variable
                total += float(log_scale.sum())
                for node in cols:
                    stats[node] = self.cpds[node].accumulate(
                        stats[node], np.ones((n, 1)), cols[node]
                    )
                continue
            family = self.layout.family
            log_z, beliefs = self.tree.query(factors, n, list(family.values()))
            log_z = log_z + log_scale
            if not np.all(np.isfinite(log_z)):
                raise ZeroProbabilityError(
                    "a record has probability zero under the current parameters"
                )
            total += float(log_z.sum())
            for node, belief in zip(family, beliefs, strict=True):
                cpd = self.cpds[node]
                if self.variables[node].discrete:
                    stats[node] = cpd.accumulate(stats[node], belief.reshape(n, -1, cpd.card))
                elif node in cols:
                    stats[node] = cpd.accumulate(stats[node], belief.reshape(n, -1), cols[node])
        return stats, total

    def _m_step(self, stats) -> None:
        self.cpds = {n: c.maximize(stats[n]) for n, c in self.cpds.items()}

    def __repr__(self) -> str:
        return (
            f"BayesianNetwork({len(self.variables)} nodes{', ' + self.name if self.name else ''})"
        )

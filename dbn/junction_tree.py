"""Exact inference by junction tree, compiled once and run on batches.

Compilation (:class:`JunctionTree`): the interaction graph of the factor scopes (which
is the moral graph when the scopes are CPD families) is triangulated by greedy
elimination with a pluggable cost (:class:`MinFill`, :class:`MinWeight`,
:class:`WeightedMinFill`), its maximal cliques are joined into a tree by a maximum
spanning tree over separator sizes, each factor is assigned to the smallest clique that
holds its scope, and the message schedule towards a root is fixed.

Propagation (:meth:`JunctionTree.calibrate`) is Shafer-Shenoy on arrays with a leading
batch axis (one row per record, or per sequence of a time step): every message is one
``numpy.einsum`` over the clique's factors and incoming messages, normalised per batch
row so that long chains never underflow; the log normalisers add up to log Z.  Clique
potentials are never materialised by the sum-product pass.  :meth:`JunctionTree.mpe`
is the max-product pass with traceback.  A static network's query (log Z and every
node's marginal) goes through :meth:`JunctionTree.query`, which runs either that pass
or the same propagation batched by tree level (:mod:`dbn._levels`), whichever a cost
model says is cheaper.

References
----------
.. [1] S. L. Lauritzen, D. J. Spiegelhalter (1988). Local computations with
   probabilities on graphical structures. JRSS B 50(2).
.. [2] P. P. Shenoy, G. Shafer (1990). Axioms for probability and belief-function
   propagation. UAI.
.. [3] D. Koller, N. Friedman (2009). Probabilistic Graphical Models, ch. 9-10.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from ._contract import Contraction
from ._levels import LevelPlan, LevelResult

__all__ = [
    "EliminationCost",
    "MinFill",
    "MinWeight",
    "WeightedMinFill",
    "triangulate",
    "JunctionTree",
    "Calibration",
    "LogCalibration",
]


#: the cost model of :meth:`JunctionTree.query`, measured on a 2-core x86 machine: a
#: numpy call's overhead (either path), and per array element touched the level path's
#: gathers and products and the message path's batched matrix products
_CALL_NS = 4_000
_LEVEL_ELEMENT_NS = 2.0
_MESSAGE_ELEMENT_NS = 0.6


# ---------------------------------------------------------------------- elimination
class EliminationCost:
    """Strategy interface of greedy elimination: the cost of eliminating ``node`` next."""

    def cost(self, graph: nx.Graph, node, cards: Mapping) -> float:  # pragma: no cover
        raise NotImplementedError


class MinFill(EliminationCost):
    """Number of fill-in edges eliminating ``node`` would add (ties: smaller clique weight)."""

    def cost(self, graph, node, cards):
        nbrs = list(graph.neighbors(node))
        fill = sum(1 for i, a in enumerate(nbrs) for b in nbrs[i + 1 :] if not graph.has_edge(a, b))
        return fill + MinWeight().cost(graph, node, cards) * 1e-12


class MinWeight(EliminationCost):
    """Log of the product of cardinalities of the clique eliminating ``node`` would form."""

    def cost(self, graph, node, cards):
        return float(np.log(cards[node]) + sum(np.log(cards[n]) for n in graph.neighbors(node)))


class WeightedMinFill(EliminationCost):
    """Sum over fill-in edges of the product of their endpoints' cardinalities."""

    def cost(self, graph, node, cards):
        nbrs = list(graph.neighbors(node))
        return (
            float(
                sum(
                    cards[a] * cards[b]
                    for i, a in enumerate(nbrs)
                    for b in nbrs[i + 1 :]
                    if not graph.has_edge(a, b)
                )
            )
            + MinWeight().cost(graph, node, cards) * 1e-9
        )


_HEURISTICS = {"min_fill": MinFill, "min_weight": MinWeight, "weighted_min_fill": WeightedMinFill}


def triangulate(
    graph: nx.Graph, cards: Mapping, heuristic: str | EliminationCost = "min_fill"
) -> tuple[list[frozenset], list]:
    """Greedy elimination: returns the maximal cliques of the triangulated graph and the
    elimination order.

    Steps: repeatedly pick the node of least cost, connect its neighbours (fill-in),
    record {node} | neighbours as a candidate clique, remove the node; finally keep the
    candidates that are not subsets of another.  Ties break on the node order of
    ``graph`` so compilation is deterministic.
    """
    if isinstance(heuristic, str):
        try:
            heuristic = _HEURISTICS[heuristic]()
        except KeyError:
            raise ValueError(
                f"heuristic must be one of {sorted(_HEURISTICS)} (got '{heuristic}')"
            ) from None
    g = graph.copy()
    order, candidates = [], []
    position = {n: i for i, n in enumerate(graph.nodes)}
    while g.number_of_nodes():
        node = min(g.nodes, key=lambda n: (heuristic.cost(g, n, cards), position[n]))
        nbrs = list(g.neighbors(node))
        for i, a in enumerate(nbrs):
            for b in nbrs[i + 1 :]:
                g.add_edge(a, b)
        candidates.append(frozenset([node, *nbrs]))
        order.append(node)
        g.remove_node(node)
    cliques: list[frozenset] = []
    for c in sorted(candidates, key=len, reverse=True):
        if not any(c <= k for k in cliques):
            cliques.append(c)
    return cliques, order


# ---------------------------------------------------------------------- the tree
@dataclass(frozen=True)
class _Message:
    """One directed message: from clique ``src`` to ``dst`` over ``sep``."""

    src: int
    dst: int
    sep: tuple[str, ...]


@dataclass(frozen=True)
class Calibration:
    """The result of a sum-product pass (see :meth:`JunctionTree.calibrate`).

    Attributes
    ----------
    log_z : ndarray, shape (B,)
        log of the sum over all variables of the product of the factors (the factors'
        own log scales not included).
    messages : dict
        (src, dst) -> normalised message array, shape (B, *sep cards).
    factors : list of ndarray
        The factor arrays the pass used.
    """

    log_z: np.ndarray
    messages: dict
    factors: list
    tree: JunctionTree = field(repr=False)

    def belief(self, variables: Sequence[str], exclude: Iterable[int] = ()) -> np.ndarray:
        """Normalised marginal over ``variables`` (all within one clique), shape (B, *cards).

        ``exclude`` lists factor indices left out of the product (Shafer-Shenoy message
        "towards" a factor: used by the interface algorithm to pass beta backwards).
        """
        return self.tree._belief(self, tuple(variables), frozenset(exclude))

    def node_beliefs(self, nodes: Sequence[str]) -> list[np.ndarray]:
        """Normalised marginals (B, card) of single ``nodes``, as :meth:`belief` gives
        them one at a time (see :meth:`JunctionTree.node_beliefs`)."""
        return self.tree.node_beliefs(self, tuple(nodes))


@dataclass(frozen=True)
class LogCalibration:
    """The result of a sum-product pass in the log domain (see
    :meth:`JunctionTree.calibrate_log`): exact where the scaled pass would flush a
    possible configuration to zero.

    Attributes
    ----------
    log_z : ndarray, shape (B,)
        log of the sum over all variables of the product of the factors.
    messages : dict
        (src, dst) -> log message array, shape (B, *sep cards) (not normalised).
    factors : list of ndarray
        The log factor arrays the pass used.
    """

    log_z: np.ndarray
    messages: dict
    factors: list
    tree: JunctionTree = field(repr=False)

    def belief(self, variables: Sequence[str], exclude: Iterable[int] = ()) -> np.ndarray:
        """Normalised log marginal over ``variables`` (all within one clique), shape
        (B, *cards); ``exclude`` as in :meth:`Calibration.belief`."""
        tree = self.tree
        variables = tuple(variables)
        clique = tree.clique_of(variables)
        table = tree._log_table(clique, self.factors, self.messages, len(self.log_z), None, exclude)
        scope = tree.cliques[clique]
        out = _logsumexp(table, tuple(1 + k for k, v in enumerate(scope) if v not in variables))
        kept = [v for v in scope if v in variables]
        out = out.transpose([0, *(1 + kept.index(v) for v in variables)])
        total = _logsumexp(out, tuple(range(1, out.ndim)))
        finite = np.isfinite(total)
        return out - np.where(finite, total, 0.0).reshape((-1,) + (1,) * (out.ndim - 1))


class JunctionTree:
    """A compiled junction tree over discrete variables.

    Parameters
    ----------
    cards : mapping str -> int
        Cardinality of every variable.
    scopes : sequence of tuple of str
        Scope of each factor the tree will be given (in this order) by ``calibrate``.
        A factor array has shape (*cards of scope) or (B, *cards of scope) when batched.
    batched : sequence of bool
        Whether each factor has a leading batch axis.
    cliques_required : sequence of sets of str, optional
        Sets that must lie within one clique (the interfaces of a 1.5-slice network).
    root : set of str, optional
        A set that the root clique must contain (messages are collected towards it).
    heuristic : str or EliminationCost
        Triangulation cost: ``min_fill`` (default), ``min_weight``, ``weighted_min_fill``.
    """

    def __init__(
        self,
        cards: Mapping[str, int],
        scopes: Sequence[Sequence[str]],
        batched: Sequence[bool],
        cliques_required: Sequence[Iterable[str]] = (),
        root: Iterable[str] | None = None,
        heuristic: str | EliminationCost = "min_fill",
    ):
        self.cards = {v: int(c) for v, c in cards.items()}
        self.scopes = [tuple(s) for s in scopes]
        self.batched = [bool(b) for b in batched]
        graph = nx.Graph()
        graph.add_nodes_from(self.cards)
        for group in [*self.scopes, *[tuple(c) for c in cliques_required]]:
            for i, a in enumerate(group):
                for b in group[i + 1 :]:
                    graph.add_edge(a, b)
        cliques, self.elimination_order = triangulate(graph, self.cards, heuristic)
        self.cliques = [tuple(v for v in self.cards if v in c) for c in cliques]
        root_set = frozenset(root or ())
        candidates = [i for i, c in enumerate(self.cliques) if root_set <= set(c)]
        if not candidates:  # pragma: no cover - guaranteed by cliques_required
            raise ValueError(f"no clique contains the root set {sorted(root_set)}")
        self.root = min(candidates, key=lambda i: self.size(i))
        self._build_tree()
        self.assignment = [self._home(s) for s in self.scopes]
        self._factors_of = [
            [k for k, c in enumerate(self.assignment) if c == i] for i in range(len(self.cliques))
        ]
        self._programs: dict = {}
        self._level_plans: dict = {}
        self._path_costs: dict = {}
        self._belief_plans: dict = {}
        self._homes: dict = {}

    # -------------------------------------------------------------- structure
    def size(self, i: int) -> int:
        """Number of entries of clique ``i``'s table.

        Parameters
        ----------
        i : int
            A clique index.

        Returns
        -------
        int
        """
        return int(np.prod([self.cards[v] for v in self.cliques[i]], dtype=np.int64))

    def _build_tree(self) -> None:
        cg = nx.Graph()
        cg.add_nodes_from(range(len(self.cliques)))
        for i in range(len(self.cliques)):
            for j in range(i + 1, len(self.cliques)):
                w = len(set(self.cliques[i]) & set(self.cliques[j]))
                # weight 0 edges join disconnected components with empty separators
                cg.add_edge(i, j, weight=w)
        tree = nx.maximum_spanning_tree(cg) if len(self.cliques) > 1 else cg
        self.parent: dict[int, int | None] = {self.root: None}
        self.children: dict[int, list[int]] = {i: [] for i in range(len(self.cliques))}
        self.preorder = [self.root]
        for a, b in nx.bfs_edges(tree, self.root):
            self.parent[b] = a
            self.children[a].append(b)
            self.preorder.append(b)
        self.neighbors = {
            i: [*self.children[i], *([self.parent[i]] if self.parent[i] is not None else [])]
            for i in range(len(self.cliques))
        }

    def separator(self, i: int, j: int) -> tuple[str, ...]:
        """The variables cliques ``i`` and ``j`` share, in clique ``i``'s order.

        Parameters
        ----------
        i, j : int
            Clique indices (neighbours in the tree, or any two).

        Returns
        -------
        tuple of str
        """
        return tuple(v for v in self.cliques[i] if v in self.cliques[j])

    def _home(self, scope: Sequence[str]) -> int:
        key = frozenset(scope)
        if key in getattr(self, "_homes", {}):
            return self._homes[key]
        fits = [i for i, c in enumerate(self.cliques) if set(scope) <= set(c)]
        if not fits:  # pragma: no cover - scopes are cliques of the graph
            raise ValueError(f"no clique contains the scope {scope}")
        home = min(fits, key=lambda i: (self.size(i), i != self.root))
        if hasattr(self, "_homes"):
            self._homes[key] = home
        return home

    def clique_of(self, variables: Iterable[str]) -> int:
        """The smallest clique containing ``variables``.

        Parameters
        ----------
        variables : iterable of str

        Returns
        -------
        int
            A clique index.
        """
        return self._home(tuple(variables))

    @property
    def upward(self) -> list[_Message]:
        """Messages towards the root, leaves first."""
        return [
            _Message(i, self.parent[i], self.separator(i, self.parent[i]))
            for i in reversed(self.preorder)
            if self.parent[i] is not None
        ]

    @property
    def downward(self) -> list[_Message]:
        """Messages away from the root, root first."""
        return [
            _Message(self.parent[i], i, self.separator(self.parent[i], i))
            for i in self.preorder
            if self.parent[i] is not None
        ]

    @property
    def max_clique_size(self) -> int:
        return max(self.size(i) for i in range(len(self.cliques)))

    # -------------------------------------------------------------- sum-product
    def _operands(self, clique: int, factors, messages, skip_from=None, exclude=frozenset()):
        """(array, scope, batched) of clique ``clique``'s factors and incoming messages."""
        ops = []
        for k in self._factors_of[clique]:
            if k in exclude or factors[k] is None:
                continue
            ops.append((factors[k], self.scopes[k], self.batched[k]))
        for n in self.neighbors[clique]:
            if n != skip_from and (n, clique) in messages:
                ops.append((messages[(n, clique)], self.separator(n, clique), True))
        return ops

    def _refs(self, clique: int, present, have_message, skip_from=None, exclude=frozenset()):
        """Operand references of a clique: ('f', k) factors and ('m', (src, dst)) messages."""
        refs = [("f", k) for k in self._factors_of[clique] if present[k] and k not in exclude]
        refs += [
            ("m", (n, clique))
            for n in self.neighbors[clique]
            if n != skip_from and (n, clique) in have_message
        ]
        return refs

    def _plan(self, refs, target) -> _Plan:
        labels = {v: i + 1 for i, v in enumerate(self.cards)}
        operands = []
        for kind, r in refs:
            if kind == "f":
                sub = tuple(labels[v] for v in self.scopes[r])
                operands.append(((0,) + sub) if self.batched[r] else sub)
            else:
                operands.append((0,) + tuple(labels[v] for v in self.separator(*r)))
        out = (0,) + tuple(labels[v] for v in target)
        cards = {labels[v]: c for v, c in self.cards.items()}
        return _Plan(refs, Contraction(operands, out, cards) if operands else None, out, cards)

    def _program(self, present: tuple, full: bool) -> list:
        """The message schedule for a set of present factors: (key, plan, upward) steps
        and the root plan, compiled once per pattern."""
        key = (present, full)
        prog = self._programs.get(key)
        if prog is None:
            have: set = set()
            steps = []
            for m in self.upward:
                refs = self._refs(m.src, present, have, skip_from=m.dst)
                steps.append(((m.src, m.dst), self._plan(refs, m.sep), True))
                have.add((m.src, m.dst))
            root = self._plan(self._refs(self.root, present, have), ())
            if full:
                for m in self.downward:
                    refs = self._refs(m.src, present, have, skip_from=m.dst)
                    steps.append(((m.src, m.dst), self._plan(refs, m.sep), False))
                    have.add((m.src, m.dst))
            prog = (steps, root)
            self._programs[key] = prog
        return prog

    def calibrate(
        self,
        factors: Sequence[np.ndarray | None],
        batch: int,
        full: bool = True,
        log_z: bool = True,
    ) -> Calibration:
        """Shafer-Shenoy propagation: the upward pass, and the downward pass if ``full``.

        Parameters
        ----------
        factors : list of ndarray or None
            One array per scope given at compilation: shape (*cards) or (B, *cards);
            None for a factor that is absent (all ones).
        batch : int
            B, the number of batch rows.
        full : bool
            If False only messages towards the root are computed (enough for log Z and
            for beliefs of the root clique).
        log_z : bool
            If False the root's total (log Z) is not computed: a backward pass, which
            only needs messages and beliefs, saves one contraction per step.

        Returns
        -------
        Calibration
            log Z per row and the messages, from which :meth:`Calibration.belief` reads
            any clique-contained marginal.
        """
        present = tuple(f is not None for f in factors)
        steps, root = self._program(present, full)
        messages: dict = {}
        log_total = np.zeros(batch)  # sum of the upward normalisers, then log Z
        for key, plan, upward in steps:
            if upward:
                msg, log_norm = _normalise(plan(factors, messages, batch))
                log_total += log_norm
            else:  # the downward messages' scales are not part of log Z
                msg = _scaled(plan(factors, messages, batch))
            messages[key] = msg
        if log_z:
            total = root(factors, messages, batch)
            with np.errstate(divide="ignore"):
                log_total += np.log(total)
        return Calibration(log_total, messages, list(factors), self)

    def calibrate_levels(
        self, factors: Sequence[np.ndarray | None], batch: int, full: bool = True
    ) -> LevelResult:
        """The same pass as :meth:`calibrate`, batched by tree level (:mod:`dbn._levels`):
        a Python loop over the tree's depth instead of its messages, every clique's table
        kept in one flat array.  The static network's query path.

        Parameters
        ----------
        factors, batch, full
            As for :meth:`calibrate`.

        Returns
        -------
        LevelResult
            log Z (B,) and, if ``full``, the flat unnormalised clique beliefs, from
            which :meth:`LevelResult.marginals` reads clique-contained marginals.
        """
        return self._level_plan(tuple(f is not None for f in factors)).run(factors, batch, full)

    def _level_plan(self, present: tuple) -> LevelPlan:
        """The level-batched pass's index maps for a pattern of present factors (built
        once per pattern)."""
        plan = self._level_plans.get(present)
        if plan is None:
            plan = self._level_plans[present] = LevelPlan(self, present)
        return plan

    def query(
        self,
        factors: Sequence[np.ndarray | None],
        batch: int,
        scopes: Sequence[Sequence[str]] | None = None,
        path: str = "auto",
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """log Z and the joint marginals of ``scopes``: a static network's query.

        Two exact paths give the same numbers (to rounding): the message schedule of
        :meth:`calibrate` (one compiled contraction per message, never materialising a
        clique's table: best for large cliques) and :meth:`calibrate_levels` (whole
        levels of the tree per numpy call over one flat array of every clique's table:
        best for many small cliques).  ``path="auto"`` picks by a cost model: numpy
        calls times a per-call overhead plus array elements touched times a
        per-element cost, each measured on this machine class (see ``_CALL_NS``).

        Parameters
        ----------
        factors, batch
            As for :meth:`calibrate`.
        scopes : sequence of tuples of str, optional
            Variable sets whose joint marginals to return, each within one clique
            (single nodes ``(v,)``, CPD families); None: log Z only (the upward pass).
        path : {"auto", "levels", "messages"}
            The cost model's pick, or one forced (tests compare them).

        Returns
        -------
        log_z : ndarray, shape (B,)
        marginals : list of ndarray (B, *cards of scope), or None
            Normalised; a zero row (impossible evidence) stays zero.
        """
        if path not in ("auto", "levels", "messages"):
            raise ValueError(f"path must be 'auto', 'levels' or 'messages', not {path!r}")
        full = scopes is not None
        scopes = tuple(tuple(s) for s in scopes) if full else ()
        present = tuple(f is not None for f in factors)
        if path == "auto":
            path = "levels" if self._levels_cheaper(present, batch, full) else "messages"
        if path == "levels":
            res = self.calibrate_levels(factors, batch, full)
            return res.log_z, (res.marginals(scopes) if full else None)
        cal = self.calibrate(factors, batch, full=full)
        if not full:
            return cal.log_z, None
        if all(len(s) == 1 for s in scopes):  # one contraction per clique for all nodes
            nodes = tuple(dict.fromkeys(s[0] for s in scopes))  # once each (families repeat)
            beliefs = dict(zip(nodes, cal.node_beliefs(nodes), strict=True))
            return cal.log_z, [beliefs[s[0]] for s in scopes]
        return cal.log_z, [cal.belief(s) for s in scopes]

    def _levels_cheaper(self, present: tuple, batch: int, full: bool) -> bool:
        """The cost model of :meth:`query`: estimated time of each path, in ns."""
        key = (present, full)
        costs = self._path_costs.get(key)
        if costs is None:
            level = self._level_plan(present).cost(full)
            steps, _ = self._program(present, full)
            calls, elements = 0, 0
            for (src, _dst), step, _up in steps:
                operands = len(step.refs)
                calls += 3 + 3 * max(operands - 1, 0)  # the pairwise products, the scaling
                elements += self.size(src) * max(operands - 1, 1)
            if full:  # node_beliefs: one contraction per clique holding a node, 3 per node
                for clique in range(len(self.cliques)):
                    operands = len(self._factors_of[clique]) + len(self.neighbors[clique])
                    calls += 3 * operands
                    elements += self.size(clique)
                calls += 3 * len(self.cards)
            costs = self._path_costs[key] = (level, (calls, elements))
        (lc, le), (mc, me) = costs
        return lc * _CALL_NS + le * batch * _LEVEL_ELEMENT_NS <= (
            mc * _CALL_NS + me * batch * _MESSAGE_ELEMENT_NS
        )

    def _belief(self, cal: Calibration, variables, exclude) -> np.ndarray:
        present = tuple(f is not None for f in cal.factors)
        key = (present, variables, exclude, frozenset(cal.messages))
        plan = self._belief_plans.get(key)
        if plan is None:
            clique = self.clique_of(variables)
            refs = self._refs(clique, present, cal.messages, exclude=exclude)
            plan = self._plan(refs, variables)
            self._belief_plans[key] = plan
        return _normalise(plan(cal.factors, cal.messages, len(cal.log_z)))[0]

    def node_beliefs(self, cal: Calibration, nodes: tuple) -> list[np.ndarray]:
        """The normalised marginals (B, card) of single ``nodes`` after a full pass.

        The plan is compiled once per pattern of present factors and node list (one
        lookup per call, not one per node): the nodes are grouped by the smallest
        clique holding each, one contraction per clique gives the joint of its nodes,
        and each node's marginal is a sum over that joint's other axes (a clique's
        product is formed once, not once per node).

        Parameters
        ----------
        cal : Calibration
            A full pass (:meth:`calibrate` with ``full=True``).
        nodes : tuple of str
            Single variables of the tree.

        Returns
        -------
        list of ndarray, shape (B, card)
            The marginals in the order of ``nodes``, each row summing to 1 (a zero
            row, impossible evidence, stays zero).
        """
        present = tuple(f is not None for f in cal.factors)
        key = ("nodes", present, nodes, frozenset(cal.messages))
        program = self._belief_plans.get(key)
        if program is None:
            groups: dict = {}
            for v in nodes:
                groups.setdefault(self.clique_of((v,)), []).append(v)
            program = []
            for clique, vs in groups.items():
                refs = self._refs(clique, present, cal.messages)
                target = tuple(vs)
                sums = [
                    tuple(j for j in range(1, len(vs) + 1) if j != i + 1) for i in range(len(vs))
                ]
                program.append((self._plan(refs, target), [nodes.index(v) for v in vs], sums))
            self._belief_plans[key] = program
        batch = len(cal.log_z)
        out: list = [None] * len(nodes)
        for plan, at, sums in program:
            joint = plan(cal.factors, cal.messages, batch)
            for k, axes in zip(at, sums, strict=True):
                m = joint.sum(axis=axes) if axes else joint
                total = m.sum(axis=1, keepdims=True)
                out[k] = m / (total + (total == 0))
        return out

    # -------------------------------------------------------------- log domain
    def calibrate_log(
        self, log_factors: Sequence[np.ndarray | None], batch: int, full: bool = True
    ) -> LogCalibration:
        """Shafer-Shenoy propagation with every factor and message in the log domain.

        The exact counterpart of :meth:`calibrate` for factors whose entries span more
        than the ~745 nats a float64 can scale into one array: each message is a
        log-sum-exp over the clique table (the sum of the aligned log factors), so a
        configuration has log probability -inf only if some factor gives it zero.  It
        materialises every clique table, so it costs more than the scaled pass; the
        interface algorithm calls it only where the scaled pass cannot be certified.

        Parameters
        ----------
        log_factors : list of ndarray or None
            log of the factors of :meth:`calibrate` (-inf for zeros), same shapes;
            None for an absent factor.
        batch : int
            B, the number of batch rows.
        full : bool
            If False only messages towards the root are computed.

        Returns
        -------
        LogCalibration
            log Z per row and the log messages, from which its ``belief`` reads any
            clique-contained marginal.
        """
        messages: dict = {}
        for m in self.upward:
            messages[(m.src, m.dst)] = self._log_message(m, log_factors, messages, batch)
        root = self._log_table(self.root, log_factors, messages, batch)
        log_z = _logsumexp(root, tuple(range(1, root.ndim)))
        if full:
            for m in self.downward:
                messages[(m.src, m.dst)] = self._log_message(m, log_factors, messages, batch)
        return LogCalibration(log_z, messages, list(log_factors), self)

    def _log_table(self, clique, log_factors, messages, batch, skip_from=None, exclude=()):
        """Sum of clique ``clique``'s log factors and incoming log messages, (B, *cards)."""
        scope = self.cliques[clique]
        table = np.zeros((batch,) + tuple(self.cards[v] for v in scope))
        for arr, fscope, is_batched in self._operands(
            clique, log_factors, messages, skip_from=skip_from, exclude=frozenset(exclude)
        ):
            table = table + _align(arr, fscope, scope, is_batched)
        return table

    def _log_message(self, m: _Message, log_factors, messages, batch) -> np.ndarray:
        table = self._log_table(m.src, log_factors, messages, batch, skip_from=m.dst)
        axes = tuple(1 + k for k, v in enumerate(self.cliques[m.src]) if v not in m.sep)
        return _logsumexp(table, axes)

    # -------------------------------------------------------------- max-product
    def _max_upward(self, factors, batch, log=False):
        """Max-product messages towards the root; returns (clique tables, log scale).

        With ``log`` the factors are log factors and the tables sums of them (exact
        however far apart the entries are; the log scale is then zero)."""
        tables: dict[int, np.ndarray] = {}
        messages: dict = {}
        log_max = np.zeros(batch)
        for i in reversed(self.preorder):
            if log:
                table = self._log_table(i, factors, messages, batch, skip_from=self.parent[i])
            else:
                table = self._clique_table(i, factors, messages, batch)
            tables[i] = table
            p = self.parent[i]
            if p is None:
                continue
            sep = self.separator(i, p)
            axes = tuple(1 + k for k, v in enumerate(self.cliques[i]) if v not in sep)
            msg = table.max(axis=axes) if axes else table
            if not log:
                msg, log_norm = _normalise(msg, np.maximum.reduce)
                log_max += log_norm
            messages[(i, p)] = msg
        return tables, log_max

    def max_marginal(
        self, factors: Sequence[np.ndarray], batch: int, target: Sequence[str], log=False
    ):
        """max over every variable not in ``target`` of the product of the factors.

        Parameters
        ----------
        factors : list of ndarray
            One array per scope given at compilation, shape (*cards) or (B, *cards) (log
            factors with ``log``).
        batch : int
            B, the number of batch rows.
        target : sequence of str
            A subset of the root clique, in the order wanted.
        log : bool
            The factors are log factors.

        Returns
        -------
        table : ndarray, shape (B, *target cards)
            Scaled to maximum 1 (with ``log``: a log table shifted to maximum 0).
        log_scale : ndarray, shape (B,)
            The log of the scale taken out.
        """
        tables, log_max = self._max_upward(factors, batch, log=log)
        root = tables[self.root]
        scope = self.cliques[self.root]
        axes = tuple(1 + k for k, v in enumerate(scope) if v not in target)
        table = root.max(axis=axes) if axes else root
        kept = [v for v in scope if v in target]
        table = table.transpose([0, *(1 + kept.index(v) for v in target)])
        if log:
            peak = table.reshape(batch, -1).max(axis=1)
            safe = np.where(np.isfinite(peak), peak, 0.0)
            return table - safe.reshape((-1,) + (1,) * (table.ndim - 1)), peak
        table, log_norm = _normalise(table, np.maximum.reduce)
        return table, log_max + log_norm

    def mpe(self, factors: Sequence[np.ndarray], batch: int, log=False):
        """Max-product propagation towards the root with traceback.

        Parameters
        ----------
        factors : list of ndarray
            One array per scope given at compilation, shape (*cards) or (B, *cards) (log
            factors with ``log``).
        batch : int
            B, the number of batch rows.
        log : bool
            The factors are log factors (exact however far apart their entries are).

        Returns
        -------
        assignment : dict str -> ndarray (B,) of int
            A most probable joint configuration of every variable.
        log_max : ndarray (B,)
            log of the product of the factors at that configuration (factors' own log
            scales not included).
        """
        tables, log_max = self._max_upward(factors, batch, log=log)
        assignment: dict[str, np.ndarray] = {}
        rows = np.arange(batch)
        for i in self.preorder:
            table = tables[i]
            scope = self.cliques[i]
            fixed = [k for k, v in enumerate(scope) if v in assignment]
            free = [k for k, v in enumerate(scope) if v not in assignment]
            sub = table.transpose([0, *(1 + k for k in fixed), *(1 + k for k in free)])
            sub = sub[(rows, *(assignment[scope[k]] for k in fixed))]
            flat = sub.reshape(batch, -1)
            best = flat.argmax(axis=1)
            if i == self.root:
                if log:
                    log_max += flat[rows, best]
                else:
                    with np.errstate(divide="ignore"):
                        log_max += np.log(flat[rows, best])
            if free:
                idx = np.unravel_index(best, [self.cards[scope[k]] for k in free])
                for k, v in zip(free, idx, strict=True):
                    assignment[scope[k]] = v
        return assignment, log_max

    def _clique_table(self, i, factors, messages, batch) -> np.ndarray:
        """The product of clique ``i``'s factors and its children's messages, (B, *cards)."""
        scope = self.cliques[i]
        table = np.ones((batch,) + tuple(self.cards[v] for v in scope))
        for arr, fscope, is_batched in self._operands(
            i, factors, messages, skip_from=self.parent[i]
        ):
            table = table * _align(arr, fscope, scope, is_batched)
        return table


class _Plan:
    """One compiled contraction of a clique's operands onto a target (batch first)."""

    def __init__(self, refs, contraction, out, cards):
        self.refs = refs
        self.contraction = contraction
        self.shape = tuple(cards[l] for l in out[1:])
        present = set()
        if contraction is not None:
            present = {l for o in contraction.operands for l in o}
        self.missing = any(l not in present for l in out)
        self.view = tuple(cards[l] if l in present else 1 for l in out[1:])
        self.batch_present = 0 in present

    def __call__(self, factors, messages, batch: int) -> np.ndarray:
        if self.contraction is None:
            return np.ones((batch, *self.shape))
        arrays = [factors[r] if kind == "f" else messages[r] for kind, r in self.refs]
        res = self.contraction(*arrays)
        if self.missing:
            lead = batch if self.batch_present else 1
            res = np.broadcast_to(res.reshape((lead, *self.view)), (batch, *self.shape))
        return res


def _align(arr: np.ndarray, scope, target, batched: bool) -> np.ndarray:
    """View ``arr`` over ``scope`` broadcastable to (B, *target)."""
    order = [v for v in target if v in scope]
    perm = [scope.index(v) for v in order]
    if batched:
        arr = arr.transpose([0, *(1 + p for p in perm)])
        lead = [arr.shape[0]]
    else:
        arr = arr.transpose(perm)
        lead = [1]
    it = iter(arr.shape[1:] if batched else arr.shape)
    shape = lead + [next(it) if v in scope else 1 for v in target]
    return arr.reshape(shape)


def _normalise(msg: np.ndarray, reduce=np.add.reduce) -> tuple[np.ndarray, np.ndarray]:
    """Scale each batch row of ``msg`` to total (or max) 1; returns (scaled, log scale)."""
    if msg.ndim == 1:
        with np.errstate(divide="ignore"):
            return np.ones_like(msg), np.log(msg)
    total = reduce(msg.reshape(len(msg), -1), axis=1)
    safe = total + (total == 0)
    scaled = msg / safe.reshape((-1,) + (1,) * (msg.ndim - 1))
    with np.errstate(divide="ignore"):
        return scaled, np.log(total)


def _scaled(msg: np.ndarray) -> np.ndarray:
    """``msg`` with each batch row scaled to total 1 (:func:`_normalise` without the
    log scales)."""
    if msg.ndim == 1:
        return np.ones_like(msg)
    total = np.add.reduce(msg.reshape(len(msg), -1), axis=1)
    return msg / (total + (total == 0)).reshape((-1,) + (1,) * (msg.ndim - 1))


def _logsumexp(a: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """log of the sum of exp(a) over ``axes`` (-inf where every term is -inf)."""
    if not axes:
        return a
    peak = np.max(a, axis=axes, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - peak), axis=axes, keepdims=True)) + peak
    return np.squeeze(out, axis=axes)

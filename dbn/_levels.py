"""Junction-tree propagation batched by tree level: the static query path.

:meth:`JunctionTree.calibrate <dbn.junction_tree.JunctionTree.calibrate>` runs one
compiled contraction per message, a Python loop over the tree's 2 (C - 1) messages.
For a static network's query ("every marginal given this evidence") the tree is fixed
and only the factors change, so the whole pass can be laid out once as index maps over
one flat array holding every clique's table, and run as a handful of whole-array numpy
operations per *level* of the tree (cliques at the same depth exchange their messages
together).  The Python loop is over the tree's depth, not over its cliques: rooted at
the tree's centre, alarm's 27 cliques lie on the root's level and 7 below it.
:meth:`JunctionTree.query <dbn.junction_tree.JunctionTree.query>` picks this pass or
the message schedule by a cost model (a large clique is cheaper never materialised).

The pass is HUGIN's (Lauritzen & Spiegelhalter 1988; Koller & Friedman 2009, sec.
10.3.1): upward, each clique's table (its factors times its children's messages) is
summed onto the separator with its parent and multiplied into the parent; downward,
each child's table is multiplied by the ratio of its parent's new separator marginal
to the message it sent.  Messages are normalised per batch row (their log normalisers
add up to log Z, as in the Shafer-Shenoy pass) and 0 / 0 is 0 (a zero message entry
means the child's table is zero there too).

Layout: the flat array's cliques are in the tree's breadth-first order, so each level
is one contiguous slice; inside a clique entries are in C order over the clique's
variables.  Sums onto separators and node states are ``np.add.reduceat`` over entries
gathered in target order; products of several factors or children's messages are
gathers from one concatenated vector padded with a column of ones.
"""

from __future__ import annotations

from typing import NamedTuple

import networkx as nx
import numpy as np

__all__ = ["LevelPlan"]


class _Level(NamedTuple):
    """The index maps of one tree level d >= 1 (its cliques and their parents).

    Attributes
    ----------
    start, stop : int
        The level's cliques' slice of the flat table array.
    n_messages : int
        How many cliques the level holds (one message each to its parent).
    up_gather, up_starts : ndarray of int
        Flat entries of the level's cliques in separator order, and where each
        separator entry's run starts (``np.add.reduceat``): the upward messages.
    parent_start, parent_stop : int
        The slice of the level above (the parents' level).
    parent_take : ndarray of int, shape (parent_stop - parent_start, most children)
        For each of its entries, the message entries to multiply in (padding: the
        ones column after the messages).
    down_gather, down_starts : ndarray of int
        Parent entries in the order of the level's separator entries: the parents'
        separator marginals, downward.
    child_sep : ndarray of int, shape (stop - start,)
        Each of the level's entries' separator entry (index into the message vector).
    """

    start: int
    stop: int
    n_messages: int
    up_gather: np.ndarray
    up_starts: np.ndarray
    parent_start: int
    parent_stop: int
    parent_take: np.ndarray
    down_gather: np.ndarray
    down_starts: np.ndarray
    child_sep: np.ndarray


class LevelResult(NamedTuple):
    """A level-batched pass: log Z (B,) and every clique's table, flat (B, entries)
    (unnormalised beliefs after the downward pass; None after an upward-only pass)."""

    log_z: np.ndarray
    beliefs: np.ndarray | None
    plan: LevelPlan

    def marginals(self, scopes) -> list[np.ndarray]:
        """Normalised joint marginals (B, *cards) of ``scopes`` (tuples of variables,
        each within one clique; a full pass only), each read from the smallest clique
        that holds it; a zero row (impossible evidence) stays zero."""
        if self.beliefs is None:
            raise ValueError("marginals need a full pass (calibrate_levels with full=True)")
        return self.plan.marginals(self.beliefs, tuple(tuple(s) for s in scopes))


def _ravel(states: np.ndarray, positions: list[int], cards: list[int]) -> np.ndarray:
    """Flat C-order index over the variables at ``positions`` of the ``states`` rows."""
    if not positions:
        return np.zeros(states.shape[1], dtype=np.int64)
    return np.ravel_multi_index(tuple(states[p] for p in positions), cards).astype(np.int64)


def _gather_map(factors, rows: np.ndarray, n_entries: int) -> np.ndarray:
    """Which entry of the concatenated ``factors`` (plus a trailing ones entry) each of
    ``rows`` multiplies in: shape (len(rows), most factors of one entry).

    ``factors`` lists (flat entries of the home clique, the factor's entry at each);
    every entry of a factor occurs (a clique enumerates its scope's states)."""
    where = np.full(n_entries, -1, dtype=np.int64)
    where[rows] = np.arange(len(rows))
    count = np.zeros(len(rows), dtype=np.int64)
    for entries, _ in factors:
        count[where[entries]] += 1  # a factor's entries are distinct
    sizes = [int(idx.max()) + 1 for _, idx in factors]
    start = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
    take = np.full((len(rows), max(1, int(count.max(initial=0)))), start[-1], dtype=np.int64)
    count[:] = 0
    for (entries, idx), s in zip(factors, start, strict=False):
        r = where[entries]
        take[r, count[r]] = s + idx
        count[r] += 1
    return take


def _row_scale(values: np.ndarray) -> np.ndarray:
    """Each row's total, shape (B, 1) (0 for a zero row: impossible evidence)."""
    return values.sum(axis=1, keepdims=True)


def _runs(keys: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """A stable order of positions sorted by ``keys`` and where each key's run starts
    (every key in 0..n_keys-1 must occur)."""
    order = np.argsort(keys, kind="stable")
    starts = np.searchsorted(keys[order], np.arange(n_keys))
    return order.astype(np.int64), starts.astype(np.int64)


def _product(parts: list[np.ndarray], take: np.ndarray, batch: int | None) -> np.ndarray:
    """Product over ``take``'s columns of the concatenated ``parts`` (each (n,) if
    ``batch`` is None, else (B, n)) padded with a ones entry: shape (len(take),) or
    (B, len(take))."""
    ones = np.ones(1) if batch is None else np.ones((batch, 1))
    flat = np.concatenate([*parts, ones], axis=-1)
    out = np.take(flat, take[:, 0], axis=-1)
    for j in range(1, take.shape[1]):  # factors per entry: a few at most
        out *= np.take(flat, take[:, j], axis=-1)
    return out


class LevelPlan:
    """The level-batched pass of a :class:`~dbn.junction_tree.JunctionTree` for one
    pattern of present factors.

    Parameters
    ----------
    tree : JunctionTree
        The compiled tree (its cliques, factor assignment and breadth-first order).
    present : tuple of bool
        Which of the tree's factors are given (absent ones are all ones).
    """

    def __init__(self, tree, present: tuple[bool, ...]):
        # rooted at the tree's centre (the clique of least eccentricity): the fewest
        # levels, so the fewest Python iterations; breadth-first, so that each level
        # is contiguous in the flat array
        graph = nx.Graph()
        graph.add_nodes_from(range(len(tree.cliques)))
        graph.add_edges_from((c, p) for c, p in tree.parent.items() if p is not None)
        eccentricity = nx.eccentricity(graph)
        root = min(graph, key=lambda c: (eccentricity[c], tree.size(c)))
        parent: dict[int, int | None] = {root: None}
        order = [root]
        for a, b in nx.bfs_edges(graph, root):
            parent[b] = a
            order.append(b)
        position = {c: i for i, c in enumerate(order)}
        depth = {root: 0}
        for c in order[1:]:
            depth[c] = depth[parent[c]] + 1
        sizes = np.array([tree.size(c) for c in order], dtype=np.int64)
        offset = np.concatenate([[0], np.cumsum(sizes)])
        self.n_entries = int(offset[-1])
        self.offset = {c: int(offset[position[c]]) for c in order}
        self.size = {c: int(sizes[position[c]]) for c in order}
        self.root = root
        self._tree = tree
        self._states = {}  # each clique's entries' states, (variables, entries)
        for c in order:
            cards = [tree.cards[v] for v in tree.cliques[c]]
            self._states[c] = np.indices(cards).reshape(len(cards), -1)
        index_in = self._index_in

        # factors: each clique entry's product of its present factors' entries, the
        # tables (no batch axis) once for all rows, the batched factors (evidence,
        # likelihoods) per row and only where a clique holds one
        index = {}  # factor -> (entries of its home clique, entries of the factor)
        for k, given in enumerate(present):
            if given:
                c = tree.assignment[k]
                entries = self.offset[c] + np.arange(self.size[c])
                index[k] = (entries, index_in(c, tree.scopes[k]))
        self.tables = [k for k in index if not tree.batched[k]]
        self.batched = [k for k in index if tree.batched[k]]
        self.table_take = _gather_map(
            [index[k] for k in self.tables], np.arange(self.n_entries), self.n_entries
        )
        homes = [index[k][0] for k in self.batched]
        rows = np.unique(np.concatenate(homes)) if homes else np.zeros(0, dtype=np.int64)
        self.batched_rows = rows
        self.batched_take = _gather_map([index[k] for k in self.batched], rows, self.n_entries)

        # levels 1..depth: upward and downward index maps
        self.levels: list[_Level] = []
        n_levels = max(depth.values()) + 1
        for d in range(1, n_levels):
            cliques = [c for c in order if depth[c] == d]
            up_keys, down_keys, down_pos, child_sep = [], [], [], []
            incoming: dict[int, list[np.ndarray]] = {}
            n_sep = 0
            for c in cliques:
                p = parent[c]
                assert p is not None  # every clique below the root has a parent
                sep = tree.separator(c, p)
                size = int(np.prod([tree.cards[v] for v in sep], dtype=np.int64))
                ci, pi = index_in(c, sep) + n_sep, index_in(p, sep) + n_sep
                up_keys.append(ci)
                child_sep.append(ci)
                down_keys.append(pi)
                down_pos.append(self.offset[p] + np.arange(self.size[p]))
                incoming.setdefault(p, []).append(pi)
                n_sep += size
            keys = np.concatenate(up_keys)
            first = self.offset[cliques[0]]
            up_order, up_starts = _runs(keys, n_sep)
            dkeys = np.concatenate(down_keys)
            down_order, down_starts = _runs(dkeys, n_sep)
            # the parents' level is one slice; a parent without children here (or
            # several) multiplies by the ones column (padding)
            above = [c for c in order if depth[c] == d - 1]
            parent_start = self.offset[above[0]]
            parent_stop = self.offset[above[-1]] + self.size[above[-1]]
            width = max(len(v) for v in incoming.values())
            parent_take = np.full((parent_stop - parent_start, width), n_sep, dtype=np.int64)
            for p, received in incoming.items():
                span = slice(
                    self.offset[p] - parent_start, self.offset[p] - parent_start + self.size[p]
                )
                for j, idx in enumerate(received):
                    parent_take[span, j] = idx
            self.levels.append(
                _Level(
                    start=first,
                    stop=first + len(keys),
                    n_messages=len(cliques),
                    up_gather=first + up_order,
                    up_starts=up_starts,
                    parent_start=parent_start,
                    parent_stop=parent_stop,
                    parent_take=parent_take,
                    down_gather=np.concatenate(down_pos)[down_order],
                    down_starts=down_starts,
                    child_sep=np.concatenate(child_sep),
                )
            )
        self._marginal_maps: dict = {}

    def _index_in(self, c: int, variables) -> np.ndarray:
        """For every entry of clique ``c``, its flat index over ``variables`` (C order)."""
        tree = self._tree
        scope = tree.cliques[c]
        return _ravel(
            self._states[c], [scope.index(v) for v in variables], [tree.cards[v] for v in variables]
        )

    def cost(self, full: bool) -> tuple[int, int]:
        """numpy calls of a pass (``full``: both directions and the node marginals) and
        array elements touched per batch row: the cost model of
        :meth:`JunctionTree.query <dbn.junction_tree.JunctionTree.query>`."""
        calls = 4 + 2 * self.table_take.shape[1] + 2 * self.batched_take.shape[1]
        elements = self.n_entries + self.batched_take.size
        for level in self.levels:
            width = level.parent_take.shape[1]
            calls += 8 + 2 * width
            elements += 2 * len(level.up_gather)
            elements += 2 * width * (level.parent_stop - level.parent_start)
            if full:
                calls += 8
                elements += 2 * len(level.down_gather) + 2 * (level.stop - level.start)
        if full:
            calls += 5
            elements += 2 * self.n_entries
        return calls, elements

    # -------------------------------------------------------------- the pass
    def _potentials(self, factors, batch: int) -> np.ndarray:
        """(B, entries): each clique entry's product of its factors."""
        base = _product([factors[k].ravel() for k in self.tables], self.table_take, None)
        table = np.repeat(base[None], batch, axis=0)
        if self.batched:
            parts = [factors[k].reshape(len(factors[k]), -1) for k in self.batched]
            if any(len(f) != batch for f in parts):  # a batched factor given for one row
                parts = [np.broadcast_to(f, (batch, f.shape[1])) for f in parts]
            table[:, self.batched_rows] *= _product(parts, self.batched_take, batch)
        return table

    def run(self, factors, batch: int, full: bool = True) -> LevelResult:
        """The upward pass (log Z), and the downward pass if ``full``.

        Parameters
        ----------
        factors : list of ndarray or None
            As for :meth:`JunctionTree.calibrate`; None exactly where ``present`` is False.
        batch : int
            B, the number of batch rows.
        full : bool
            Also the downward pass (the beliefs).

        Returns
        -------
        LevelResult
        """
        table = self._potentials(factors, batch)
        log_z = np.zeros(batch)
        sent = []  # the upward messages, a zero entry replaced by 1 (see below)
        for level in reversed(self.levels):
            n_sep = len(level.up_starts)
            msg = np.ones((batch, n_sep + 1))  # the last column pads parent_take
            gathered = np.take(table, level.up_gather, axis=1)
            np.add.reduceat(gathered, level.up_starts, axis=1, out=msg[:, :n_sep])
            # one scale per row for the whole level (not one per message): any positive
            # scale is exact once its log is added to log Z, once per message divided
            scale = _row_scale(msg[:, :n_sep])
            with np.errstate(divide="ignore"):
                log_z += level.n_messages * np.log(scale[:, 0])
            msg[:, :n_sep] /= scale + (scale == 0)
            take = level.parent_take
            parents = table[:, level.parent_start : level.parent_stop]
            for j in range(take.shape[1]):  # children per parent: a few at most
                parents *= np.take(msg, take[:, j], axis=1)
            msg[:, :n_sep] += msg[:, :n_sep] == 0
            sent.append(msg[:, :n_sep])
        root = table[:, self.offset[self.root] : self.offset[self.root] + self.size[self.root]]
        with np.errstate(divide="ignore"):
            log_z += np.log(root.sum(axis=1))
        if not full:
            return LevelResult(log_z, None, self)
        for level, msg in zip(self.levels, reversed(sent), strict=True):
            gathered = np.take(table, level.down_gather, axis=1)
            new = np.add.reduceat(gathered, level.down_starts, axis=1)
            scale = _row_scale(new)
            new /= scale + (scale == 0)
            # where the child sent 0 the parent's table is 0, so the new marginal is 0
            # too: dividing by 1 there (the replaced zero) gives 0 / 0 = 0
            new /= msg
            table[:, level.start : level.stop] *= np.take(new, level.child_sep, axis=1)
        return LevelResult(log_z, table, self)

    def marginals(self, beliefs: np.ndarray, scopes: tuple[tuple[str, ...], ...]) -> list:
        """Normalised joint marginals (B, *cards of scope) of ``scopes`` (each within one
        clique: single nodes, families) from a full pass's flat ``beliefs`` (see
        :meth:`LevelResult.marginals`): each scope's home clique's entries summed by the
        scope's joint state, one gather and ``reduceat`` for all scopes together."""
        maps = self._marginal_maps.get(scopes)
        if maps is None:
            tree = self._tree
            keys, entries, sizes, shapes = [], [], [], []
            n_cells = 0
            for scope in scopes:
                c = tree.clique_of(scope)
                shape = [tree.cards[v] for v in scope]
                keys.append(self._index_in(c, scope) + n_cells)
                entries.append(self.offset[c] + np.arange(self.size[c]))
                sizes.append(int(np.prod(shape, dtype=np.int64)))
                shapes.append(tuple(shape))
                n_cells += sizes[-1]
            order, starts = _runs(np.concatenate(keys), n_cells)
            counts = np.array(sizes, dtype=np.int64)
            scope_starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            maps = (np.concatenate(entries)[order], starts, scope_starts, counts, shapes)
            self._marginal_maps[scopes] = maps
        gather, starts, scope_starts, counts, shapes = maps
        cells = np.add.reduceat(np.take(beliefs, gather, axis=1), starts, axis=1).astype(
            float, copy=False
        )
        total = np.add.reduceat(cells, scope_starts, axis=1)
        cells /= np.repeat(total + (total == 0), counts, axis=1)
        batch = len(beliefs)
        return [
            cells[:, a : a + n].reshape(batch, *shape)
            for a, n, shape in zip(scope_starts, counts, shapes, strict=True)
        ]

"""Brute-force inference by enumerating the full joint: the test oracle.

Independent of the junction tree on purpose: it builds the logarithm of the joint
distribution of every hidden discrete variable as one dense array (the sum of the
CPDs' log-tables broadcast to the full shape, with the evidence sliced in) and answers
every query from that array.  It is exponential in the number of hidden variables,
so it is meant for small networks (about 12 nodes of 2-4 states, ~16 million joint
entries at most), where it is exact to round-off (1e-12 and better) because it works
in log space and normalises with one log-sum-exp.

Queries: all single-node marginals, the joint posterior of any set of nodes,
``log P(evidence)``, and the most probable explanation (MPE).  Evidence is hard
(``{node: state index}``), soft (likelihood vectors), and continuous (observations of
continuous leaf CPDs, entered through their ``log_likelihood``).

It uses only the CPD attributes ``child``, ``parents``, ``parent_cards`` and either
``table`` (P, card) and ``card`` (discrete) or ``log_likelihood(values) -> (N, P)``
(continuous leaves), never concrete CPD classes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from .errors import EvidenceError, ParameterError, ZeroProbabilityError

__all__ = ["Enumeration", "MPEResult"]

#: Refuse joints larger than this many entries (about 1 GiB of float64).
MAX_JOINT_SIZE = 1 << 27


class MPEResult(NamedTuple):
    """The most probable explanation.

    Attributes
    ----------
    assignment : dict of str -> int
        A state index for every discrete node (observed nodes at their evidence).
    log_probability : float
        ``log P(assignment, evidence)``, the log joint of the assignment with the
        evidence (soft and continuous evidence included); subtract
        :meth:`Enumeration.log_probability` for the posterior ``log P(assignment | e)``.
    """

    assignment: dict[str, int]
    log_probability: float


def _is_discrete(cpd: Any) -> bool:
    # A CPD declares itself (CPD.discrete); a duck-typed object with a table is discrete.
    return bool(getattr(cpd, "discrete", hasattr(cpd, "table")))


class Enumeration:
    """Exact inference by enumeration of the joint distribution.

    Parameters
    ----------
    cpds : sequence of CPD
        One CPD per node.  Discrete CPDs need ``child``, ``parents``,
        ``parent_cards``, ``card`` and ``table`` of shape (P, card) (P parent
        configurations, row-major over the parents, the last fastest).  Continuous
        CPDs (no ``table``) must be leaves and need ``log_likelihood(values)`` of
        shape (N, P).
    cards : mapping of str -> int, optional
        Cardinalities of the discrete nodes; by default read from the CPDs, and
        checked against them when given.

    Raises
    ------
    ParameterError
        If a node has two CPDs, a parent is unknown or continuous, cardinalities
        disagree, a table has the wrong shape, or the graph has a cycle.

    Notes
    -----
    With hidden variables :math:`H`, evidence :math:`e` and soft evidence
    :math:`\\lambda`, the array built is

    .. math:: L(h) = \\sum_X \\log P(x \\mid \\mathrm{pa}(x)) + \\sum_Y \\log p(y \\mid
              \\mathrm{pa}(y)) + \\sum_Z \\log \\lambda_Z(z)

    over discrete nodes :math:`X` (evidence fixed), observed continuous leaves
    :math:`Y`, and soft-evidence nodes :math:`Z`.  Then :math:`\\log P(e) =
    \\operatorname{logsumexp}_h L(h)`, marginals are sums of :math:`\\exp(L - \\log P(e))`
    and the MPE is :math:`\\arg\\max_h L(h)`.

    Examples
    --------
    >>> from dbn.cpds import TabularCPD
    >>> rain = TabularCPD("rain", [0.8, 0.2])
    >>> wet = TabularCPD("wet", [[0.9, 0.1], [0.2, 0.8]], ["rain"], [2])
    >>> Enumeration([rain, wet]).marginals({"wet": 1})["rain"].round(4)
    array([0.3333, 0.6667])
    """

    def __init__(self, cpds: Sequence[Any], cards: Mapping[str, int] | None = None):
        self.cpds = list(cpds)
        discrete = [c for c in self.cpds if _is_discrete(c)]
        continuous = [c for c in self.cpds if not _is_discrete(c)]
        names = [c.child for c in self.cpds]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ParameterError(f"node '{dup}' has more than one CPD")
        #: discrete node names, in the order of the joint's axes
        self.nodes: tuple[str, ...] = tuple(c.child for c in discrete)
        self.continuous: tuple[str, ...] = tuple(c.child for c in continuous)
        self.cards: dict[str, int] = {c.child: int(c.card) for c in discrete}
        for name, card in (cards or {}).items():
            if name in self.cards and self.cards[name] != int(card):
                raise ParameterError(
                    f"cards['{name}'] = {card} but its CPD has {self.cards[name]} states"
                )
        self._axis = {n: i for i, n in enumerate(self.nodes)}
        for cpd in self.cpds:
            for parent, pcard in zip(cpd.parents, cpd.parent_cards, strict=True):
                if parent not in self.cards:
                    what = "continuous" if parent in self.continuous else "unknown"
                    raise ParameterError(
                        f"CPD of '{cpd.child}': parent '{parent}' is {what} (parents must be "
                        "discrete nodes with a CPD)"
                    )
                if self.cards[parent] != pcard:
                    raise ParameterError(
                        f"CPD of '{cpd.child}': parent '{parent}' has {self.cards[parent]} "
                        f"states, the CPD assumes {pcard}"
                    )
        self._check_acyclic()
        with np.errstate(divide="ignore"):
            self._log_tables = {
                c.child: np.log(
                    np.asarray(c.table, dtype=float).reshape(tuple(c.parent_cards) + (c.card,))
                )
                for c in discrete
            }
        self._by_child = {c.child: c for c in self.cpds}

    def _check_acyclic(self) -> None:
        parents = {c.child: set(c.parents) for c in self.cpds}
        done: set[str] = set()
        while len(done) < len(parents):
            ready = [n for n, ps in parents.items() if n not in done and ps <= done]
            if not ready:
                cycle = sorted(n for n in parents if n not in done)
                raise ParameterError(f"the network has a directed cycle among {cycle}")
            done.update(ready)

    # ------------------------------------------------------------------ evidence
    def _split_evidence(
        self, evidence: Mapping[str, Any] | None
    ) -> tuple[dict[str, int], dict[str, np.ndarray]]:
        hard: dict[str, int] = {}
        observed: dict[str, np.ndarray] = {}
        for node, value in (evidence or {}).items():
            if node in self.cards:
                if value is None:
                    continue
                try:
                    index = int(value)
                except (TypeError, ValueError):
                    raise EvidenceError(
                        f"evidence['{node}'] = {value!r}: a discrete node needs a state index"
                    ) from None
                if index != value:
                    raise EvidenceError(f"evidence['{node}'] = {value!r} is not a state index")
                if index < 0:  # -1 means unobserved, as in sequences
                    continue
                if index >= self.cards[node]:
                    raise EvidenceError(
                        f"evidence['{node}'] = {index}, but '{node}' has {self.cards[node]} states"
                    )
                hard[node] = index
            elif node in self.continuous:
                observed[node] = np.asarray(value, dtype=float)
            else:
                raise EvidenceError(f"evidence names unknown node '{node}'")
        return hard, observed

    def _soft(self, soft: Mapping[str, Any] | None) -> dict[str, np.ndarray]:
        out = {}
        for node, vec in (soft or {}).items():
            if node not in self.cards:
                raise EvidenceError(f"soft evidence names unknown or continuous node '{node}'")
            vec = np.asarray(vec, dtype=float)
            if vec.shape != (self.cards[node],) or np.any(vec < 0) or not np.all(np.isfinite(vec)):
                raise EvidenceError(
                    f"soft evidence of '{node}' must be {self.cards[node]} non-negative "
                    f"likelihoods, got {vec.tolist()}"
                )
            out[node] = vec
        return out

    # ------------------------------------------------------------------ the joint
    def _place(self, log_values: np.ndarray, variables: Sequence[str], hard: Mapping[str, int]):
        """Slice the evidence into a log-table over ``variables`` and reshape it so that it
        broadcasts against the joint (size-1 axes for observed and absent variables)."""
        index = tuple(slice(hard[v], hard[v] + 1) if v in hard else slice(None) for v in variables)
        log_values = log_values[index]
        axes = [self._axis[v] for v in variables]
        order = np.argsort(axes)
        log_values = log_values.transpose(order)
        shape = [1] * len(self.nodes)
        for j, k in enumerate(order):
            shape[axes[k]] = log_values.shape[j]
        return log_values.reshape(shape)

    def log_joint(
        self, evidence: Mapping[str, Any] | None = None, soft: Mapping[str, Any] | None = None
    ) -> np.ndarray:
        """``log P(h, e)`` over the discrete nodes.

        Returns
        -------
        L : ndarray, one axis per node of :attr:`nodes`
            Hidden nodes have full axes, observed nodes size-1 axes (at their value).
        """
        hard, observed = self._split_evidence(evidence)
        soft = self._soft(soft)
        shape = tuple(1 if n in hard else self.cards[n] for n in self.nodes)
        size = int(np.prod(shape, dtype=np.int64))
        if size > MAX_JOINT_SIZE:
            raise ParameterError(
                f"the joint of {len(self.nodes) - len(hard)} hidden nodes has {size} entries; "
                f"enumeration is for small networks (at most {MAX_JOINT_SIZE})"
            )
        L = np.zeros(shape)
        for cpd in self.cpds:
            if cpd.child in self._log_tables:
                family = tuple(cpd.parents) + (cpd.child,)
                L = L + self._place(self._log_tables[cpd.child], family, hard)
            elif cpd.child in observed:
                values = observed[cpd.child]
                ll = np.asarray(cpd.log_likelihood(values[None] if values.ndim < 2 else values))
                if ll.shape[0] != 1:
                    raise EvidenceError(
                        f"evidence['{cpd.child}'] must be one observation, got {values.shape}"
                    )
                ll = ll.reshape(tuple(cpd.parent_cards))
                L = L + self._place(ll, cpd.parents, hard)
            # an unobserved continuous leaf integrates to 1 and adds nothing
        with np.errstate(divide="ignore"):
            for node, vec in soft.items():
                L = L + self._place(np.log(vec), (node,), hard)
        return L

    def _posterior(self, evidence, soft) -> tuple[np.ndarray, float, dict[str, int]]:
        L = self.log_joint(evidence, soft)
        log_z = _logsumexp(L)
        if not np.isfinite(log_z):
            raise self._zero_error(evidence, soft)
        hard, _ = self._split_evidence(evidence)
        return np.exp(L - log_z), log_z, hard

    def _zero_error(self, evidence, soft) -> ZeroProbabilityError:
        # Name the first piece of evidence that makes the probability vanish.
        items = list((evidence or {}).items())
        for k in range(1, len(items) + 1):
            if not np.isfinite(_logsumexp(self.log_joint(dict(items[:k])))):
                node = items[k - 1][0]
                return ZeroProbabilityError(
                    f"the evidence has probability zero (impossible at node '{node}' given "
                    f"{dict(items[: k - 1])})",
                    node=node,
                )
        node = next(iter(soft or {}), None)
        return ZeroProbabilityError(
            f"the evidence has probability zero (soft evidence on '{node}')", node=node
        )

    # ------------------------------------------------------------------ queries
    def log_probability(
        self, evidence: Mapping[str, Any] | None = None, soft: Mapping[str, Any] | None = None
    ) -> float:
        """``log P(evidence)`` (times the soft likelihoods, summed over the hidden nodes).

        Returns ``-inf`` for impossible evidence (no error: a probability of zero is a
        valid answer to this query).
        """
        return float(_logsumexp(self.log_joint(evidence, soft)))

    def marginals(
        self, evidence: Mapping[str, Any] | None = None, soft: Mapping[str, Any] | None = None
    ) -> dict[str, np.ndarray]:
        """Posterior marginal of every discrete node.

        Parameters
        ----------
        evidence : mapping, optional
            ``{node: state index}`` for discrete nodes (``-1`` or None = unobserved),
            ``{node: vector (dim,)}`` for continuous leaves.
        soft : mapping, optional
            ``{node: likelihoods (card,)}``: virtual evidence multiplied into the joint.

        Returns
        -------
        dict of str -> ndarray, shape (card,)
            Observed nodes get a one-hot vector.

        Raises
        ------
        ZeroProbabilityError
            If the evidence is impossible (naming the node at which it becomes so).
        """
        post, _, hard = self._posterior(evidence, soft)
        out = {}
        all_axes = tuple(range(len(self.nodes)))
        for i, node in enumerate(self.nodes):
            if node in hard:
                out[node] = np.eye(self.cards[node])[hard[node]]
            else:
                out[node] = post.sum(axis=all_axes[:i] + all_axes[i + 1 :])
        return out

    def joint(
        self,
        nodes: Sequence[str],
        evidence: Mapping[str, Any] | None = None,
        soft: Mapping[str, Any] | None = None,
    ) -> np.ndarray:
        """Joint posterior ``P(nodes | evidence)``.

        Returns
        -------
        ndarray, shape (card(nodes[0]), card(nodes[1]), ...)
            Axes in the order of ``nodes``; an observed node's axis is zero except at
            its value.
        """
        nodes = list(nodes)
        for n in nodes:
            if n not in self.cards:
                raise EvidenceError(f"joint: unknown or continuous node '{n}'")
        if len(set(nodes)) != len(nodes):
            raise EvidenceError(f"joint: a node repeats in {nodes}")
        post, _, hard = self._posterior(evidence, soft)
        keep = [self._axis[n] for n in nodes]
        drop = tuple(i for i in range(len(self.nodes)) if i not in keep)
        small = post.sum(axis=drop)  # axes in increasing _axis order
        small = small.transpose(np.argsort(np.argsort(keep)))  # into the order of `nodes`
        out = np.zeros([self.cards[n] for n in nodes])
        out[tuple(slice(hard[n], hard[n] + 1) if n in hard else slice(None) for n in nodes)] = small
        return out

    def mpe(
        self, evidence: Mapping[str, Any] | None = None, soft: Mapping[str, Any] | None = None
    ) -> MPEResult:
        """The most probable joint assignment of the hidden discrete nodes.

        Returns
        -------
        MPEResult
            ``(assignment, log_probability)``: a state for every discrete node and
            ``log P(assignment, evidence)``.  Ties go to the first assignment in
            row-major order over :attr:`nodes`.

        Raises
        ------
        ZeroProbabilityError
            If the evidence is impossible.
        """
        L = self.log_joint(evidence, soft)
        flat = int(np.argmax(L))
        best = float(L.flat[flat])
        if not np.isfinite(best):
            raise self._zero_error(evidence, soft)
        hard, _ = self._split_evidence(evidence)
        index = np.unravel_index(flat, L.shape)
        assignment = {
            n: hard[n] if n in hard else int(i) for n, i in zip(self.nodes, index, strict=True)
        }
        return MPEResult(assignment, best)


def _logsumexp(a: np.ndarray) -> float:
    peak = np.max(a)
    if not np.isfinite(peak):
        return float(peak)
    return float(peak + np.log(np.sum(np.exp(a - peak))))

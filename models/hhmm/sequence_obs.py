"""Sequence observations: constant attributes of a whole sequence (the object class),
entered once, on the choice of the top-level state they inform.

DESIGN.md, "The paper's recogniser": a constant attribute observed in every frame
multiplies its evidence by the sequence length, so that an unseen task/object pair
becomes impossible (the every-frame table is learned from frame counts, ~100 per
sequence).  Here the attribute o is a child of the top-level choice instead: every time
the top level enters a state k that the attribute depends on, o is drawn from
P(o | k); states it does not depend on (APPRH, RETRT) contribute nothing.  With
P(o | k) learned from one count per training sequence and Dirichlet smoothing, an
unseen pair costs a bounded factor (a few nats), not ~100 x log P per frame.

Entering o "at each entry into k" is done without new nodes, by an
h-transform of the top level's tables (Doob's h-transform of a Markov chain): with
l(k) = P(o | k) (1 for independent states) and h(i) the expected product of the
factors still to come from state i,

    h(i) = end(i) + (1 - end(i)) * [sum_{j != i} A(i, j) l(j) h(j) + A(i, i) h(i)],

the tables become A'(i, j) = A(i, j) l(j) h(j) / h(i) (j != i; self transitions are
no new entry and keep A(i, i)), and every start or restart row
pi'(j) ~ pi(j) l(j) h(j).  The path probabilities are then P(path) times the product
of the factors of its entries, normalised: the posteriors of every level, the
Viterbi path and the sequence's task are those of the model with o observed, up to
the factor of entries still to come for sequences cut before a task is entered (it is
averaged in); tests/test_recognizer.py checks this where the task is chosen at the
first frame.  That holds when h solves its equation, so that every row sums to one
after the transform: the case of specs/activity.yaml (a grammar that ends in an
absorbing RETRT, no finish flag, no ``restart_after_child``).  With a finish flag or
``restart_after_child`` the rows are renormalised below, which divides each path by
a factor per entry: an approximation, not checked against a reference (an exact
alternative would enter the entry factor as a likelihood on (Q^1_t, Q^1_{t-1},
F^2_{t-1}) in the engine).  Sequences are grouped by value, one
inference per group, because the engine shares its tables over a batch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import dbn
import dbn.cpds

from .layout import Row, f_layout, q_layout
from .spec import HHMMStructure

__all__ = [
    "SequenceObservation",
    "parse_sequence_observations",
    "sequence_value",
    "entry_factors",
    "modulated_cpds",
    "modulated_model",
    "modulated_dbn",
]

_KEYS = {"column", "states", "informs", "independent_of", "prior", "table", "description"}


@dataclass
class SequenceObservation:
    """A discrete attribute constant over a sequence, a child of the top-level choice.

    Attributes
    ----------
    name : str
    column : str
        The data column holding it (the same value in every frame).
    states : tuple of str
    level : str
        The level it informs (the top level).
    independent_of : tuple of str
        States of that level it does not depend on (factor 1).
    prior : float
        Dirichlet pseudo-count per entry of P(o | k).
    table : dict of str -> list of float, optional
        ``{k: P(o | k) over states}``, learned by :meth:`fit`.
    """

    name: str
    column: str
    states: tuple[str, ...]
    level: str
    independent_of: tuple[str, ...] = ()
    prior: float = 0.5
    table: dict[str, list[float]] | None = None

    def fit(self, weights: np.ndarray, values: Sequence[int], level_states: Sequence[str]):
        """P(o | k) from one (expected) count per sequence.

        Parameters
        ----------
        weights : ndarray, shape (n, K)
            Posterior of each sequence's choice over the level's states (rows need not
            sum to 1; independent states are ignored).
        values : sequence of int, length n
            The attribute's state index per sequence (-1: missing, skipped).
        level_states : sequence of str
        """
        counts = np.zeros((len(level_states), len(self.states)))
        for w, v in zip(weights, values, strict=True):
            if v >= 0:
                counts[:, v] += w
        counts += self.prior
        table = counts / counts.sum(axis=1, keepdims=True)
        self.table = {
            k: table[i].tolist() for i, k in enumerate(level_states) if k not in self.independent_of
        }
        return self

    def to_spec(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "column": self.column,
            "states": list(self.states),
            "informs": self.level,
            "independent_of": list(self.independent_of),
            "prior": self.prior,
        }
        if self.table is not None:
            out["table"] = {k: list(map(float, v)) for k, v in self.table.items()}
        return out


def parse_sequence_observations(
    raw: Any, structure: HHMMStructure, source: str | None = None
) -> list[SequenceObservation]:
    """Read the spec's ``sequence_observations`` section (docs/hhmm_spec.md).

    Raises
    ------
    dbn.errors.SpecError
        With the YAML path of the first problem.
    """

    def fail(path: str, message: str):
        raise dbn.errors.SpecError(f"sequence_observations{path}", message, source)

    if raw is None:
        return []
    if not isinstance(raw, Mapping):
        fail("", "expected a mapping of attribute names to their declarations")
    top = structure.levels[0]
    taken = {lv.name for lv in structure.levels} | {ob.name for ob in structure.observations}
    out = []
    for name, body in raw.items():
        path = f".{name}"
        if str(name) in taken:
            fail(path, "name already used by a level or an observation node")
        if not isinstance(body, Mapping):
            fail(path, "expected a mapping (column, states, informs, ...)")
        extra = sorted(set(body) - _KEYS)
        if extra:
            fail(f"{path}.{extra[0]}", f"unknown key (expected one of {sorted(_KEYS)})")
        states = body.get("states")
        if not isinstance(states, Sequence) or isinstance(states, str) or not states:
            fail(f"{path}.states", "expected a non-empty list of state names")
        states = tuple(str(s) for s in states)
        level = body.get("informs", top.name)
        if level != top.name:
            fail(
                f"{path}.informs",
                f"only the top level ({top.name!r}) can be informed, got {level!r}",
            )
        indep = tuple(str(s) for s in body.get("independent_of", ()))
        unknown = [s for s in indep if s not in top.states]
        if unknown:
            fail(f"{path}.independent_of", f"unknown state {unknown[0]!r} of level {top.name!r}")
        prior = dbn.validate.number(
            body.get("prior", 0.5), f"sequence_observations{path}.prior", source, positive=True
        )
        table = body.get("table")
        if table is not None:
            if not isinstance(table, Mapping):
                fail(f"{path}.table", "expected {state: [P(value | state) ...]}")
            for k, row in table.items():
                if str(k) not in top.states:
                    fail(f"{path}.table.{k}", f"unknown state of level {top.name!r}")
                try:
                    arr = np.asarray(row, dtype=float)
                except (TypeError, ValueError, OverflowError):
                    arr = np.full(0, np.nan)
                if (
                    arr.shape != (len(states),)
                    or not np.all(np.isfinite(arr))
                    or np.any(arr < 0)
                    or abs(arr.sum() - 1) > 1e-6
                ):
                    fail(f"{path}.table.{k}", f"expected {len(states)} probabilities summing to 1")
            table = {str(k): [float(x) for x in v] for k, v in table.items()}
        out.append(
            SequenceObservation(
                str(name),
                str(body.get("column", name)),
                states,
                level,
                indep,
                float(prior),
                table,
            )
        )
    return out


def sequence_value(seq: Mapping[str, Any], obs: SequenceObservation) -> int:
    """The attribute's state index in a sequence (-1 if the column is absent or empty).

    Raises
    ------
    dbn.errors.EvidenceError
        For an unknown state or a column whose value changes within the sequence.
    """
    if obs.column not in seq or seq[obs.column] is None:
        return -1
    values = {
        str(v)
        for v in np.asarray(seq[obs.column], dtype=object).reshape(-1)
        if not (v is None or v == "" or (isinstance(v, float) and np.isnan(v)))
    }
    if not values:
        return -1
    if len(values) > 1:
        raise dbn.errors.EvidenceError(
            f"column '{obs.column}' ({obs.name}) must hold one value per sequence, "
            f"got {sorted(values)}"
        )
    (value,) = values
    if value not in obs.states:
        raise dbn.errors.EvidenceError(
            f"column '{obs.column}': unknown state {value!r} (expected one of {list(obs.states)})"
        )
    return obs.states.index(value)


def entry_factors(
    observations: Sequence[SequenceObservation], values: Sequence[int], level_states: Sequence[str]
) -> np.ndarray | None:
    """l(k) = prod over attributes of P(o | k) (1 for independent states and missing
    values), shape (K,); None when nothing is observed."""
    l = np.ones(len(level_states))
    seen = False
    for obs, v in zip(observations, values, strict=True):
        if v < 0 or obs.table is None:
            continue
        seen = True
        for i, k in enumerate(level_states):
            if k in obs.table:
                l[i] *= obs.table[k][v]
    return l if seen else None


def _h(trans: np.ndarray, end: np.ndarray | None, l: np.ndarray) -> np.ndarray:
    """Expected product of the entry factors still to come from each state."""
    K = len(l)
    stay = np.diag(trans).copy()
    off = trans * (1.0 - np.eye(K))
    e = np.zeros(K) if end is None else end
    h = np.ones(K)
    for _ in range(10 * K + 10):  # a DAG converges in its depth; cycles geometrically
        inner = off @ (l * h)
        with np.errstate(invalid="ignore", divide="ignore"):
            new = np.where(
                stay < 1.0,
                (e + (1.0 - e) * inner) / (1.0 - (1.0 - e) * stay),
                1.0,  # absorbing: no entry ever follows
            )
        if np.allclose(new, h, rtol=1e-13, atol=0.0):
            h = new
            break
        h = new
    return np.maximum(h, 1e-300)


def modulated_cpds(model, l: np.ndarray) -> tuple[Any, Any]:
    """The top level's (transition, slice-0) CPDs with entries into k weighted by l(k).

    Parameters
    ----------
    model : HHMM
        A fitted model (its compiled DBN holds the learned tables).
    l : ndarray, shape (K,)
        Entry factor per top-level state (> 0 where the state is possible).

    Returns
    -------
    (TabularCPD, TabularCPD)
        The top level's transition and slice-0 CPDs for :meth:`HHMM.with_cpds`
        (:func:`modulated_model` makes that model).
    """
    s: HHMMStructure = model.structure
    top = s.levels[0]
    net = model.dbn
    cpd, cpd0 = net.cpds[top.name], net.initial_cpds[top.name]
    layout = q_layout(s, 0)
    table = np.array(cpd.table, dtype=float)
    # the rows used when the child finished and the top did not, per previous state
    trans = table[[layout.transition_row(0, i) for i in range(top.card)]]
    if s.top_finish:
        f = f_layout(s, 0)
        end = np.asarray(net.cpds[f.node].table)[[f.end_row(0, i) for i in range(top.card)], 1]
    elif top.restart_after_child:
        end = np.ones(top.card)  # every finished child restarts: every step is an entry
    else:
        end = None
    h = _h(trans, end, l)
    lh = l * h
    for r, (kind, _, i) in enumerate(layout.rows()):
        if kind is Row.COPY:
            continue  # the child is still running: no entry
        row = table[r]
        if kind is Row.RESTART:
            new = row * lh
        else:  # a transition from i: a self transition is no new entry
            new = row * lh / h[i]
            new[i] = row[i]
        total = new.sum()
        table[r] = new / total if total > 0 else row
    init = np.array(cpd0.table, dtype=float) * lh
    init /= init.sum(axis=1, keepdims=True)
    kw = dict(fixed=cpd.fixed, tie=cpd.tie, prior=cpd.prior, frozen=cpd.frozen)
    new_cpd = dbn.cpds.TabularCPD(top.name, table, cpd.parents, cpd.parent_cards, **kw)
    kw0 = dict(fixed=cpd0.fixed, tie=cpd0.tie, prior=cpd0.prior, frozen=cpd0.frozen)
    new_cpd0 = dbn.cpds.TabularCPD(top.name, init, cpd0.parents, cpd0.parent_cards, **kw0)
    return new_cpd, new_cpd0


def modulated_model(model, l: np.ndarray):
    """A new model whose top level enters k weighted by l(k) (:func:`modulated_cpds`);
    ``model`` is unchanged.

    Parameters
    ----------
    model : HHMM
    l : ndarray, shape (K,)

    Returns
    -------
    HHMM
    """
    top = model.structure.levels[0].name
    cpd, cpd0 = modulated_cpds(model, l)
    return model.with_cpds({top: cpd}, initial_cpds={top: cpd0})


def modulated_dbn(model, l: np.ndarray):
    """The compiled DBN (a ``dbn.DynamicBayesianNetwork``) of
    :func:`modulated_model` alone, with the same arguments: what the online filter
    runs, without the copy of the model's structure and features that is most of
    that model's cost."""
    top = model.structure.levels[0].name
    cpd, cpd0 = modulated_cpds(model, l)
    return model.dbn.with_cpds({top: cpd}, {top: cpd0})

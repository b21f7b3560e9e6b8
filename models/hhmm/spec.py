"""Parsing and validation of ``kind: hhmm`` specs into plain parameter arrays.

A parsed spec is an :class:`HHMMStructure`: the levels top to bottom, each with its
sub-HMM parameters stacked over the states of the level above, and the observation
nodes.  Grammars (allowed starts, successors and exits) are turned into tables here,
with their structural zeros recorded in masks so that the compiler can keep them fixed.

Notation (Murphy & Paskin 2001; DESIGN.md "models/"): levels d = 1..D top to bottom,
code index ``l = d - 1``.  Level l's sub-HMM given parent state k (a state of level l-1;
the top level has one virtual root parent, k = 0) has

* ``initial[k]`` (N,): pi^d_k at slice 1;
* ``restart[k]`` (N,): pi^d_k when the parent starts it anew at t > 1 (BNT keeps the
  two apart: different parameter objects, learned from different counts);
* ``trans[k]`` (N, N): A^d_k(i, j), the transition given that the level does not end;
* ``end[k]`` (N,): A^d_k(i, end) = P(F^d_t = true | Q^d_t = i, k, F^{d+1}_t = true);
  ``None`` for a top level without a finish flag (it never ends).

States of level l that are not children of k have zero probability in ``initial[k]``,
``restart[k]`` and every ``trans[k][i]``; their own rows are unreachable.
"""

from __future__ import annotations

import itertools
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import dbn

from .features import FEATURE_OPTIONS, ObservationFeatures

__all__ = [
    "Level",
    "Observation",
    "HHMMStructure",
    "parse_spec",
    "FLAG_STATES",
    "finish_node",
]

#: the two states of a finish flag F^d_t; index 1 = true ("the level finished at t")
FLAG_STATES = ("false", "true")

_LEVEL_KEYS = {
    "name",
    "states",
    "models",
    "start",
    "initial",
    "restart",
    "transitions",
    "end",
    "grammar",
    "finish",
    "restart_after_child",
    "zeros",
    "prior",
    "description",
    "independent",
}
_MODEL_KEYS = {"children", "start", "initial", "restart", "transitions", "end", "grammar"}
_GRAMMAR_KEYS = {"starts", "successors", "exits", "self_loops", "duration"}
_OBS_KEYS = {
    "type",
    "states",
    "columns",
    "column",
    "depends_on",
    "cpd",
    "prior",
    "frozen",
    "derive",
    "lag",
    "quaternion",
    "standardize",
    "standardise",
    "scaler",
    "weight",
    "every",
    "relative_to",
    "transform",
    "origin",
    "description",
}


def finish_node(level: str) -> str:
    """Name of the finish flag node F^d of ``level`` in the compiled DBN."""
    return f"F_{level}"


@dataclass
class Level:
    """One level of the hierarchy with its sub-HMMs stacked over the parent states.

    Attributes
    ----------
    name : str
    states : tuple of str, length N
    children : list of ndarray of int
        ``children[k]``: sorted state indices that parent state k may call; one entry
        (all states) for the top level.
    initial, restart : ndarray, shape (K, N)
        pi^d_k at slice 1 and after a restart (K parent states; K = 1 at the top).
    trans : ndarray, shape (K, N, N)
        A^d_k(i, j), rows of non-children arbitrary (unreachable).
    end : ndarray, shape (K, N), or None
        A^d_k(i, end); None for a top level that never finishes.
    zero_initial, zero_restart, zero_trans, zero_end : ndarray of bool
        Structural zeros (same shapes); with ``fixed_zeros`` they stay zero in EM.
    restart_after_child : bool
        Top level only: after every finished child Q^1 is drawn anew from ``restart``
        (the paper's eq. 2 as printed), instead of from A^1.
    fixed_zeros : bool
        Structural zeros are fixed entries (default) rather than learnable.
    prior : float
        Dirichlet pseudo-count per learnable entry of each sub-model row (start,
        transition, end) added in the M-step, so that a move allowed by the grammar
        but absent from the training data keeps a small probability.
    independent : tuple of str
        States that belong to no task (the paper's APPRH and RETRT, a user's
        ``idle``): left out of the level's task accuracy and of a sequence's task.
    from_labels : list of (ndarray (N,) or None)
        Per parent state k, the mean durations (frames, over the level's states) of a
        ``grammar: from_labels`` sub-model, whose structure ``fit`` takes from the
        labelled sequences (open until then); None for an ordinary sub-model.
    """

    name: str
    states: tuple[str, ...]
    children: list[np.ndarray]
    initial: np.ndarray
    restart: np.ndarray
    trans: np.ndarray
    end: np.ndarray | None
    zero_initial: np.ndarray
    zero_restart: np.ndarray
    zero_trans: np.ndarray
    zero_end: np.ndarray | None
    restart_after_child: bool = False
    fixed_zeros: bool = True
    prior: float = 0.0
    description: str | None = None
    independent: tuple[str, ...] = ()
    from_labels: list[np.ndarray | None] = field(default_factory=list)

    @property
    def card(self) -> int:
        return len(self.states)

    @property
    def n_parents(self) -> int:
        return len(self.children)


@dataclass
class Observation:
    """An observation node: its distribution, data columns and the levels it reads.

    Attributes
    ----------
    name : str
    type : str
        A node type of the engine's CPD registry (``dbn.cpds.node_types()``: discrete,
        gaussian, gmm, or any type registered with :func:`dbn.register_cpd`).
    columns : tuple of str
        Data columns (one for a discrete node; D for a continuous one, before
        derivation).
    depends_on : tuple of str
        Level names (the node's parents), in table order.
    node : dict
        Remaining node keys passed to the compiled DBN (``states``, ``components``,
        ``covariance``, ``cpd``, ``prior``, ``frozen``).
    features : dict
        Observation-layer options (``derive``, ``lag``, ``quaternion``,
        ``standardize``, ``scaler``, ``weight``, ``every``) read by
        :mod:`models.hhmm.features`.
    """

    name: str
    type: str
    columns: tuple[str, ...]
    depends_on: tuple[str, ...]
    node: dict[str, Any] = field(default_factory=dict)
    features: dict[str, Any] = field(default_factory=dict)

    @property
    def discrete(self) -> bool:
        """Whether the node's CPD type is discrete (one column of state names)."""
        return dbn.cpds.cpd_class(self.type).discrete


@dataclass
class HHMMStructure:
    """A validated ``kind: hhmm`` spec.

    Attributes
    ----------
    levels : list of Level, top to bottom (D >= 2)
    observations : list of Observation
    top_finish : bool
        Whether the top level has a finish flag F^1 (then ``levels[0].end`` is set).
    name, description : str or None
    extra : dict
        Unknown top-level keys kept verbatim (``recognizer`` options and the like).
    """

    levels: list[Level]
    observations: list[Observation]
    top_finish: bool
    name: str | None = None
    description: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def depth(self) -> int:
        return len(self.levels)

    def level(self, name: str) -> Level:
        for lv in self.levels:
            if lv.name == name:
                return lv
        raise KeyError(name)

    def level_index(self, name: str) -> int:
        return [lv.name for lv in self.levels].index(name)


# ---------------------------------------------------------------------- helpers
class _Ctx:
    """Raises SpecError with the YAML path and the spec's source file."""

    def __init__(self, source: str | None):
        self.source = source

    def fail(self, path: str, message: str):
        raise dbn.errors.SpecError(path, message, self.source)

    def mapping(self, value, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {type(value).__name__}")
        return value

    def names(self, value, path: str, allowed: Collection[str] | None = None) -> list[str]:
        """Distinct names; ``allowed`` (a dict or set for long lists: it is searched per
        name) restricts them."""
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, Sequence):
            self.fail(path, f"expected a list of names, got {type(value).__name__}")
        out = []
        for i, v in enumerate(value):
            if not isinstance(v, str | int) or isinstance(v, bool):
                self.fail(f"{path}[{i}]", f"expected a name, got {v!r}")
            v = str(v)
            if allowed is not None and v not in allowed:
                self.fail(f"{path}[{i}]", f"unknown state {v!r} (expected one of {_some(allowed)})")
            out.append(v)
        if len(set(out)) != len(out):
            dup = next(v for v in out if out.count(v) > 1)
            self.fail(path, f"{dup!r} is listed twice")
        return out

    def unknown_keys(self, value: Mapping, allowed: set[str], path: str) -> None:
        extra = sorted(set(value) - allowed)
        if extra:
            self.fail(f"{path}.{extra[0]}", f"unknown key (expected one of {sorted(allowed)})")

    def vector(
        self,
        value,
        labels: Sequence[str],
        path: str,
        what: str,
        index: Mapping[str, int] | None = None,
    ) -> np.ndarray:
        """A probability vector over ``labels``: a list or a {label: p} mapping
        (``index``: label -> position, given by callers that read many vectors)."""
        n = len(labels)
        if isinstance(value, Mapping):
            index = _positions(labels) if index is None else index
            vec = np.zeros(n)
            for key, p in value.items():
                if str(key) not in index:
                    self.fail(f"{path}.{key}", f"unknown state (expected one of {_some(labels)})")
                vec[index[str(key)]] = self.number(p, f"{path}.{key}")
            return vec
        try:
            vec = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            self.fail(path, f"{what} must be numbers, got {value!r}"[:300])
        if vec.shape != (n,):
            self.fail(path, f"{what} has shape {vec.shape}, expected ({n},) over {_some(labels)}")
        if not np.all(np.isfinite(vec)) or np.any(vec < 0):
            self.fail(path, f"{what} must be non-negative numbers, got {vec.tolist()}"[:300])
        return vec

    def number(self, value, path: str, positive: bool = False) -> float:
        """A finite number >= 0 (> 0 with ``positive``)."""
        return dbn.validate.number(value, path, self.source, minimum=0.0, positive=positive)

    def boolean(self, value, path: str) -> bool:
        """true/false, or YAML's yes/no/on/off (the loader keeps those as strings)."""
        return dbn.validate.boolean(value, path, self.source)

    def count(self, value, path: str) -> int:
        """A positive integer (not a float, a string or a bool)."""
        return dbn.validate.count(value, path, self.source)

    def distribution(self, vec: np.ndarray, path: str, what: str, atol: float = 1e-6):
        total = vec.sum()
        if abs(total - 1.0) > atol:
            self.fail(path, f"{what} must sum to 1 (got {total:.6g})")
        return vec / total

    def matrix(self, value, labels: Sequence[str], path: str) -> np.ndarray:
        """A row-stochastic matrix over ``labels``: nested lists or {i: {j: p}}."""
        n = len(labels)
        if isinstance(value, Mapping):
            index = _positions(labels)
            mat = np.zeros((n, n))
            for key, row in value.items():
                if str(key) not in index:
                    self.fail(f"{path}.{key}", f"unknown state (expected one of {_some(labels)})")
                i = index[str(key)]
                mat[i] = self.vector(row, labels, f"{path}.{key}", "a transition row", index)
            missing = np.flatnonzero(mat.sum(axis=1) == 0)
            if missing.size:
                self.fail(path, f"no transition row for {labels[missing[0]]!r}")
        else:
            try:
                mat = np.asarray(value, dtype=float)
            except (TypeError, ValueError, OverflowError):
                self.fail(path, f"transitions must be numbers, got {value!r}"[:300])
            if mat.shape != (n, n):
                self.fail(path, f"transitions have shape {mat.shape}, expected ({n}, {n})")
            if not np.all(np.isfinite(mat)) or np.any(mat < 0):
                self.fail(path, "transitions must be non-negative numbers")
        for i in range(n):
            mat[i] = self.distribution(mat[i], f"{path}[{i}]", f"transition row {labels[i]!r}")
        return mat


def _positions(labels: Sequence[str]) -> dict[str, int]:
    """label -> its position (a dict: searched once per key, not once per list)."""
    return {label: i for i, label in enumerate(labels)}


def _some(labels: Collection[str], limit: int = 20) -> str:
    """The labels for a message, the first ``limit`` of a long list."""
    shown = list(itertools.islice(labels, limit))
    more = f" ... ({len(labels)} in all)" if len(labels) > limit else ""
    return f"{shown}{more}"


def _durations(ctx: _Ctx, duration, children: list[str], path: str) -> np.ndarray:
    """Mean frames per child, shape (len(children),): a number or {child: frames}."""
    n, index = len(children), _positions(children)
    if isinstance(duration, Mapping):
        dur = np.full(n, 10.0)
        for key, v in duration.items():
            if str(key) not in index:
                ctx.fail(
                    f"{path}.duration.{key}", f"unknown state (expected one of {_some(children)})"
                )
            dur[index[str(key)]] = ctx.number(v, f"{path}.duration.{key}")
    else:
        dur = np.full(n, ctx.number(duration, f"{path}.duration"))
    if np.any(dur < 1):
        ctx.fail(f"{path}.duration", "mean durations are in frames and must be >= 1")
    return dur


def _from_labels(ctx: _Ctx, g, path: str):
    """The ``duration`` of a ``grammar: from_labels`` (``from_labels`` or
    ``{from_labels: true, duration: ...}``), or None for an ordinary grammar."""
    if g == "from_labels":
        return 10.0
    if isinstance(g, Mapping) and "from_labels" in g:
        ctx.unknown_keys(g, {"from_labels", "duration"}, path)
        if not ctx.boolean(g["from_labels"], f"{path}.from_labels"):
            ctx.fail(f"{path}.from_labels", "give a grammar without from_labels instead of false")
        return g.get("duration", 10.0)
    if isinstance(g, str):
        ctx.fail(path, f"expected a grammar mapping or 'from_labels', got {g!r}")
    return None


def _grammar_tables(
    ctx: _Ctx, g: Mapping, children: list[str], path: str, self_loops_default: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Turn a grammar into (start, trans, end) and their structural-zero masks.

    The grammar is an automaton with an explicit end column (BNT's
    ``add_hhmm_end_state`` form): from state i, stay with probability
    ``1 - 1/duration`` (if self loops are allowed), and share the leaving mass
    ``1/duration`` uniformly between the allowed successors and, if i is an exit, the
    end.  Then ``end = Afull(i, end)`` and ``A = Afull(i, :N) / (1 - end)``.
    """
    ctx.unknown_keys(g, _GRAMMAR_KEYS, path)
    n = len(children)
    index = _positions(children)
    starts = ctx.names(g.get("starts", children), f"{path}.starts", index)
    if not starts:
        ctx.fail(f"{path}.starts", "a sub-model needs at least one start state")
    exits = ctx.names(g.get("exits", children), f"{path}.exits", index)
    self_loops = ctx.boolean(g.get("self_loops", self_loops_default), f"{path}.self_loops")
    dur = _durations(ctx, g.get("duration", 10.0), children, path)
    succ_spec = g.get("successors")
    if succ_spec is None:
        allowed = np.ones((n, n), dtype=bool)
    else:
        ctx.mapping(succ_spec, f"{path}.successors")
        allowed = np.zeros((n, n), dtype=bool)
        for key, nxt in succ_spec.items():
            if str(key) not in index:
                ctx.fail(
                    f"{path}.successors.{key}", f"unknown state (expected one of {_some(children)})"
                )
            names = ctx.names(nxt if nxt is not None else [], f"{path}.successors.{key}", index)
            allowed[index[str(key)], [index[j] for j in names]] = True
    np.fill_diagonal(allowed, allowed.diagonal() | self_loops)
    if not self_loops and succ_spec is None:
        np.fill_diagonal(allowed, False)
    start = np.zeros(n)
    start[[index[c] for c in starts]] = 1.0
    start /= start.sum()
    is_exit = np.zeros(n, dtype=bool)
    is_exit[[index[c] for c in exits]] = True
    # the automaton's rows, all at once: stay 1 - 1/duration, the rest shared uniformly
    # between the successors and (for an exit) the end column
    stay = allowed.diagonal().copy()
    np.fill_diagonal(allowed, False)  # now: the other states each row may go to
    n_leave = allowed.sum(axis=1) + is_exit
    stuck = np.flatnonzero((n_leave == 0) & ~stay)
    if stuck.size:
        ctx.fail(
            f"{path}.successors",
            f"state {children[stuck[0]]!r} has no successor, no self loop and is no exit",
        )
    p_stay = np.where(stay, 1.0 - 1.0 / dur, 0.0)
    leave = np.divide(1.0 - p_stay, n_leave, out=np.zeros(n), where=n_leave > 0)
    end = np.where(is_exit, leave, 0.0)
    # A = Afull(i, :N) / (1 - end); a state that always ends keeps a valid self loop
    # (its row of A is never used)
    diagonal = np.where(n_leave == 0, 1.0, p_stay)
    ends = end >= 1.0
    denom = np.where(ends, 1.0, 1.0 - end)
    if 4 * int(n_leave.sum()) < n * n:  # few moves (a grammar over many states)
        rows, cols = np.nonzero(allowed)
        trans = np.zeros((n, n))
        moves = ~ends[rows]
        rows, cols = rows[moves], cols[moves]
        trans[rows, cols] = leave[rows] / denom[rows]
        zero_trans = np.ones((n, n), dtype=bool)
        zero_trans[rows, cols] = trans[rows, cols] == 0
    else:
        trans = allowed * (leave / denom)[:, None]
        trans[ends] = 0.0
        zero_trans = None
    at = np.arange(n)
    trans[at, at] = np.where(ends, 1.0, diagonal / denom)
    if zero_trans is None:
        zero_trans = trans == 0
    else:
        zero_trans[at, at] = trans[at, at] == 0
    return start, trans, end, start == 0, zero_trans, end == 0


def _sub_model(
    ctx: _Ctx,
    m: Mapping,
    states: Sequence[str],
    path: str,
    has_end: bool,
    self_loops_default: bool,
) -> dict[str, Any]:
    """Parse one sub-HMM (children, start, initial, restart, transitions, end/grammar)."""
    ctx.unknown_keys(m, _MODEL_KEYS, path)
    children = ctx.names(m.get("children", list(states)), f"{path}.children", _positions(states))
    if not children:
        ctx.fail(f"{path}.children", "a sub-model needs at least one child state")
    given = [k for k in ("start", "transitions", "end") if k in m]
    learn = _from_labels(ctx, m.get("grammar"), f"{path}.grammar")
    if learn is not None:
        if given:
            ctx.fail(f"{path}.{given[0]}", "give either a grammar or explicit tables, not both")
        # open until fit reads the structure from the labels (models.hhmm.moves)
        dur = _durations(ctx, learn, children, f"{path}.grammar")
        start, trans, end, zs, zt, ze = _grammar_tables(
            ctx,
            {"duration": dict(zip(children, dur.tolist(), strict=True))},
            children,
            path,
            self_loops_default,
        )
        if not has_end:
            end, ze = None, None
    elif "grammar" in m:
        if given:
            ctx.fail(f"{path}.{given[0]}", "give either a grammar or explicit tables, not both")
        g = ctx.mapping(m["grammar"], f"{path}.grammar")
        start, trans, end, zs, zt, ze = _grammar_tables(
            ctx, g, children, f"{path}.grammar", self_loops_default
        )
        if not has_end:
            if "exits" in g:
                ctx.fail(f"{path}.grammar.exits", "this level has no finish flag (no exits)")
            end, ze = None, None
    elif given:
        n = len(children)
        if "start" not in m:
            ctx.fail(path, "missing 'start' (or give a grammar)")
        if "transitions" not in m:
            ctx.fail(path, "missing 'transitions' (or give a grammar)")
        start = ctx.distribution(
            ctx.vector(m["start"], children, f"{path}.start", "start"), f"{path}.start", "start"
        )
        trans = ctx.matrix(m["transitions"], children, f"{path}.transitions")
        if has_end:
            if "end" not in m:
                ctx.fail(path, "missing 'end' (end probability per child state)")
            end = ctx.vector(m["end"], children, f"{path}.end", "end")
            if np.any(end > 1):
                ctx.fail(f"{path}.end", f"end probabilities must be <= 1, got {end.tolist()}")
        elif "end" in m:
            ctx.fail(f"{path}.end", "this level has no finish flag (set 'finish' on the top level)")
        else:
            end = None
        zs, zt = start == 0, trans == 0
        ze = None if end is None else end == 0
        del n
    else:  # children only: every start, transition and exit allowed
        start, trans, end, zs, zt, ze = _grammar_tables(ctx, {}, children, path, self_loops_default)
        if not has_end:
            end, ze = None, None
    out = {"children": children, "start": start, "trans": trans, "end": end}
    out.update(zero_start=zs, zero_trans=zt, zero_end=ze)
    out["from_labels"] = None if learn is None else dur
    for key in ("initial", "restart"):
        if key in m:
            vec = ctx.vector(m[key], children, f"{path}.{key}", key)
            out[key] = ctx.distribution(vec, f"{path}.{key}", key)
    return out


def _level_arrays(subs: list[dict[str, Any]], states: Sequence[str]) -> dict[str, np.ndarray]:
    """The level's arrays over its K sub-models, to be filled by :func:`_scatter`.

    One sub-model over all the states in order (a single parent) lends its own
    transition arrays, so that a level of N states costs one N x N table, not three."""
    K, n = len(subs), len(states)
    out = {
        "initial": np.zeros((K, n)),
        "restart": np.zeros((K, n)),
        "zero_initial": np.zeros((K, n), dtype=bool),
        "zero_restart": np.zeros((K, n), dtype=bool),
    }
    if K == 1 and list(subs[0]["children"]) == list(states):
        out["trans"], out["zero_trans"] = subs[0]["trans"][None], subs[0]["zero_trans"][None]
    else:
        out["trans"] = np.zeros((K, n, n))
        out["zero_trans"] = np.ones((K, n, n), dtype=bool)
    if subs[0]["end"] is not None:
        out["end"] = np.zeros((K, n))
        out["zero_end"] = np.ones((K, n), dtype=bool)
    return out


def _scatter(
    sub: dict[str, Any],
    index: Mapping[str, int],
    k: int,
    out: dict[str, np.ndarray],
    fixed_zeros: bool,
) -> np.ndarray:
    """Place sub-model k over its children into row k of the level's arrays ``out``
    (see :func:`_level_arrays`); returns the children's state indices."""
    n = out["initial"].shape[1]
    idx = np.array([index[c] for c in sub["children"]], dtype=np.int64)
    initial, restart = out["initial"][k], out["restart"][k]
    initial[idx] = sub.get("initial", sub["start"])
    restart[idx] = sub.get("restart", sub["start"])
    outside = np.ones(n, dtype=bool)
    outside[idx] = False
    zero_vec = np.ones(n, dtype=bool)
    zero_vec[idx] = sub["zero_start"]
    trans, zero_trans = out["trans"][k], out["zero_trans"][k]
    if not np.shares_memory(trans, sub["trans"]):
        trans[np.ix_(idx, idx)] = sub["trans"]
        zero_trans[np.ix_(idx, idx)] = sub["zero_trans"]
    # rows of non-children are unreachable: give them the start distribution
    trans[outside] = restart
    zero_trans[outside] = zero_vec
    if "end" in out:
        out["end"][k, idx] = sub["end"]
        out["zero_end"][k, idx] = sub["zero_end"]
    # an explicit "initial"/"restart" that differs from the start keeps the start's zeros
    if fixed_zeros:
        out["zero_initial"][k] = zero_vec & (initial == 0)
        out["zero_restart"][k] = zero_vec & (restart == 0)
    else:
        out["zero_initial"][k] = initial == 0
        out["zero_restart"][k] = restart == 0
    return idx


def _parse_level(
    ctx: _Ctx, raw, path: str, parent: Level | None, is_bottom: bool, top_finish: bool
) -> Level:
    lv = ctx.mapping(raw, path)
    ctx.unknown_keys(lv, _LEVEL_KEYS, path)
    if "name" not in lv or not isinstance(lv["name"], str) or not lv["name"]:
        ctx.fail(f"{path}.name", "every level needs a name (a non-empty string)")
    name = lv["name"]
    if "states" not in lv:
        ctx.fail(f"{path}.states", "missing: the level's state names")
    states = tuple(ctx.names(lv["states"], f"{path}.states"))
    if not states:
        ctx.fail(f"{path}.states", "a level needs at least one state")
    independent = tuple(
        ctx.names(lv.get("independent", []), f"{path}.independent", dict.fromkeys(states))
    )
    # the sub-models' transition tables, K parent states x N x N, before building them
    n_parents = 1 if parent is None else parent.card
    dbn.validate.check_entries(
        n_parents * len(states) ** 2, f"{path}.states", "the level's transition tables", ctx.source
    )
    zeros = lv.get("zeros", "fixed")
    if zeros not in ("fixed", "learnable"):
        ctx.fail(f"{path}.zeros", f"expected 'fixed' or 'learnable', got {zeros!r}")
    fixed_zeros = zeros == "fixed"
    prior = ctx.number(lv.get("prior", 0.0), f"{path}.prior")
    self_loops_default = is_bottom
    if parent is None:  # the top level: one sub-HMM of a virtual root
        for key in ("models",):
            if key in lv:
                ctx.fail(f"{path}.{key}", "the top level has no parent: give its tables directly")
        restart_after = ctx.boolean(
            lv.get("restart_after_child", False), f"{path}.restart_after_child"
        )
        model = {
            k: lv[k]
            for k in ("start", "initial", "restart", "transitions", "end", "grammar")
            if k in lv
        }
        if "grammar" in model and _from_labels(ctx, model["grammar"], f"{path}.grammar") is None:
            ctx.mapping(model["grammar"], f"{path}.grammar")
        if restart_after and "transitions" in model:
            ctx.fail(
                f"{path}.transitions",
                "with restart_after_child the top level restarts from 'restart' after every "
                "finished child: it has no transitions",
            )
        if restart_after and "successors" in (model.get("grammar") or {}):
            ctx.fail(
                f"{path}.grammar.successors",
                "with restart_after_child the top level has no successors: it restarts",
            )
        if restart_after and "grammar" not in model:
            # placeholder rows: the compiler ties every transition row to 'restart'
            model.setdefault("start", [1.0 / len(states)] * len(states))
            model["transitions"] = np.full((len(states), len(states)), 1.0 / len(states))
        if top_finish and "end" not in model and "grammar" not in model and "transitions" in model:
            ctx.fail(f"{path}.end", "the top level has a finish flag: give 'end' per state")
        sub = _sub_model(ctx, model, states, path, top_finish, self_loops_default)
        subs = [sub]
    else:
        restart_after = False
        # a level-wide `grammar: from_labels` stands for every sub-model not given
        level_grammar = lv.get("grammar")
        if (
            level_grammar is not None
            and _from_labels(ctx, level_grammar, f"{path}.grammar") is None
        ):
            ctx.fail(
                f"{path}.grammar",
                "below the top level only 'grammar: from_labels' applies to the whole level; "
                "give other grammars per parent state in 'models'",
            )
        for key in (
            "start",
            "transitions",
            "end",
            "initial",
            "restart",
            "finish",
            "restart_after_child",
        ):
            if key in lv:
                ctx.fail(
                    f"{path}.{key}",
                    "only the top level takes this key; give sub-models per parent state in 'models'",
                )
        models = dict(ctx.mapping(lv.get("models", {}), f"{path}.models"))
        for key in models:
            if str(key) not in parent.states:
                ctx.fail(
                    f"{path}.models.{key}",
                    f"not a state of the level above {parent.name!r} (expected one of "
                    f"{list(parent.states)})",
                )
        missing = [k for k in parent.states if k not in models]
        if missing and level_grammar is not None:
            models.update({k: {"grammar": level_grammar} for k in missing})
        elif missing:
            ctx.fail(
                f"{path}.models",
                f"no sub-model for parent state {missing[0]!r} of level {parent.name!r}",
            )
        subs = [
            _sub_model(
                ctx,
                ctx.mapping(models[k], f"{path}.models.{k}"),
                states,
                f"{path}.models.{k}",
                True,
                self_loops_default,
            )
            for k in parent.states
        ]
    index = _positions(states)
    out = _level_arrays(subs, states)
    children = [_scatter(sub, index, k, out, fixed_zeros) for k, sub in enumerate(subs)]
    from_labels: list[np.ndarray | None] = [None] * len(subs)
    for k, (sub, idx) in enumerate(zip(subs, children, strict=True)):
        if sub["from_labels"] is not None:
            if restart_after:
                ctx.fail(f"{path}.grammar", "restart_after_child has no transitions to learn")
            from_labels[k] = np.full(len(states), 10.0)
            from_labels[k][idx] = sub["from_labels"]
    used = np.zeros(len(states), dtype=bool)
    used[np.concatenate(children)] = True
    if not used.all():
        unused = states[int(np.flatnonzero(~used)[0])]
        ctx.fail(f"{path}.states", f"state {unused!r} is a child of no parent state")
    trans, zero_trans = out["trans"], out["zero_trans"]
    if restart_after:  # every finished child draws the top state anew from 'restart'
        trans = np.repeat(out["restart"][:, None, :], len(states), axis=1)
        zero_trans = np.repeat(out["zero_restart"][:, None, :], len(states), axis=1)
    return Level(
        name=name,
        states=states,
        children=children,
        initial=out["initial"],
        restart=out["restart"],
        trans=trans,
        end=out.get("end"),
        zero_initial=out["zero_initial"],
        zero_restart=out["zero_restart"],
        zero_trans=zero_trans,
        zero_end=out.get("zero_end"),
        restart_after_child=restart_after,
        fixed_zeros=fixed_zeros,
        prior=prior,
        description=lv.get("description"),
        independent=independent,
        from_labels=from_labels,
    )


def _parse_observation(ctx: _Ctx, name: str, raw, path: str, levels: list[Level]) -> Observation:
    ob = ctx.mapping(raw, path)
    # the type, its options and their checks come from the engine's CPD registry, so a
    # CPD type registered there is an observation type here
    typ = ob.get("type")
    types = dbn.cpds.node_types()
    if not isinstance(typ, str) or typ not in types:
        ctx.fail(f"{path}.type", f"expected one of {types}, got {typ!r}")
    cls = dbn.cpds.cpd_class(typ)
    ctx.unknown_keys(ob, _OBS_KEYS | set(cls.node_options), path)
    level_names = [lv.name for lv in levels]
    depends = ctx.names(ob.get("depends_on", [levels[-1].name]), f"{path}.depends_on", level_names)
    if not depends:
        ctx.fail(f"{path}.depends_on", "an observation depends on at least one level")
    if "columns" in ob and "column" in ob:
        ctx.fail(f"{path}.column", "give 'column' or 'columns', not both")
    cols = ob.get("columns", ob.get("column", [name]))
    columns = ctx.names(cols, f"{path}.columns")
    node: dict[str, Any] = {"type": typ}
    if cls.discrete:
        if len(columns) != 1:
            ctx.fail(f"{path}.columns", "a discrete observation reads exactly one column")
        if "states" not in ob:
            ctx.fail(f"{path}.states", "a discrete observation needs its state names")
        node["states"] = ctx.names(ob["states"], f"{path}.states")
    elif "states" in ob:
        ctx.fail(f"{path}.states", f"a {typ} observation has no states")
    try:
        node.update(cls.check_options({k: ob[k] for k in cls.node_options if k in ob}, name))
    except dbn.errors.ParameterError as exc:
        message = exc.message if isinstance(exc, dbn.errors.SpecError) else str(exc)
        ctx.fail(f"{path}.{exc.key}" if exc.key in cls.node_options else path, message)
    for key in ("cpd", "prior", "frozen"):
        if key in ob:
            node[key] = ob[key]
    if "frozen" in node:
        node["frozen"] = ctx.boolean(node["frozen"], f"{path}.frozen")
    if "cpd" in node:
        ctx.mapping(node["cpd"], f"{path}.cpd")
    feats = {k: ob[k] for k in FEATURE_OPTIONS if k != "standardize" and k in ob}
    if "standardise" in ob and "standardize" in ob:
        ctx.fail(f"{path}.standardise", "give 'standardize' or 'standardise', not both")
    for key in ("standardize", "standardise"):
        if key in ob:
            feats["standardize"] = ctx.boolean(ob[key], f"{path}.{key}")
    if feats.get("quaternion") is not None:  # null: inferred from the column names
        feats["quaternion"] = ctx.boolean(feats["quaternion"], f"{path}.quaternion")
    if cls.discrete and (
        {"derive", "quaternion", "standardize", "transform", "origin", "relative_to"} & set(feats)
    ):
        ctx.fail(path, "derived features, quaternions and standardisation are for continuous nodes")
    for key in ("lag", "every"):  # numbers of frames
        if key in feats:
            feats[key] = ctx.count(feats[key], f"{path}.{key}")
    if "weight" in ob:
        # tempering: the engine multiplies the node's log-likelihood by the weight in
        # inference (speech recognisers scale their acoustic model the same way)
        w = ctx.number(ob["weight"], f"{path}.weight", positive=True)
        if cls.discrete:
            ctx.fail(f"{path}.weight", "emission weights apply to continuous nodes")
        node["weight"] = w
    if "derive" in feats and not isinstance(feats["derive"], str):
        feats["derive"] = list(ctx.names(feats["derive"], f"{path}.derive"))
    if "relative_to" in feats:
        feats["relative_to"] = list(ctx.names(feats["relative_to"], f"{path}.relative_to"))
    if not cls.discrete:
        # the observation layer checks derive, transform and origin against the columns
        # and gives the node's dimension; its message is quoted with the YAML path
        try:
            layer = ObservationFeatures.from_options(name, columns, feats)
        except dbn.errors.ParameterError as exc:
            key = exc.key if exc.key in ob else None
            message = str(exc).removeprefix(f"observation '{name}': ")
            if key:
                message = message.removeprefix(f"{key}: ")
            ctx.fail(f"{path}.{key}" if key else path, message)
        node["dim"] = layer.dim
    _check_node(ctx, name, node, [lv.card for lv in levels if lv.name in depends], path)
    return Observation(name, typ, tuple(columns), tuple(depends), node, feats)


def _check_node(ctx: _Ctx, name: str, node: dict[str, Any], cards: list[int], path: str) -> None:
    """Let the engine's CPD class check the node's parameters now (its ``cpd``, else its
    ``prior`` and options through a throw-away initialisation), so that a bad value is
    reported with the spec's file and YAML path at load time, not deep inside ``fit``."""
    configs = int(np.prod(cards, dtype=object))
    dim = node.get("dim", 1)
    entries = configs * (len(node["states"]) if "states" in node else dim * (dim + 1))
    dbn.validate.check_entries(entries * node.get("components", 1), path, "its CPD", ctx.source)
    cls = dbn.cpds.cpd_class(node["type"])
    decl = {k: v for k, v in node.items() if k not in ("type", "cpd", "weight", "frozen")}
    parents = [f"parent{i}" for i in range(len(cards))]
    try:
        if "cpd" in node:
            cls.from_dict(node["cpd"], name, parents, cards, **decl)
        else:
            cls.initialize(name, parents, cards, np.random.default_rng(0), **decl)
    except dbn.errors.ParameterError as exc:
        ctx.fail(f"{path}.cpd" if "cpd" in node else path, str(exc))
    except (TypeError, ValueError, OverflowError) as exc:
        ctx.fail(f"{path}.cpd" if "cpd" in node else path, f"invalid parameters ({exc})")


def parse_spec(spec: Mapping[str, Any], source: str | None = None) -> HHMMStructure:
    """Validate a ``kind: hhmm`` spec and turn it into parameter arrays.

    Parameters
    ----------
    spec : mapping
        The spec, as read by ``yaml.safe_load`` (see docs/hhmm_spec.md).
    source : str, optional
        File the spec came from, quoted in errors.

    Returns
    -------
    HHMMStructure

    Raises
    ------
    dbn.errors.SpecError
        With the YAML path of the first problem (``levels[1].models.POUR.grammar.exits[0]:
        unknown state 'RELEASE'``).
    """
    ctx = _Ctx(source)
    spec = ctx.mapping(spec, "")
    if spec.get("kind", "hhmm") != "hhmm":
        ctx.fail("kind", f"expected 'hhmm', got {spec.get('kind')!r}")
    raw_levels = spec.get("levels")
    if not isinstance(raw_levels, Sequence) or isinstance(raw_levels, str) or len(raw_levels) < 2:
        ctx.fail("levels", "an HHMM needs a list of at least two levels, top to bottom")
    top = ctx.mapping(raw_levels[0], "levels[0]")
    finish = ctx.boolean(top.get("finish", False), "levels[0].finish")
    levels: list[Level] = []
    for i, raw in enumerate(raw_levels):
        parent = levels[-1] if levels else None
        levels.append(
            _parse_level(ctx, raw, f"levels[{i}]", parent, i == len(raw_levels) - 1, finish)
        )
    names = [lv.name for lv in levels]
    flags = {finish_node(n): n for n in names}
    for i, n in enumerate(names):
        if names.index(n) != i:
            ctx.fail(f"levels[{i}].name", f"level name {n!r} is used twice")
        if n in flags:
            ctx.fail(
                f"levels[{i}].name",
                f"{n!r} is the name of level {flags[n]!r}'s finish flag in the compiled DBN",
            )
    obs_raw = ctx.mapping(spec.get("observations", {}), "observations")
    if not obs_raw:
        ctx.fail("observations", "an HHMM needs at least one observation node")
    observations = []
    taken = set(names) | {finish_node(n) for n in names}
    for key, raw in obs_raw.items():
        key = str(key)
        if key in taken:
            ctx.fail(f"observations.{key}", "name already used by a level or a finish flag")
        observations.append(_parse_observation(ctx, key, raw, f"observations.{key}", levels))
    known = {"kind", "name", "description", "levels", "observations"}
    extra = {k: v for k, v in spec.items() if k not in known}
    return HHMMStructure(
        levels, observations, finish, spec.get("name"), spec.get("description"), extra
    )

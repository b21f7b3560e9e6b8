"""Levels of a ``kind: hhmm`` spec: each level's states, its ``independent`` states
and its sub-HMMs (one per state of the level above) stacked into the level's arrays.

A sub-model is read from explicit tables, from a grammar (:mod:`models.hhmm._grammar`)
or from ``grammar: from_labels``, into a :class:`SubModel` over its children; the
level's sub-models are then placed over all of the level's states
(:func:`_scatter`) into its :class:`LevelArrays`, which become the :class:`Level`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

import dbn

from ._grammar import GrammarTables, _durations, _from_labels, _grammar_tables
from ._reader import _Ctx, _positions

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
    "min_duration",
    "min_frames",
}
_MODEL_KEYS = {"children", "start", "initial", "restart", "transitions", "end", "grammar"}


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
    min_duration : float or None
        Bottom level only: the shortest a segment of one of its states lasts, in
        seconds (``min_duration:``); ``fit`` turns it into ``min_frames`` from the
        training data's frame rate, never longer than a state's shortest labelled
        segment.
    min_frames : ndarray of int, shape (N,), or None
        Bottom level only: each state's minimum segment length in frames (a duration
        counter in the compiled DBN, :mod:`models.hhmm.compile`); None or all 1: the
        geometric durations of a plain HHMM.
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
    min_duration: float | None = None
    min_frames: np.ndarray | None = None

    @property
    def card(self) -> int:
        return len(self.states)

    @property
    def counts_duration(self) -> bool:
        """Whether the compiled DBN carries a duration counter for this level (some
        state must last more than one frame)."""
        return self.min_frames is not None and int(self.min_frames.max()) > 1

    @property
    def n_parents(self) -> int:
        return len(self.children)


@dataclass
class SubModel:
    """One sub-HMM as read from the spec, over its children.

    Attributes
    ----------
    children : list of str
    tables : GrammarTables
        Its start, transition and end tables (``end`` None for a level without finish
        flag) and their structural zeros.
    from_labels : ndarray, shape (len(children),), or None
        Mean durations of a ``grammar: from_labels`` sub-model (open until ``fit``).
    initial, restart : ndarray, shape (len(children),), or None
        Explicit slice-1 and restart distributions (None: the start's).
    """

    children: list[str]
    tables: GrammarTables
    from_labels: np.ndarray | None = None
    initial: np.ndarray | None = None
    restart: np.ndarray | None = None


@dataclass
class LevelArrays:
    """A level's parameter arrays over its K sub-models and N states, filled by
    :func:`_scatter` (shapes as :class:`Level`'s)."""

    initial: np.ndarray
    restart: np.ndarray
    trans: np.ndarray
    end: np.ndarray | None
    zero_initial: np.ndarray
    zero_restart: np.ndarray
    zero_trans: np.ndarray
    zero_end: np.ndarray | None


def _sub_model(
    ctx: _Ctx,
    m: Mapping,
    states: Sequence[str],
    path: str,
    has_end: bool,
    self_loops_default: bool,
) -> SubModel:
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
        tables = _grammar_tables(
            ctx,
            {"duration": dict(zip(children, dur.tolist(), strict=True))},
            children,
            path,
            self_loops_default,
        )
    elif "grammar" in m:
        if given:
            ctx.fail(f"{path}.{given[0]}", "give either a grammar or explicit tables, not both")
        g = ctx.mapping(m["grammar"], f"{path}.grammar")
        tables = _grammar_tables(ctx, g, children, f"{path}.grammar", self_loops_default)
        if not has_end and "exits" in g:
            ctx.fail(f"{path}.grammar.exits", "this level has no finish flag (no exits)")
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
        ze = None if end is None else end == 0
        del n
        tables = GrammarTables(start, trans, end, start == 0, trans == 0, ze)
    else:  # children only: every start, transition and exit allowed
        tables = _grammar_tables(ctx, {}, children, path, self_loops_default)
    out = SubModel(children, tables if has_end else tables.without_end())
    out.from_labels = None if learn is None else dur
    for key in ("initial", "restart"):
        if key in m:
            vec = ctx.vector(m[key], children, f"{path}.{key}", key)
            setattr(out, key, ctx.distribution(vec, f"{path}.{key}", key))
    return out


def _level_arrays(subs: list[SubModel], states: Sequence[str]) -> LevelArrays:
    """The level's arrays over its K sub-models, to be filled by :func:`_scatter`.

    One sub-model over all the states in order (a single parent) lends its own
    transition arrays, so that a level of N states costs one N x N table, not three."""
    K, n = len(subs), len(states)
    first = subs[0].tables
    if K == 1 and list(subs[0].children) == list(states):
        trans, zero_trans = first.trans[None], first.zero_trans[None]
    else:
        trans, zero_trans = np.zeros((K, n, n)), np.ones((K, n, n), dtype=bool)
    has_end = first.end is not None
    return LevelArrays(
        initial=np.zeros((K, n)),
        restart=np.zeros((K, n)),
        trans=trans,
        end=np.zeros((K, n)) if has_end else None,
        zero_initial=np.zeros((K, n), dtype=bool),
        zero_restart=np.zeros((K, n), dtype=bool),
        zero_trans=zero_trans,
        zero_end=np.ones((K, n), dtype=bool) if has_end else None,
    )


def _scatter(
    sub: SubModel,
    index: Mapping[str, int],
    k: int,
    out: LevelArrays,
    fixed_zeros: bool,
) -> np.ndarray:
    """Place sub-model k over its children into row k of the level's arrays ``out``
    (see :func:`_level_arrays`); returns the children's state indices."""
    n = out.initial.shape[1]
    t = sub.tables
    idx = np.array([index[c] for c in sub.children], dtype=np.int64)
    initial, restart = out.initial[k], out.restart[k]
    initial[idx] = t.start if sub.initial is None else sub.initial
    restart[idx] = t.start if sub.restart is None else sub.restart
    outside = np.ones(n, dtype=bool)
    outside[idx] = False
    zero_vec = np.ones(n, dtype=bool)
    zero_vec[idx] = t.zero_start
    trans, zero_trans = out.trans[k], out.zero_trans[k]
    if not np.shares_memory(trans, t.trans):
        trans[np.ix_(idx, idx)] = t.trans
        zero_trans[np.ix_(idx, idx)] = t.zero_trans
    # rows of non-children are unreachable: give them the start distribution
    trans[outside] = restart
    zero_trans[outside] = zero_vec
    if out.end is not None:
        out.end[k, idx] = t.end
        out.zero_end[k, idx] = t.zero_end
    # an explicit "initial"/"restart" that differs from the start keeps the start's zeros
    if fixed_zeros:
        out.zero_initial[k] = zero_vec & (initial == 0)
        out.zero_restart[k] = zero_vec & (restart == 0)
    else:
        out.zero_initial[k] = initial == 0
        out.zero_restart[k] = restart == 0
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
        if sub.from_labels is not None:
            if restart_after:
                ctx.fail(f"{path}.grammar", "restart_after_child has no transitions to learn")
            from_labels[k] = np.full(len(states), 10.0)
            from_labels[k][idx] = sub.from_labels
    used = np.zeros(len(states), dtype=bool)
    used[np.concatenate(children)] = True
    if not used.all():
        unused = states[int(np.flatnonzero(~used)[0])]
        ctx.fail(f"{path}.states", f"state {unused!r} is a child of no parent state")
    min_duration, min_frames = _min_duration(ctx, lv, path, states, is_bottom)
    trans, zero_trans = out.trans, out.zero_trans
    if restart_after:  # every finished child draws the top state anew from 'restart'
        trans = np.repeat(out.restart[:, None, :], len(states), axis=1)
        zero_trans = np.repeat(out.zero_restart[:, None, :], len(states), axis=1)
    return Level(
        name=name,
        states=states,
        children=children,
        initial=out.initial,
        restart=out.restart,
        trans=trans,
        end=out.end,
        zero_initial=out.zero_initial,
        zero_restart=out.zero_restart,
        zero_trans=zero_trans,
        zero_end=out.zero_end,
        restart_after_child=restart_after,
        fixed_zeros=fixed_zeros,
        prior=prior,
        description=lv.get("description"),
        independent=independent,
        from_labels=from_labels,
        min_duration=min_duration,
        min_frames=min_frames,
    )


def _min_duration(
    ctx: _Ctx, lv: Mapping, path: str, states: tuple[str, ...], is_bottom: bool
) -> tuple[float | None, np.ndarray | None]:
    """``min_duration`` (seconds) and ``min_frames`` (an integer for every state, or
    ``{state: frames}``, the others 1) of a level: bottom level only."""
    for key in ("min_duration", "min_frames"):
        if key in lv and not is_bottom:
            ctx.fail(f"{path}.{key}", "only the bottom level takes a minimum duration")
    seconds = None
    if lv.get("min_duration") is not None:
        seconds = ctx.number(lv["min_duration"], f"{path}.min_duration", positive=True)
    raw = lv.get("min_frames")
    if raw is None:
        return seconds, None
    frames = np.ones(len(states), dtype=np.int64)
    items = raw.items() if isinstance(raw, Mapping) else [(s, raw) for s in states]
    index = _positions(states)
    for key, value in items:
        where = f"{path}.min_frames" + (f".{key}" if isinstance(raw, Mapping) else "")
        if str(key) not in index:
            ctx.fail(where, f"unknown state (expected one of {list(states)})")
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            ctx.fail(where, f"expected a whole number of frames >= 1, got {value!r}")
        frames[index[str(key)]] = int(value)
    return seconds, frames

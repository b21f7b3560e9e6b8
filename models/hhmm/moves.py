"""The moves of the sub-HMMs that labelled sequences show, checked against the grammar.

A labelled sequence is evidence about the structure: every start, transition and exit
of a sub-HMM that its labels show happened.  This module reads those moves from the
labels (:func:`labelled_moves`), finds the ones the structure forbids
(:func:`forbidden_moves`), and returns a widened structure that allows them
(:func:`widen`) or a structure whose ``grammar: from_labels`` sub-models are built from
the moves seen (:func:`structure_from_labels`).  The rules are in docs/hhmm_spec.md,
"Labels and the grammar".

Reading moves from labels (levels l = 0..D-1 top to bottom, frames t = 0..T-1, -1 =
unlabelled).  Between frames t-1 and t, with the labels of level l known in both and,
for l > 0, the parent's (level l-1) known in both:

* the parent's segment *continues* when no known label above level l changes; then a
  change of level l's label i -> j is a transition of the parent's sub-HMM (at the
  bottom level an unchanged label i -> i is one too: its self loop; above the bottom an
  unchanged label is the running sub-model, no move);
* the parent's segment *ends* when a known label above changes; then level l's label at
  t-1 is an exit of the old parent's sub-HMM and its label at t a start of the new
  parent's (each needs only its own frame's label);
* at the top level a change of label is a transition of the top's sub-HMM;
* the first frame's label is a start (at the top, given nothing; below, given the
  parent's first label).

Nothing is read across an unlabelled frame: labels a, (gap), b say nothing about a
direct move a -> b (the unlabelled frames may hold other states), and a level whose
parent is unlabelled in either frame gives no move (it cannot be attributed to a
sub-HMM).  A label above that is unknown is taken as unchanged.  A move is reported at
the first frame after it (``frame t``: between frames t-1 and t; a start at frame 0 is
at frame 0); frames count from 0, as the engine's.

A move is forbidden (:func:`forbidden_moves`) only if no allowed reading of the labels
explains it.  Labels cannot tell a state entered anew from one that goes on, so a
transition i -> j of sub-model k (k's label and every known label above unchanged;
also a bottom self loop i -> i) that k's sub-model forbids is also read as: k's
sub-model exits after i (``end[k, i] > 0``), k is entered anew, and k's sub-model starts
at j (``restart[k, j] > 0``).  k is entered anew (:func:`_anew`) when its parent p's
sub-model allows the self transition k -> k (``(1 - end[p, k]) trans[p, k, k] > 0``; at
the top also a finish and restart, with a finish flag), or, below the top, p's
sub-model exits after k, p is entered anew in turn and its sub-model starts at k again;
an unknown label above stands for any state.  When the structure allows that reading,
nothing is added.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

import dbn

from ._grammar import _grammar_tables
from ._levels import LevelArrays, SubModel, _scatter
from ._reader import _Ctx, _positions
from .features import discrete_indices
from .spec import HHMMStructure, Level

__all__ = [
    "Move",
    "LabelledMove",
    "ForbiddenMoveError",
    "GrammarWidenedWarning",
    "labelled_moves",
    "forbidden_moves",
    "widen",
    "structure_from_labels",
    "move_text",
    "yaml_path",
    "labels_of",
]

#: the three kinds of move of a sub-HMM
START, TRANSITION, EXIT = "start", "transition", "exit"

#: the mass a move gets in an automaton row that has no other move to compare with
#: (a state that only loops on itself): 1 / the grammar's default duration of 10 frames
_LONE_MOVE = 0.1


@dataclass(frozen=True, order=True)
class Move:
    """One move of a sub-HMM: its level, its parent state and what it does.

    Attributes
    ----------
    level : int
        Code index of the level (0 = top).
    parent : int
        State index of the parent (level ``level - 1``); 0 for the top level.
    kind : {'start', 'transition', 'exit'}
    source : int
        The state left (-1 for a start).
    target : int
        The state entered (-1 for an exit).
    """

    level: int
    parent: int
    kind: str
    source: int
    target: int


@dataclass(frozen=True)
class LabelledMove:
    """A move seen in the labels of sequence ``sequence`` at frame ``frame`` (the first
    frame after the move)."""

    move: Move
    sequence: int
    frame: int
    #: for a transition below the top: the labels of the levels above it (0..level-1)
    #: at the move, -1 where unknown in both frames (a label known in one frame only is
    #: taken from it: unknown is unchanged); empty otherwise
    above: tuple[int, ...] = ()


class ForbiddenMoveError(dbn.errors.EvidenceError):
    """A labelled move that the grammar forbids, under ``strict_grammar``.

    Attributes
    ----------
    where : str
        The sequence's file or name.
    frame : int
        The first frame after the move (0-based).
    move : str
        The move as ``SHIFT: PUTBK -> LIFT``.
    path : str
        The YAML path of the spec entry to edit to allow it.
    """

    def __init__(self, message: str, where: str, frame: int, move: str, path: str):
        self.where, self.frame, self.move, self.path = where, frame, move, path
        super().__init__(message)


class GrammarWidenedWarning(UserWarning):
    """A labelled move the grammar forbade was added to the structure."""


# ------------------------------------------------------------------ reading moves
def labelled_moves(s: HHMMStructure, labels: Sequence[Sequence[np.ndarray | None]]) -> list:
    """Every move the labels show, in order of sequence, frame and level.

    Parameters
    ----------
    s : HHMMStructure
        Gives the depth (which level is the bottom).
    labels : list over sequences of list over levels of ndarray of int, shape (T,)
        State indices per frame, -1 = unlabelled; None for a level without labels.

    Returns
    -------
    list of LabelledMove
    """
    out: list[LabelledMove] = []
    D = s.depth
    for n, seq in enumerate(labels):
        seq = list(seq) + [None] * (D - len(seq))
        T = next((len(x) for x in seq if x is not None), 0)
        if T == 0:
            continue
        lab = np.stack(
            [np.full(T, -1, np.int64) if x is None else np.asarray(x, np.int64) for x in seq]
        )
        a, b = lab[:, :-1], lab[:, 1:]  # (D, T-1): the pairs of frames (t-1, t), t >= 1
        changed = (a >= 0) & (b >= 0) & (a != b)
        known = np.where(a >= 0, a, b)  # (D, T-1): each level's label across (t-1, t)
        # per level l: does a known label above l change between t-1 and t?
        above = np.zeros_like(changed)
        if D > 1:
            above[1:] = np.cumsum(changed, axis=0)[:-1] > 0
        frames = np.arange(1, T)
        for l in range(D):
            found = []  # (frame, order, Move[, labels above])
            if lab[l, 0] >= 0 and (l == 0 or lab[l - 1, 0] >= 0):
                k = 0 if l == 0 else int(lab[l - 1, 0])
                found.append((0, 1, Move(l, k, START, -1, int(lab[l, 0]))))
            if l == 0:
                step = changed[0]
                for t in frames[step]:
                    found.append(
                        (int(t), 0, Move(0, 0, TRANSITION, int(a[0, t - 1]), int(b[0, t - 1])))
                    )
            else:
                parent_known = (a[l - 1] >= 0) & (b[l - 1] >= 0)
                keeps = parent_known & ~above[l]
                ends = parent_known & above[l]
                both = (a[l] >= 0) & (b[l] >= 0)
                step = keeps & both & ((a[l] != b[l]) | (l == D - 1))
                for t in frames[step]:
                    k = int(a[l - 1, t - 1])
                    m = Move(l, k, TRANSITION, int(a[l, t - 1]), int(b[l, t - 1]))
                    found.append((int(t), 1, m, tuple(known[:l, t - 1].tolist())))
                for t in frames[ends & (a[l] >= 0)]:
                    found.append(
                        (int(t), 0, Move(l, int(a[l - 1, t - 1]), EXIT, int(a[l, t - 1]), -1))
                    )
                for t in frames[ends & (b[l] >= 0)]:
                    found.append(
                        (int(t), 2, Move(l, int(b[l - 1, t - 1]), START, -1, int(b[l, t - 1])))
                    )
            out.extend((x[0], l, x[1], LabelledMove(x[2], n, x[0], *x[3:])) for x in found)
    # within a sequence: by frame, then level, then exit / transition / start
    out.sort(key=lambda x: (x[3].sequence, x[0], x[1], x[2]))
    return [x[3] for x in out]


# ------------------------------------------------------------------ checking moves
def _allowed(lv: Level, m: Move, first: bool, top_finish: bool) -> bool:
    """Whether the structure gives move ``m`` a non-zero probability (``first``: the
    start is at frame 0, drawn from ``initial`` instead of ``restart``)."""
    k = m.parent
    children = lv.children[k]
    for state in (m.source, m.target):
        if state >= 0 and state not in children:
            return False
    end = lv.end[k] if lv.end is not None else np.zeros(lv.card)
    if m.kind == START:
        return bool((lv.initial if first else lv.restart)[k, m.target] > 0)
    if m.kind == EXIT:
        return bool(end[m.source] > 0)
    go = (1.0 - end[m.source]) * lv.trans[k, m.source, m.target] > 0
    if m.level == 0 and top_finish:  # the top may also finish and restart
        go = go or (end[m.source] > 0 and lv.restart[0, m.target] > 0)
    return bool(go)


def _anew(s: HHMMStructure, l: int, k: int, above: Sequence[int]) -> bool:
    """Whether state ``k`` of level ``l`` may be left and entered again while the labels
    of the levels above (``above[:l]``, -1 = unknown: any parent) stay the same: a self
    transition k -> k of its parent's sub-model (at the top also a finish and restart),
    or, below the top, the parent's sub-model exiting after k, the parent entered anew
    (recursively) and its sub-model starting at k again."""
    lv = s.levels[l]
    if l == 0:
        return _allowed(lv, Move(0, 0, TRANSITION, k, k), False, s.top_finish)
    parents = [above[l - 1]] if above[l - 1] >= 0 else range(s.levels[l - 1].card)
    for p in parents:
        if _allowed(lv, Move(l, p, TRANSITION, k, k), False, s.top_finish):
            return True
        if (
            _allowed(lv, Move(l, p, EXIT, k, -1), False, s.top_finish)
            and _allowed(lv, Move(l, p, START, -1, k), False, s.top_finish)
            and _anew(s, l - 1, p, above)
        ):
            return True
    return False


def _restarted(s: HHMMStructure, lm: LabelledMove) -> bool:
    """Whether transition i -> j of sub-model k (its parent's label unchanged) is also
    read as k's sub-model exiting after i, k entered anew (:func:`_anew`) and its
    sub-model starting at j, and the structure allows that reading."""
    m = lm.move
    if m.kind != TRANSITION or m.level == 0 or len(lm.above) != m.level:
        return False
    lv = s.levels[m.level]
    return (
        _allowed(lv, Move(m.level, m.parent, EXIT, m.source, -1), False, s.top_finish)
        and _allowed(lv, Move(m.level, m.parent, START, -1, m.target), False, s.top_finish)
        and _anew(s, m.level - 1, m.parent, lm.above)
    )


def forbidden_moves(s: HHMMStructure, moves: Sequence[LabelledMove]) -> list[LabelledMove]:
    """The labelled moves ``s`` forbids, each once (its first occurrence).

    A transition i -> j of sub-model k under unchanged labels above is not forbidden
    when the structure allows reading it as k exiting after i and starting again at j
    (:func:`_restarted`).  The self loop of a bottom state that is no child of the
    sub-model yet is not listed: the move that makes it a child brings it
    (:func:`widen`)."""
    out, seen = [], set()
    allowed: dict[tuple, bool] = {}  # most moves recur every few frames
    bottom = s.depth - 1
    for lm in moves:
        m = lm.move
        if m in seen:
            continue
        lv = s.levels[m.level]
        if (
            m.level == bottom
            and m.source == m.target >= 0
            and m.source not in lv.children[m.parent]
        ):
            continue
        key = (m, lm.frame == 0)
        if key not in allowed:
            allowed[key] = _allowed(lv, m, lm.frame == 0, s.top_finish)
        if allowed[key]:
            continue
        key = (m, lm.above)
        if key not in allowed:
            allowed[key] = _restarted(s, lm)
        if not allowed[key]:
            seen.add(m)
            out.append(lm)
    return out


def move_text(s: HHMMStructure, m: Move) -> str:
    """``SHIFT: PUTBK -> LIFT``, ``SHIFT: start -> GRMID``, ``SHIFT: RELSE -> end``; the
    top level's sub-HMM is named after the level (``task: APPRH -> POUR``)."""
    lv = s.levels[m.level]
    owner = lv.name if m.level == 0 else s.levels[m.level - 1].states[m.parent]
    a = "start" if m.source < 0 else lv.states[m.source]
    b = "end" if m.target < 0 else lv.states[m.target]
    return f"{owner}: {a} -> {b}"


def yaml_path(raw: Mapping[str, Any], s: HHMMStructure, m: Move) -> str:
    """The YAML path of the spec entry that forbids ``m`` (what to edit to allow it).

    ``raw`` is the spec as read (a grammar, explicit tables, or a model file's
    ``to_spec``).
    """
    lv = s.levels[m.level]
    levels = raw.get("levels") or []
    raw_level = levels[m.level] if m.level < len(levels) else {}
    base = f"levels[{m.level}]"
    if m.level == 0:
        sub = raw_level
    else:
        name = s.levels[m.level - 1].states[m.parent]
        models = raw_level.get("models") or {}
        if name in models:
            sub, base = models[name], f"{base}.models.{name}"
        else:  # a level-wide grammar (from_labels) stands for the missing sub-models
            sub, base = {"grammar": raw_level.get("grammar")}, base
    sub = sub if isinstance(sub, Mapping) else {}
    children = lv.children[m.parent]
    outside = [x for x in (m.source, m.target) if x >= 0 and x not in children]
    if outside and "children" in sub:
        return f"{base}.children"
    source = lv.states[m.source] if m.source >= 0 else None
    grammar = sub.get("grammar")
    if m.level == 0 and lv.restart_after_child and m.kind == TRANSITION:
        return f"{base}.grammar.starts" if isinstance(grammar, Mapping) else f"{base}.restart"
    if isinstance(grammar, Mapping):
        if m.kind == START:
            return f"{base}.grammar.starts"
        if m.kind == EXIT:
            return f"{base}.grammar.exits"
        if m.source == m.target:
            return f"{base}.grammar.self_loops"
        return f"{base}.grammar.successors.{source}"
    if grammar is not None:  # from_labels, or a level-wide grammar
        return f"{base}.grammar"
    if m.kind == START:
        return f"{base}.start"
    if m.kind == EXIT:
        return f"{base}.end"
    if "transitions" in sub:
        return f"{base}.transitions.{source}"
    return f"{base}.children" if "children" in sub else base


# ------------------------------------------------------------------ widening
def _copy_level(lv: Level) -> Level:
    """A copy of ``lv`` whose arrays (and children) can be changed."""
    return replace(
        lv,
        children=[c.copy() for c in lv.children],
        **{
            key: None if getattr(lv, key) is None else np.array(getattr(lv, key))
            for key in (
                "initial",
                "restart",
                "trans",
                "end",
                "zero_initial",
                "zero_restart",
                "zero_trans",
                "zero_end",
            )
        },
        from_labels=list(lv.from_labels),
    )


def _add_child(lv: Level, k: int, c: int, bottom: bool) -> None:
    """Make state c a child of parent k: no start, no move into it, and from it only
    what the moves being added give; at the bottom level its self loop (a primitive
    lasts several frames; stay 1 - 1/10), above it a self loop that stands in until
    the first move out of c replaces it."""
    lv.children[k] = np.union1d(lv.children[k], [c]).astype(np.int64)
    for vec, zero in ((lv.initial, lv.zero_initial), (lv.restart, lv.zero_restart)):
        vec[k, c], zero[k, c] = 0.0, True
    lv.trans[k, c] = 0.0
    lv.zero_trans[k, c] = True
    lv.trans[k, :, c] = 0.0
    lv.zero_trans[k, :, c] = True
    lv.trans[k, c, c] = 1.0
    lv.zero_trans[k, c, c] = not bottom
    if lv.end is not None:
        lv.end[k, c], lv.zero_end[k, c] = 0.0, True


def _add_start(lv: Level, k: int, j: int) -> None:
    """Allow start j of sub-model k, at slice 1 and after a restart, with the mass of
    the row's other starts (their mean), the row then renormalised."""
    for vec, zero in ((lv.initial, lv.zero_initial), (lv.restart, lv.zero_restart)):
        row = vec[k]
        if row[j] > 0:
            continue
        others = row[row > 0]
        row[j] = others.mean() if others.size else 1.0
        row /= row.sum()
        zero[k, j] = False


def _add_move(lv: Level, k: int, i: int, j: int, placeholder: bool) -> None:
    """Allow i -> j (j = -1: i -> end) in sub-model k, as the grammar's automaton would:
    the row Afull(i) = [(1 - end) A(i, :), end] gets the mean mass of its other moves
    out of i (or 1/10 if it has none), is renormalised and split back into A and end.
    A self loop added to a row gets the grammar's default stay of 1 - 1/10."""
    n = lv.card
    end = 0.0 if lv.end is None else float(lv.end[k, i])
    full = np.append((1.0 - end) * lv.trans[k, i], end)
    if placeholder:  # the stand-in self loop of a new child: not a move of the data
        full[:] = 0.0
    if j == i:  # a self loop: the grammar's default stay, the other moves scaled down
        total = full.sum()
        if total > 0:
            full *= _LONE_MOVE / total
        full[i] = 1.0 - _LONE_MOVE
    else:
        leave = np.delete(full, i)
        leave = leave[leave > 0]
        full[n if j < 0 else j] = leave.mean() if leave.size else _LONE_MOVE
    full /= full.sum()
    new_end = full[n]
    if lv.end is not None:
        lv.end[k, i] = new_end
        if new_end > 0:
            lv.zero_end[k, i] = False
    if new_end < 1.0:
        lv.trans[k, i] = full[:n] / (1.0 - new_end)
    else:  # a state that always ends keeps a valid self loop (its row is never used)
        lv.trans[k, i] = 0.0
        lv.trans[k, i, i] = 1.0
    lv.zero_trans[k, i] = lv.trans[k, i] == 0


def widen(s: HHMMStructure, moves: Sequence[Move]) -> HHMMStructure:
    """A copy of ``s`` that allows ``moves``: their entries unmasked (learnable, with
    the level's prior in the M-step) and given initial mass as a grammar move.

    States a move needs as children of its parent become children.  ``s`` is not
    changed.
    """
    levels = list(s.levels)
    touched: set[int] = set()
    placeholders: set[tuple[int, int, int]] = set()
    for m in moves:
        if m.level not in touched:
            levels[m.level] = _copy_level(levels[m.level])
            touched.add(m.level)
        lv, k = levels[m.level], m.parent
        for c in (m.source, m.target):
            if c >= 0 and c not in lv.children[k]:
                bottom = m.level == s.depth - 1
                _add_child(lv, k, c, bottom)
                if not bottom:
                    placeholders.add((m.level, k, c))
        if m.kind == START:
            _add_start(lv, k, m.target)
            continue
        if m.level == 0 and lv.restart_after_child:  # every move is a restart
            _add_start(lv, 0, m.target)
            lv.trans[0] = lv.restart[0]
            lv.zero_trans[0] = lv.zero_restart[0]
            continue
        key = (m.level, k, m.source)
        _add_move(lv, k, m.source, m.target, key in placeholders)
        placeholders.discard(key)
    return replace(s, levels=levels)


# ------------------------------------------------------------------ grammar: from_labels
def structure_from_labels(
    s: HHMMStructure, moves: Sequence[LabelledMove], source: str | None = None
) -> tuple[HHMMStructure, list[str]]:
    """``s`` with every ``grammar: from_labels`` sub-model built from the labelled moves.

    Its starts, transitions (with self loops) and exits are exactly those seen, read as
    a grammar (uniform starts; from each state, stay ``1 - 1/duration`` if its self loop
    was seen, the rest shared between the moves seen out of it).  A state seen in no
    move out of it keeps a self loop (it never leaves), and a sub-model whose start was
    never seen (its parent unlabelled where it begins) may start in any child seen under
    it.  The sub-models are then ordinary, with their zeros fixed as the level says.

    Returns
    -------
    (HHMMStructure, list of str)
        The new structure (``s`` itself if it has no such sub-model) and notes on the
        sub-models that the labels could not determine.
    """
    if not any(d is not None for lv in s.levels for d in lv.from_labels):
        return s, []
    seen: dict[tuple[int, int], dict[str, Any]] = {}
    for lm in moves:
        m = lm.move
        entry = seen.setdefault((m.level, m.parent), {"starts": set(), "succ": {}, "exits": set()})
        if m.kind == START:
            entry["starts"].add(m.target)
        elif m.kind == EXIT:
            entry["exits"].add(m.source)
        else:
            entry["succ"].setdefault(m.source, set()).add(m.target)
    ctx = _Ctx(source)
    notes: list[str] = []
    levels = list(s.levels)
    for l, lv in enumerate(s.levels):
        if not any(d is not None for d in lv.from_labels):
            continue
        lv = _copy_level(lv)
        out = LevelArrays(
            lv.initial,
            lv.restart,
            lv.trans,
            lv.end,
            lv.zero_initial,
            lv.zero_restart,
            lv.zero_trans,
            lv.zero_end,
        )
        for k, duration in enumerate(lv.from_labels):
            if duration is None:
                continue
            owner = lv.name if l == 0 else s.levels[l - 1].states[k]
            got = seen.get((l, k))
            if got is None:
                notes.append(f"{owner}: no labelled move, grammar from_labels left open")
                lv.from_labels[k] = None
                continue
            used = set(got["starts"]) | set(got["exits"]) | set(got["succ"])
            for targets in got["succ"].values():
                used |= targets
            children = sorted(set(lv.children[k].tolist()) | used)
            names = [lv.states[c] for c in children]
            starts = sorted(got["starts"])
            if not starts:
                starts = sorted(used)
                notes.append(f"{owner}: no labelled start; it may start in any child seen under it")
            successors = {}
            for c in children:
                nxt = sorted(got["succ"].get(c, ()))
                if not nxt and c not in got["exits"]:
                    nxt = [c]  # no move seen out of c: it stays (never a dead end)
                successors[lv.states[c]] = [lv.states[x] for x in nxt]
            g = {
                "starts": [lv.states[c] for c in starts],
                "successors": successors,
                "exits": [lv.states[c] for c in sorted(got["exits"])]
                if lv.end is not None
                else names,
                "self_loops": False,
                "duration": {lv.states[c]: float(duration[c]) for c in children},
            }
            tables = _grammar_tables(ctx, g, names, f"levels[{l}].grammar (from labels)", False)
            sub = SubModel(names, tables if lv.end is not None else tables.without_end())
            lv.children[k] = _scatter(sub, _positions(lv.states), k, out, lv.fixed_zeros)
            lv.from_labels[k] = None
        levels[l] = lv
    return replace(s, levels=levels), notes


def labels_of(levels: Sequence[str], states, seqs: Sequence[Mapping[str, Any]]) -> list:
    """Per sequence, per level, the label indices (None for a level it lacks)."""
    out = []
    for seq in seqs:
        row = []
        for name in levels:
            v = seq.get(name)
            row.append(None if v is None else discrete_indices(v, states(name), f"level '{name}'"))
        out.append(row)
    return out

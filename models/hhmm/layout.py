"""The layout of the compiled Q and F tables, described once.

Every reader and writer of the compiled HHMM's tables (the compiler, the read-back of
learned parameters, the sequence-observation modulation) asks these structures which
row holds what, instead of redoing the index arithmetic.

A table's rows follow the engine's convention: row-major over the parents in the
order ``previous`` then ``same`` (DynamicBayesianNetwork), the last parent varying
fastest.  The parents and the row kinds are those of DESIGN.md, "Semantics":

``Q_l`` (:class:`QTableLayout`), parents ``[Q_l(t-1), F_{l+1}(t-1), F_l(t-1), Q_0 .. Q_{l-1}]``
    (``F_{l+1}`` absent at the bottom, ``F_l`` absent at a top level without finish
    flag).  Rows are ``copy`` (F_{l+1} = false: Q_l(t) = Q_l(t-1)), ``restart``
    (F_{l+1} = F_l = true, or every finished child of a ``restart_after_child`` top:
    pi^d_k), ``transition`` (F_{l+1} = true, F_l = false: A^d_k(i, .)) and
    ``unreachable`` (a previous state i that is no child of k).  The slice-0 table
    (parents ``[Q_0 .. Q_{l-1}]``) has ``initial`` rows only.

``F_l`` (:class:`FTableLayout`), parents ``[Q_0 .. Q_l, F_{l+1}]``
    Rows are ``running`` (F_{l+1} = false: the level below runs, F_l = false),
    ``unreachable`` and ``end`` (P(F_l = true) = A^d_k(i, end)).

A bottom level with minimum durations (``min_frames`` n_i > 1) has a duration counter
``D_l`` (the frames its current segment has lasted, minus one, capped at n_i - 1):
``D_l(t-1)`` is the last previous-slice parent of ``Q_l`` and ``D_l(t)`` the last
parent of ``F_l``.  While ``D < n_i - 1`` state i can neither move on (its transition
rows are ``copy`` rows) nor end (its F rows are ``running``): an explicit minimum
segment length, with the geometric tail of the self loop above it (the expanded-state
duration model of hidden semi-Markov models, Yu 2010 sec. 3.1, with the n_i phases of
a state sharing its emissions).

Only the immediate parent k = Q_{l-1} matters to a row's content; rows that differ
in the ancestors above it are tied (they share parameters), and the functions
mapping (k, i) to a row give the first such row, all others above it at 0.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .spec import HHMMStructure, duration_node, finish_node

__all__ = [
    "Row",
    "QTableLayout",
    "FTableLayout",
    "q_layout",
    "f_layout",
    "q_parents",
    "f_parents",
    "d_parents",
    "duration_cards",
    "duration_states",
]


class Row(enum.Enum):
    """What a row of a compiled Q or F table holds."""

    COPY = "copy"  # Q: the level below still runs, the state is copied (fixed)
    TRANSITION = "trans"  # Q: A^d_k(i, .)
    RESTART = "restart"  # Q: pi^d_k, the parent chose anew (tied over i)
    UNREACHABLE = "unreachable"  # Q or F: Q_l = i is no child of k (fixed)
    INITIAL = "initial"  # slice-0 Q: pi^d_k at t = 1
    RUNNING = "no"  # F: the level below still runs, no end (fixed)
    END = "end"  # F: [1 - A^d_k(i, end), A^d_k(i, end)]


def _rows(cards: tuple[int, ...]) -> np.ndarray:
    """Every parent configuration in row order, shape (n_rows, n_parents)."""
    if not cards:  # no parents: one row
        return np.zeros((1, 0), dtype=np.int64)
    return np.indices(cards, dtype=np.int64).reshape(len(cards), -1).T


def _row(cards: tuple[int, ...], at: dict[int, int]) -> int:
    """The first row whose parents at the given axes have the given values."""
    if not cards:
        return 0
    return int(np.ravel_multi_index([at.get(a, 0) for a in range(len(cards))], cards))


def _members(children: tuple[np.ndarray, ...], card: int) -> np.ndarray:
    """(K, card) bool: state i is a child of parent state k."""
    out = np.zeros((len(children), card), dtype=bool)
    for k, idx in enumerate(children):
        out[k, idx] = True
    return out


def _young(
    cfg: np.ndarray, axis: int | None, min_frames: np.ndarray | None, i: np.ndarray
) -> np.ndarray:
    """(n_rows,) bool: the row's duration counter says state i has lasted fewer than
    its minimum (D < n_i - 1); all False without a counter."""
    if axis is None:
        return np.zeros(len(cfg), dtype=bool)
    return cfg[:, axis] < min_frames[i] - 1


@dataclass(frozen=True)
class QTableLayout:
    """Rows of the compiled tables of Q_l: slices t >= 1 and slice 0.

    Attributes
    ----------
    level : int
        l, 0 = top.
    node : str
        The level's name (the Q node).
    card : int
        Number of states of the level.
    previous, same : tuple of str
        Previous-slice and same-slice parents; the table's parents are
        ``previous + same``, the slice-0 table's ``same``.
    cards : tuple of int
        Cardinalities of ``previous + same``.
    below_axis, own_axis, parent_axis : int or None
        Positions in ``previous + same`` of F_{l+1}, F_l and Q_{l-1} (None where the
        level has no such parent).  Q_l(t-1) is at position 0.
    restart_after_child : bool
        The top level restarts after every finished child (its transition rows are
        restart rows).
    children : tuple of ndarray
        Per parent state k, the indices of its children at this level.
    duration_axis : int or None
        Position of D_l(t-1) in ``previous`` (a level with minimum durations).
    min_frames : ndarray of int (card,) or None
        n_i, with ``duration_axis``.
    """

    level: int
    node: str
    card: int
    previous: tuple[str, ...]
    same: tuple[str, ...]
    cards: tuple[int, ...]
    below_axis: int | None
    own_axis: int | None
    parent_axis: int | None
    restart_after_child: bool
    children: tuple[np.ndarray, ...]
    duration_axis: int | None = None
    min_frames: np.ndarray | None = None

    @property
    def parents(self) -> tuple[str, ...]:
        return self.previous + self.same

    @property
    def initial_cards(self) -> tuple[int, ...]:
        """Cardinalities of the slice-0 table's parents (``same``)."""
        return self.cards[len(self.previous) :]

    def rows(self) -> Iterator[tuple[Row, int, int]]:
        """``(kind, k, i)`` for every row of the t >= 1 table, in row order: the row's
        kind, its immediate parent state k (0 at the top) and previous state i."""
        cfg = _rows(self.cards)
        i = cfg[:, 0]
        below = cfg[:, self.below_axis] if self.below_axis is not None else np.ones_like(i)
        own = cfg[:, self.own_axis] if self.own_axis is not None else np.zeros_like(i)
        k = cfg[:, self.parent_axis] if self.parent_axis is not None else np.zeros_like(i)
        member = _members(self.children, self.card)[k, i]
        young = _young(cfg, self.duration_axis, self.min_frames, i)
        for r in range(len(cfg)):
            if below[r] == 0 or (young[r] and own[r] == 0):
                kind = Row.COPY  # the level below still runs, or state i is too young
            elif own[r] == 1 or self.restart_after_child:  # the parent (re)starts it
                kind = Row.RESTART
            elif not member[r]:  # Q_l(t-1) = i is no child of k
                kind = Row.UNREACHABLE
            else:
                kind = Row.TRANSITION
            yield kind, int(k[r]), int(i[r])

    def initial_rows(self) -> Iterator[tuple[Row, int]]:
        """``(Row.INITIAL, k)`` for every row of the slice-0 table, in row order."""
        for cfg in _rows(self.initial_cards):
            yield Row.INITIAL, int(cfg[-1]) if self.level > 0 else 0

    def _at(self, k: int, i: int, own: int) -> dict[int, int]:
        at = {0: i}
        if self.below_axis is not None:
            at[self.below_axis] = 1  # the level below finished
        if self.own_axis is not None:
            at[self.own_axis] = own
        if self.parent_axis is not None:
            at[self.parent_axis] = k
        if self.duration_axis is not None:
            at[self.duration_axis] = int(self.min_frames[i]) - 1  # old enough to move
        return at

    def transition_row(self, k: int, i: int) -> int:
        """The row used when the level below finished and this level did not, with
        previous state i under parent k: A^d_k(i, .) (a restart row under
        ``restart_after_child``)."""
        return _row(self.cards, self._at(k, i, 0))

    def restart_row(self, k: int) -> int | None:
        """The first row holding pi^d_k for a restart at t > 1 (None: a top level that
        never restarts, having neither finish flag nor ``restart_after_child``)."""
        if self.own_axis is not None:
            return _row(self.cards, self._at(k, 0, 1))
        if self.restart_after_child:
            return self.transition_row(k, 0)
        return None

    def initial_row(self, k: int) -> int:
        """The first row of the slice-0 table holding pi^d_k."""
        at = {self.level - 1: k} if self.level > 0 else {}
        return _row(self.initial_cards, at)


@dataclass(frozen=True)
class FTableLayout:
    """Rows of the compiled table of F_l.

    Attributes
    ----------
    level : int
    node : str
        ``F_<level>``.
    parents : tuple of str
        ``Q_0 .. Q_l`` then F_{l+1} (absent at the bottom).
    cards : tuple of int
    state_axis, parent_axis, below_axis : int or None
        Positions of Q_l, Q_{l-1} (None at the top) and F_{l+1} (None at the bottom).
    children : tuple of ndarray
    duration_axis : int or None
        Position of D_l(t) (a level with minimum durations).
    min_frames : ndarray of int or None
    """

    level: int
    node: str
    parents: tuple[str, ...]
    cards: tuple[int, ...]
    state_axis: int
    parent_axis: int | None
    below_axis: int | None
    children: tuple[np.ndarray, ...]
    duration_axis: int | None = None
    min_frames: np.ndarray | None = None

    def rows(self) -> Iterator[tuple[Row, int, int]]:
        """``(kind, k, i)`` for every row in row order (i the level's state at t)."""
        cfg = _rows(self.cards)
        i = cfg[:, self.state_axis]
        below = cfg[:, self.below_axis] if self.below_axis is not None else np.ones_like(i)
        k = cfg[:, self.parent_axis] if self.parent_axis is not None else np.zeros_like(i)
        member = _members(self.children, self.cards[self.state_axis])[k, i]
        young = _young(cfg, self.duration_axis, self.min_frames, i)
        for r in range(len(cfg)):
            if below[r] == 0 or young[r]:  # the level below runs, or i is too young
                kind = Row.RUNNING
            elif not member[r]:
                kind = Row.UNREACHABLE
            else:
                kind = Row.END
            yield kind, int(k[r]), int(i[r])

    def end_row(self, k: int, i: int) -> int:
        """The first row holding [1 - A^d_k(i, end), A^d_k(i, end)]."""
        at = {self.state_axis: i}
        if self.parent_axis is not None:
            at[self.parent_axis] = k
        if self.below_axis is not None:
            at[self.below_axis] = 1
        if self.duration_axis is not None:
            at[self.duration_axis] = int(self.min_frames[i]) - 1
        return _row(self.cards, at)


def q_parents(s: HHMMStructure, l: int) -> tuple[list[str], list[str]]:
    """(previous-slice, same-slice) parents of Q_l in the compiled DBN."""
    names = [lv.name for lv in s.levels]
    prev = [names[l]]
    if l < s.depth - 1:
        prev.append(finish_node(names[l + 1]))
    if l > 0 or s.top_finish:
        prev.append(finish_node(names[l]))
    if s.levels[l].counts_duration:
        prev.append(duration_node(names[l]))
    return prev, names[:l]


def f_parents(s: HHMMStructure, l: int) -> list[str]:
    """Same-slice parents of F_l in the compiled DBN."""
    names = [lv.name for lv in s.levels]
    out = names[: l + 1]
    if l < s.depth - 1:
        out.append(finish_node(names[l + 1]))
    if s.levels[l].counts_duration:
        out.append(duration_node(names[l]))
    return out


def d_parents(s: HHMMStructure, l: int) -> tuple[list[str], list[str]]:
    """(previous-slice, same-slice) parents of the duration counter D_l: its own last
    value, whether the level finished and its state at t - 1, and its state at t."""
    name = s.levels[l].name
    return [duration_node(name), finish_node(name), name], [name]


def duration_cards(s: HHMMStructure, l: int) -> int:
    """Number of values of D_l: the largest minimum duration of the level's states."""
    return int(s.levels[l].min_frames.max())


def duration_states(s: HHMMStructure, l: int) -> tuple[str, ...]:
    """State names of D_l: ``d0`` (the segment's first frame) .. ``d{n - 1}``."""
    return tuple(f"d{j}" for j in range(duration_cards(s, l)))


def _cards(s: HHMMStructure, names: list[str]) -> tuple[int, ...]:
    card = {lv.name: lv.card for lv in s.levels}
    card |= {
        duration_node(lv.name): duration_cards(s, l)
        for l, lv in enumerate(s.levels)
        if lv.counts_duration
    }
    return tuple(card.get(n, 2) for n in names)  # finish flags have 2 states


def q_layout(s: HHMMStructure, l: int) -> QTableLayout:
    """The layout of Q_l's compiled tables in structure ``s``."""
    lv = s.levels[l]
    prev, same = q_parents(s, l)
    parents = prev + same
    below = finish_node(s.levels[l + 1].name) if l < s.depth - 1 else None
    return QTableLayout(
        level=l,
        node=lv.name,
        card=lv.card,
        previous=tuple(prev),
        same=tuple(same),
        cards=_cards(s, parents),
        below_axis=prev.index(below) if below is not None else None,
        own_axis=prev.index(finish_node(lv.name)) if finish_node(lv.name) in prev else None,
        parent_axis=len(prev) + l - 1 if l > 0 else None,
        restart_after_child=l == 0 and lv.restart_after_child,
        children=tuple(np.asarray(c) for c in lv.children),
        **_duration(lv, list(prev)),
    )


def f_layout(s: HHMMStructure, l: int) -> FTableLayout:
    """The layout of F_l's compiled table in structure ``s``."""
    lv = s.levels[l]
    parents = f_parents(s, l)
    return FTableLayout(
        level=l,
        node=finish_node(lv.name),
        parents=tuple(parents),
        cards=_cards(s, parents),
        state_axis=l,
        parent_axis=l - 1 if l > 0 else None,
        below_axis=l + 1 if l < s.depth - 1 else None,
        children=tuple(np.asarray(c) for c in lv.children),
        **_duration(lv, parents),
    )


def _duration(lv, parents: list[str]) -> dict:
    """The layout's ``duration_axis`` and ``min_frames`` (empty without a counter)."""
    if not lv.counts_duration:
        return {}
    return {
        "duration_axis": parents.index(duration_node(lv.name)),
        "min_frames": np.asarray(lv.min_frames),
    }

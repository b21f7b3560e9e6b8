"""Grammar tables: a sub-HMM's allowed starts, successors, exits and mean durations
(docs/hhmm_spec.md, "grammar") turned into probability tables with their structural
zeros; ``grammar: from_labels`` (the structure read from the labels, models.hhmm.moves).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ._reader import _Ctx, _positions, _some

_GRAMMAR_KEYS = {"starts", "successors", "exits", "self_loops", "duration"}


class GrammarTables(NamedTuple):
    """A sub-HMM's tables over its children (n of them) and their structural zeros
    (a named result: it also unpacks as ``start, trans, end, zs, zt, ze``).

    Attributes
    ----------
    start : ndarray, shape (n,)
    trans : ndarray, shape (n, n)
        A(i, j) given that the level does not end.
    end : ndarray, shape (n,), or None
        A(i, end); None for a level without finish flag.
    zero_start, zero_trans, zero_end : ndarray of bool
        Where the grammar forbids a move (same shapes; ``zero_end`` None with ``end``).
    """

    start: np.ndarray
    trans: np.ndarray
    end: np.ndarray | None
    zero_start: np.ndarray
    zero_trans: np.ndarray
    zero_end: np.ndarray | None

    def without_end(self) -> GrammarTables:
        """The same tables for a level that never finishes."""
        return self._replace(end=None, zero_end=None)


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
) -> GrammarTables:
    """Turn a grammar into its tables (start, trans, end) and structural-zero masks.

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
    return GrammarTables(start, trans, end, start == 0, zero_trans, end == 0)

"""Compile an :class:`~models._spec.HHMMStructure` to a ``kind: dbn`` spec, and back.

The DBN follows Murphy & Paskin (2001), sec. 3, and BNT's ``mk_hhmm`` exactly
(DESIGN.md, "models/: the HHMM plugin").  Per slice, for levels l = 0..D-1 (top to
bottom; d = l + 1 in the papers):

``Q_l``  previous-slice parents ``[Q_l, F_{l+1}, F_l]`` (``F_{l+1}`` absent at the
         bottom, where the level below "always finished"; ``F_l`` absent at a top
         level without finish flag), same-slice parents ``[Q_0 .. Q_{l-1}]``.  Rows:

         * ``F_{l+1} = false``: copy, Q_l = Q_l(t-1) (fixed rows);
         * ``F_{l+1} = true, F_l = false``: A^d_k(i, .) (tied over ancestors above the
           parent, as the sub-model depends on the immediate parent k only);
         * ``F_{l+1} = true, F_l = true``: pi^d_k restart, tied over the previous state i
           (the parent chose anew; the row does not depend on i).

``F_l``  same-slice parents ``[Q_0 .. Q_l, F_{l+1}]``: ``F_{l+1} = false`` gives
         false (fixed rows); otherwise P(F_l = true) = A^d_k(i, end) (eq. 4 of the paper).

Slice 0 uses separate ``initial`` CPDs for the Q nodes (pi^d_k at t = 1), learned
apart from the restart rows, as BNT does.  Structural zeros are fixed entries when the
level's ``zeros`` is ``fixed``.  Table rows follow the engine's convention: row-major
over previous-slice parents then same-slice parents, the last varying fastest.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from .spec import FLAG_STATES, HHMMStructure, finish_node

__all__ = ["compile_dbn", "q_parents", "f_parents", "read_parameters"]


def q_parents(s: HHMMStructure, l: int) -> tuple[list[str], list[str]]:
    """(previous-slice, same-slice) parents of Q_l in the compiled DBN."""
    names = [lv.name for lv in s.levels]
    prev = [names[l]]
    if l < s.depth - 1:
        prev.append(finish_node(names[l + 1]))
    if l > 0 or s.top_finish:
        prev.append(finish_node(names[l]))
    return prev, names[:l]


def f_parents(s: HHMMStructure, l: int) -> list[str]:
    """Same-slice parents of F_l in the compiled DBN."""
    names = [lv.name for lv in s.levels]
    out = names[: l + 1]
    if l < s.depth - 1:
        out.append(finish_node(names[l + 1]))
    return out


def _cards(s: HHMMStructure, names: list[str]) -> list[int]:
    level_card = {lv.name: lv.card for lv in s.levels}
    return [level_card.get(n, 2) for n in names]


class _Rows:
    """Accumulates table rows with their fixed masks and tie-group keys."""

    def __init__(self, card: int):
        self.card = card
        self.table: list[np.ndarray] = []
        self.fixed: list[np.ndarray] = []
        self.keys: list[Any] = []

    def add(self, row: np.ndarray, fixed: np.ndarray | bool, key: Any) -> None:
        self.table.append(np.asarray(row, dtype=float))
        self.fixed.append(np.broadcast_to(np.asarray(fixed, dtype=bool), (self.card,)))
        self.keys.append(key)

    def cpd(self, prior: float = 0.0) -> dict[str, Any]:
        """The tabular cpd mapping; ``prior`` is a pseudo-count per learnable entry of
        a parameter group, spread over the group's tied rows (their counts pool)."""
        table = np.array(self.table)
        fixed = np.array(self.fixed)
        groups: dict[Any, int] = {}
        tie = np.array([groups.setdefault(k, len(groups)) for k in self.keys])
        out: dict[str, Any] = {"table": table.tolist()}
        if fixed.any():
            whole = fixed.all(axis=1) | ~fixed.any(axis=1)
            out["fixed"] = (fixed[:, 0] if whole.all() else fixed).tolist()
        if len(groups) < len(tie):
            out["tie"] = tie.tolist()
        if prior > 0:
            size = np.bincount(tie)[tie]
            out["prior"] = np.where(fixed, 0.0, prior / size[:, None]).tolist()
        return out


def _q_cpd(s: HHMMStructure, l: int) -> dict[str, Any]:
    lv = s.levels[l]
    prev, same = q_parents(s, l)
    rows = _Rows(lv.card)
    has_below = l < s.depth - 1
    has_own = l > 0 or s.top_finish  # F_l is a previous-slice parent
    zt = lv.zero_trans if lv.fixed_zeros else np.zeros_like(lv.zero_trans)
    zr = lv.zero_restart if lv.fixed_zeros else np.zeros_like(lv.zero_restart)
    for config in itertools.product(*(range(c) for c in _cards(s, prev + same))):
        i = config[0]
        below = config[1] if has_below else 1  # the bottom's "level below" always finished
        own = config[-1 - len(same)] if has_own else 0
        k = config[len(prev) + l - 1] if l > 0 else 0  # immediate parent (root for the top)
        if below == 0:  # the level below is still running: copy
            rows.add(np.eye(lv.card)[i], True, ("copy", config))
        elif own == 1:  # this level finished too: the parent restarts it
            rows.add(lv.restart[k], zr[k], ("restart", k))
        elif l == 0 and lv.restart_after_child:  # the paper's eq. 2: restart every time
            rows.add(lv.restart[k], zr[k], ("restart", k))
        elif i not in lv.children[k]:  # Q_l(t-1) = i is no child of k: unreachable
            rows.add(lv.trans[k, i], True, ("unreachable", config))
        else:
            rows.add(lv.trans[k, i], zt[k, i], ("trans", k, i))
    return rows.cpd(lv.prior)


def _q_initial(s: HHMMStructure, l: int) -> dict[str, Any]:
    lv = s.levels[l]
    rows = _Rows(lv.card)
    zi = lv.zero_initial if lv.fixed_zeros else np.zeros_like(lv.zero_initial)
    for config in itertools.product(*(range(c) for c in _cards(s, q_parents(s, l)[1]))):
        k = config[-1] if l > 0 else 0
        rows.add(lv.initial[k], zi[k], ("initial", k))
    return rows.cpd(lv.prior)


def _f_cpd(s: HHMMStructure, l: int) -> dict[str, Any]:
    lv = s.levels[l]
    parents = f_parents(s, l)
    rows = _Rows(2)
    has_below = l < s.depth - 1
    ze = lv.zero_end if lv.fixed_zeros else np.zeros_like(lv.zero_end)
    for config in itertools.product(*(range(c) for c in _cards(s, parents))):
        below = config[-1] if has_below else 1
        i = config[l]
        k = config[l - 1] if l > 0 else 0
        if below == 0:  # a level can only finish when the level below finished
            rows.add([1.0, 0.0], True, ("no", config))
        elif i not in lv.children[k]:
            rows.add([1.0, 0.0], True, ("unreachable", config))
        else:
            e = lv.end[k, i]
            rows.add([1.0 - e, e], [False, ze[k, i]], ("end", k, i))
    return rows.cpd(lv.prior)


def compile_dbn(s: HHMMStructure) -> dict[str, Any]:
    """The ``kind: dbn`` spec of the HHMM (DESIGN.md's minimum spec format).

    Returns
    -------
    dict
        ``{"kind": "dbn", "nodes": {...}}`` with nodes, in topological order, the Q
        nodes (named by their levels), the finish flags ``F_<level>`` (states
        ``[false, true]``) and the observation nodes.
    """
    nodes: dict[str, Any] = {}
    for l, lv in enumerate(s.levels):
        prev, same = q_parents(s, l)
        nodes[lv.name] = {
            "type": "discrete",
            "states": list(lv.states),
            "parents": same,
            "previous": prev,
            "initial": _q_initial(s, l),
            "cpd": _q_cpd(s, l),
        }
    for l in reversed(range(s.depth)):
        if l == 0 and not s.top_finish:
            continue
        nodes[finish_node(s.levels[l].name)] = {
            "type": "discrete",
            "states": list(FLAG_STATES),
            "parents": f_parents(s, l),
            "cpd": _f_cpd(s, l),
        }
    for ob in s.observations:
        node = {k: v for k, v in ob.node.items()}
        node["parents"] = list(ob.depends_on)
        nodes[ob.name] = node
    return {"kind": "dbn", "nodes": nodes}


def _first_config(cards: list[int], fixed: dict[int, int]) -> tuple[int, ...]:
    return tuple(fixed.get(a, 0) for a in range(len(cards)))


def read_parameters(
    s: HHMMStructure, tables: dict[str, np.ndarray], initial: dict[str, np.ndarray]
) -> None:
    """Copy learned tables of the compiled DBN back into ``s``'s levels (in place).

    Parameters
    ----------
    tables : dict of str -> ndarray (P, card)
        Tables of the Q and F nodes for slices t >= 1.
    initial : dict of str -> ndarray (P, card)
        Slice-0 tables of the Q nodes.
    """
    for l, lv in enumerate(s.levels):
        prev, same = q_parents(s, l)
        cards = _cards(s, prev + same)
        q = np.asarray(tables[lv.name]).reshape(*cards, lv.card)
        q0 = np.asarray(initial[lv.name]).reshape(*_cards(s, same), lv.card)
        has_below = l < s.depth - 1
        own_axis = len(prev) - 1 if (l > 0 or s.top_finish) else None
        f = None
        if lv.end is not None:
            fp = f_parents(s, l)
            f = np.asarray(tables[finish_node(lv.name)]).reshape(*_cards(s, fp), 2)
        for k in range(lv.n_parents):
            anc = {len(prev) + l - 1: k} if l > 0 else {}
            base = {**anc}
            if has_below:
                base[1] = 1
            trans_at = dict(base)
            if own_axis is not None:
                trans_at[own_axis] = 0
            for i in lv.children[k]:
                trans_at[0] = int(i)
                lv.trans[k, i] = q[_first_config(cards, trans_at)]
            if own_axis is not None:
                restart_at = dict(base)
                restart_at[own_axis] = 1
                lv.restart[k] = q[_first_config(cards, restart_at)]
            elif l == 0 and lv.restart_after_child:
                lv.restart[k] = q[_first_config(cards, trans_at)]
            lv.initial[k] = q0[_first_config(_cards(s, same), {l - 1: k} if l > 0 else {})]
            if f is not None:
                for i in lv.children[k]:
                    at = {l: int(i)}
                    if l > 0:
                        at[l - 1] = k
                    if has_below:
                        at[l + 1] = 1
                    lv.end[k, i] = f[_first_config(_cards(s, f_parents(s, l)), at)][1]

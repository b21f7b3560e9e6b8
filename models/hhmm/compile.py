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

``D_l``  (a bottom level with ``min_frames``: explicit minimum durations, described in
         :mod:`models.hhmm.layout`)
         previous-slice parents ``[D_l, F_l, Q_l]``, same-slice ``[Q_l]``: 0 when a
         segment begins (F_l(t-1) true or Q_l(t) != Q_l(t-1)), else
         min(D_l(t-1) + 1, n_i - 1) for Q_l(t) = i; fixed rows.  ``Q_l`` then has
         D_l(t-1) as its last previous-slice parent and ``F_l`` has D_l(t) as its last
         parent (:mod:`models.hhmm.layout`).

Slice 0 uses separate ``initial`` CPDs for the Q nodes (pi^d_k at t = 1), learned
apart from the restart rows, as BNT does.  Structural zeros are fixed entries when the
level's ``zeros`` is ``fixed``.  Table rows follow the engine's convention: row-major
over previous-slice parents then same-slice parents, the last varying fastest.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .layout import (
    Row,
    d_parents,
    duration_cards,
    duration_states,
    f_layout,
    f_parents,
    q_layout,
    q_parents,
)
from .spec import FLAG_STATES, HHMMStructure, duration_node, finish_node

__all__ = ["compile_dbn", "q_parents", "f_parents", "read_parameters"]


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
    rows = _Rows(lv.card)
    zt = lv.zero_trans if lv.fixed_zeros else np.zeros_like(lv.zero_trans)
    zr = lv.zero_restart if lv.fixed_zeros else np.zeros_like(lv.zero_restart)
    eye = np.eye(lv.card)
    for r, (kind, k, i) in enumerate(q_layout(s, l).rows()):
        if kind is Row.COPY:
            rows.add(eye[i], True, (kind, r))
        elif kind is Row.RESTART:
            rows.add(lv.restart[k], zr[k], (kind, k))
        elif kind is Row.UNREACHABLE:
            rows.add(lv.trans[k, i], True, (kind, r))
        else:
            rows.add(lv.trans[k, i], zt[k, i], (kind, k, i))
    return rows.cpd(lv.prior)


def _q_initial(s: HHMMStructure, l: int) -> dict[str, Any]:
    lv = s.levels[l]
    rows = _Rows(lv.card)
    zi = lv.zero_initial if lv.fixed_zeros else np.zeros_like(lv.zero_initial)
    for kind, k in q_layout(s, l).initial_rows():
        rows.add(lv.initial[k], zi[k], (kind, k))
    return rows.cpd(lv.prior)


def _f_cpd(s: HHMMStructure, l: int) -> dict[str, Any]:
    lv = s.levels[l]
    rows = _Rows(2)
    ze = lv.zero_end if lv.fixed_zeros else np.zeros_like(lv.zero_end)
    for r, (kind, k, i) in enumerate(f_layout(s, l).rows()):
        if kind is Row.END:
            e = lv.end[k, i]
            rows.add([1.0 - e, e], [False, ze[k, i]], (kind, k, i))
        else:  # running (the level below has not finished) or unreachable: no end
            rows.add([1.0, 0.0], True, (kind, r))
    return rows.cpd(lv.prior)


def _d_cpds(s: HHMMStructure, l: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The duration counter's (t >= 1, slice-0) cpd mappings: fixed one-hot rows over
    ``[D(t-1), F(t-1), Q(t-1), Q(t)]`` (row-major, Q(t) fastest) and ``[Q(0)]``."""
    n = np.asarray(s.levels[l].min_frames)
    card, N = duration_cards(s, l), s.levels[l].card
    d, f, prev, now = np.indices((card, 2, N, N)).reshape(4, -1)
    value = np.where((f == 1) | (prev != now), 0, np.minimum(d + 1, n[now] - 1))
    table = np.eye(card)[value]
    return (
        {"table": table.tolist(), "fixed": [True] * len(table)},
        {"table": np.eye(card)[np.zeros(N, dtype=np.int64)].tolist(), "fixed": [True] * N},
    )


def compile_dbn(s: HHMMStructure) -> dict[str, Any]:
    """The ``kind: dbn`` spec of the HHMM (DESIGN.md's minimum spec format).

    Returns
    -------
    dict
        ``{"kind": "dbn", "nodes": {...}}`` with nodes, in topological order, the Q
        nodes (named by their levels), the duration counters ``D_<level>`` of levels
        with minimum durations, the finish flags ``F_<level>`` (states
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
    for l, lv in enumerate(s.levels):
        if lv.counts_duration:
            prev, same = d_parents(s, l)
            table, initial = _d_cpds(s, l)
            nodes[duration_node(lv.name)] = {
                "type": "discrete",
                "states": list(duration_states(s, l)),
                "parents": same,
                "previous": prev,
                "initial": initial,
                "cpd": table,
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
        qa = q_layout(s, l)
        q, q0 = np.asarray(tables[lv.name]), np.asarray(initial[lv.name])
        fa = f_layout(s, l) if lv.end is not None else None
        f = np.asarray(tables[fa.node]) if fa is not None else None
        for k in range(lv.n_parents):
            for i in lv.children[k]:
                lv.trans[k, i] = q[qa.transition_row(k, int(i))]
            r = qa.restart_row(k)
            if r is not None:
                lv.restart[k] = q[r]
            lv.initial[k] = q0[qa.initial_row(k)]
            if fa is not None:
                for i in lv.children[k]:
                    lv.end[k, i] = f[fa.end_row(k, int(i)), 1]

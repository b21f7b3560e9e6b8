"""Tabular CPD: one categorical distribution per parent configuration.

Fixed entries and tied rows make deterministic rows, structural zeros and shared rows
expressible without new classes (the HHMM's copy rows, its restart rows shared over the
previous state), as BNT's ``tabular_CPD`` with ``clamped`` and parameter tying.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..validate import boolean, boolean_array
from .base import CPD, register_cpd

__all__ = ["TabularCPD"]

_ROW_TOL = 1e-6


def _as_table(table, parent_cards: tuple[int, ...], child: str) -> np.ndarray:
    try:
        table = np.array(table, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ParameterError(f"table of '{child}' is not numeric: {exc}") from None
    n_configs = int(np.prod(parent_cards, dtype=np.int64)) if parent_cards else 1
    if table.ndim == 1 and n_configs == 1:
        table = table[None, :]
    elif table.ndim == len(parent_cards) + 1 and table.ndim > 2:
        table = table.reshape(n_configs, table.shape[-1])
    if table.ndim != 2 or table.shape[0] != n_configs:
        raise ParameterError(
            f"table of '{child}' has shape {table.shape}, expected ({n_configs}, card): one row per "
            f"configuration of its parents (cardinalities {list(parent_cards)})"
        )
    return table


@register_cpd
class TabularCPD(CPD):
    """P(child = j | parents = p) = ``table[p, j]``.

    Parameters
    ----------
    child : str
    table : array_like, shape (P, card)
        One row per parent configuration (row-major over ``parents``, last fastest).  A
        flat list is accepted when P = 1, and a (*parent_cards, card) array too.
    parents, parent_cards : sequences
        Discrete parents and their cardinalities.
    fixed : array_like of bool, shape (P,) or (P, card), optional
        Rows (or single entries) that EM must not change.  Fixed entries keep their
        value; the free entries of a row share the remaining mass in proportion to their
        expected counts.
    tie : array_like of int, shape (P,), optional
        Parameter group of each row: rows with the same group share one distribution
        (their expected counts are pooled in the M-step).  Tied rows must be equal.
    prior : float or array_like (P, card), optional
        Dirichlet pseudo-counts added to the expected counts in the M-step.
    frozen : bool
        Not trained by EM.
    """

    type_name = "tabular"
    discrete = True

    def __init__(
        self,
        child: str,
        table,
        parents: Sequence[str] = (),
        parent_cards: Sequence[int] = (),
        fixed=None,
        tie=None,
        prior=None,
        frozen: bool = False,
    ):
        super().__init__(child, parents, parent_cards, frozen)
        table = _as_table(table, self.parent_cards, self.child)
        self.card = table.shape[1]
        if self.card < 1:
            raise ParameterError(f"table of '{child}' has no columns (states)")
        if not np.all(np.isfinite(table)) or np.any(table < 0):
            bad = np.argwhere(~np.isfinite(table) | (table < 0))[0]
            raise ParameterError(
                f"table of '{child}': entry [{bad[0]}, {bad[1]}] = {table[tuple(bad)]} "
                "is not a probability"
            )
        sums = table.sum(axis=1)
        bad_rows = np.flatnonzero(np.abs(sums - 1.0) > _ROW_TOL)
        if bad_rows.size:
            raise ParameterError(
                f"table of '{child}': rows must sum to 1 (row {int(bad_rows[0])} sums to "
                f"{sums[bad_rows[0]]:.6g}; {bad_rows.size} bad rows)"
            )
        # rows normalised to round-off are kept bit for bit, so that a table read back
        # from to_dict() is the same table (dividing again would move it by an ulp)
        off = np.abs(sums - 1.0) > 1e-12
        self.table = np.where(off[:, None], table / sums[:, None], table)
        self.table.flags.writeable = False
        self.fixed = self._parse_fixed(fixed)
        self.tie = self._parse_tie(tie)
        self.prior = self._parse_prior(prior)

    # ------------------------------------------------------------------ validation
    def _parse_fixed(self, fixed) -> np.ndarray | None:
        if fixed is None:
            return None
        fixed = boolean_array(fixed, "fixed")
        P = self.n_parent_configs
        if fixed.shape == (P,):
            fixed = np.repeat(fixed[:, None], self.card, axis=1)
        if fixed.shape != (P, self.card):
            raise ParameterError(
                f"fixed of '{self.child}' has shape {fixed.shape}, expected ({P},) rows or "
                f"({P}, {self.card}) entries"
            )
        return fixed if fixed.any() else None

    def _parse_tie(self, tie) -> np.ndarray | None:
        if tie is None:
            return None
        tie = np.asarray(tie)
        P = self.n_parent_configs
        if tie.shape != (P,) or tie.dtype.kind not in "iu":
            raise ParameterError(
                f"tie of '{self.child}' must be {P} integer group labels, one per row "
                f"(got shape {tie.shape})"
            )
        _, tie = np.unique(tie, return_inverse=True)
        first = np.unique(tie, return_index=True)[1]
        if not np.allclose(self.table, self.table[first[tie]], atol=1e-9):
            row = int(np.flatnonzero(~np.isclose(self.table, self.table[first[tie]]).all(1))[0])
            raise ParameterError(
                f"tie of '{self.child}': row {row} is tied to row {int(first[tie[row]])} "
                "but their probabilities differ"
            )
        return tie

    def _parse_prior(self, prior) -> np.ndarray | None:
        if prior is None:
            return None
        if isinstance(prior, Mapping):
            prior = prior.get("dirichlet", prior.get("pseudo_count", 0.0))
        try:
            prior = np.broadcast_to(np.asarray(prior, dtype=float), self.table.shape)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(
                f"prior of '{self.child}': expected a pseudo-count or a {self.table.shape} "
                f"array of them, got {prior!r}"[:300]
            ) from None
        if np.any(prior < 0) or not np.all(np.isfinite(prior)):
            raise ParameterError(f"prior of '{self.child}': pseudo-counts must be >= 0")
        return prior.copy()

    # ------------------------------------------------------------------ inference
    def log_likelihood(self, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values).reshape(-1)
        if values.dtype.kind not in "iu":
            raise ParameterError(f"values of '{self.child}' must be integer state indices")
        observed = values >= 0
        if np.any(values >= self.card):
            bad = int(values[values >= self.card][0])
            raise ParameterError(f"'{self.child}' has {self.card} states; got index {bad}")
        with np.errstate(divide="ignore"):
            log_table = np.log(self.table)
        out = log_table[:, np.where(observed, values, 0)].T
        out[~observed] = 0.0
        return out

    def sample(self, parent_config: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        parent_config = np.asarray(parent_config, dtype=np.int64).reshape(-1)
        cum = np.cumsum(self.table, axis=1)[parent_config]
        u = rng.random(len(parent_config)) * cum[:, -1]
        return np.minimum((cum <= u[:, None]).sum(axis=1), self.card - 1)

    # ------------------------------------------------------------------ learning
    def init_stats(self) -> dict[str, np.ndarray]:
        return {"counts": np.zeros(self.table.shape)}

    def accumulate(self, stats, family_marginal, values=None, weight=None):
        P, card = self.table.shape
        marginal = np.asarray(family_marginal, dtype=float)
        if values is None:
            marginal = marginal.reshape(-1, P, card)
            if weight is not None:
                marginal = marginal * np.asarray(weight, dtype=float).reshape(-1, 1, 1)
            counts = marginal.sum(axis=0)
        else:
            values = np.asarray(values).reshape(-1)
            marginal = marginal.reshape(len(values), P)
            if weight is not None:
                marginal = marginal * np.asarray(weight, dtype=float).reshape(-1, 1)
            observed = values >= 0
            # observed child: counts[p, v] += w_n q_n(p); missing child: its posterior
            # given p is the table row, so counts[p, :] += w_n q_n(p) table[p, :].
            onehot = np.zeros((len(values), card))
            onehot[np.flatnonzero(observed), values[observed]] = 1.0
            counts = marginal[observed].T @ onehot[observed]
            counts = counts + marginal[~observed].sum(axis=0)[:, None] * self.table
        return {"counts": stats["counts"] + counts}

    def maximize(self, stats, prior=None) -> TabularCPD:
        if self.frozen:
            return self
        counts = np.asarray(stats["counts"], dtype=float)
        pseudo = self._parse_prior(prior) if prior is not None else self.prior
        if pseudo is not None:
            counts = counts + pseudo
        if self.tie is not None:
            pooled = np.zeros((self.tie.max() + 1, counts.shape[1]))
            np.add.at(pooled, self.tie, counts)
            counts = pooled[self.tie]
        table = self.table.copy()
        free = ~self.fixed if self.fixed is not None else np.ones_like(table, dtype=bool)
        free_counts = np.where(free, counts, 0.0)
        row_total = free_counts.sum(axis=1)
        free_mass = 1.0 - np.where(free, 0.0, table).sum(axis=1)
        learn = (row_total > 0) & free.any(axis=1)
        # rows without expected counts keep their previous distribution
        table[learn] = np.where(
            free[learn],
            free_counts[learn] / row_total[learn, None] * free_mass[learn, None],
            table[learn],
        )
        return self._replace(table)

    def _replace(self, table: np.ndarray) -> TabularCPD:
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        table = table / table.sum(axis=1, keepdims=True)
        table.flags.writeable = False
        new.table = table
        return new

    # ------------------------------------------------------------------ data
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "table": (self.table[0] if self.n_parent_configs == 1 else self.table).tolist()
        }
        if self.fixed is not None:
            rows = self.fixed.all(axis=1) | ~self.fixed.any(axis=1)
            out["fixed"] = (self.fixed[:, 0] if rows.all() else self.fixed).tolist()
        if self.tie is not None:
            out["tie"] = self.tie.tolist()
        if self.prior is not None:
            out["prior"] = (
                float(self.prior.flat[0])
                if np.all(self.prior == self.prior.flat[0])
                else self.prior.tolist()
            )
        if self.frozen:
            out["frozen"] = True
        return out

    @classmethod
    def from_dict(cls, data, child, parents=(), parent_cards=(), **node) -> TabularCPD:
        if "table" not in data:
            raise ParameterError(f"cpd of '{child}' needs 'table'")
        cpd = cls(
            child,
            data["table"],
            parents,
            parent_cards,
            fixed=data.get("fixed"),
            tie=data.get("tie"),
            prior=data.get("prior"),
            frozen=boolean(data.get("frozen", False), "frozen"),
        )
        _check_card(cpd, node)
        return cpd

    @classmethod
    def initialize(cls, child, parents, parent_cards, rng, values=None, **node) -> TabularCPD:
        card = _node_card(child, node)
        n_configs = int(np.prod(parent_cards, dtype=np.int64)) if parent_cards else 1
        table = rng.dirichlet(np.full(card, 5.0), size=n_configs)
        return cls(child, table, parents, parent_cards, prior=node.get("prior"))


def _node_card(child: str, node: Mapping[str, Any]) -> int:
    if node.get("states") is not None:
        return len(node["states"])
    if node.get("card") is not None:
        return int(node["card"])
    raise ParameterError(f"node '{child}' needs 'states' (or 'card')")


def _check_card(cpd: TabularCPD, node: Mapping[str, Any]) -> None:
    if node.get("states") is None and node.get("card") is None:
        return
    card = _node_card(cpd.child, node)
    if card != cpd.card:
        raise ParameterError(
            f"table of '{cpd.child}' has {cpd.card} columns but the node has {card} states"
        )

"""Deterministic CPD: the child is a function of its parents (a function table)."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .base import register_cpd
from .tabular import TabularCPD, _node_card

__all__ = ["DeterministicCPD"]


@register_cpd
class DeterministicCPD(TabularCPD):
    """child = ``function[p]`` for parent configuration p; never trained.

    Parameters
    ----------
    child : str
    function : array_like of int, shape (P,)
        The child's state index for each parent configuration (row-major order).
    card : int
        Number of child states.
    """

    type_name = "deterministic"

    def __init__(self, child, function, card, parents=(), parent_cards=()):
        function = np.asarray(function)
        n_configs = int(np.prod(parent_cards, dtype=np.int64)) if parent_cards else 1
        if function.dtype.kind not in "iu" or function.shape != (n_configs,):
            raise ParameterError(
                f"function of '{child}' must list {n_configs} integer states, one per parent "
                f"configuration (got shape {function.shape})"
            )
        if np.any(function < 0) or np.any(function >= card):
            raise ParameterError(f"function of '{child}' names a state outside 0..{card - 1}")
        table = np.zeros((n_configs, card))
        table[np.arange(n_configs), function] = 1.0
        super().__init__(child, table, parents, parent_cards, frozen=True)
        self.function = function.copy()

    def to_dict(self):
        return {"function": self.function.tolist()}

    @classmethod
    def initialize(cls, child, parents, parent_cards, rng, values=None, **node):
        # a function table has nothing to learn, so nothing to start from: the spec
        # must give it (the inherited tabular initialiser would build a random table)
        raise ParameterError(f"deterministic CPD of '{child}' needs its 'function' in the spec")

    @classmethod
    def from_dict(cls, data, child, parents=(), parent_cards=(), **node):
        if "function" not in data:
            raise ParameterError(f"cpd of '{child}' needs 'function'")
        return cls(child, data["function"], _node_card(child, node), parents, parent_cards)

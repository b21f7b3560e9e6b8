"""Where each node's factors sit in a junction tree's factor list, and the evidence
factors that fill it: shared by the static network (:mod:`dbn.network`) and the
interface algorithm's slices (:mod:`dbn.interface`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .cpds import CPD

__all__ = ["FamilyLayout", "indicator", "layout_families", "scaled_likelihood"]


def scaled_likelihood(cpd: CPD, values: np.ndarray, parent_cards) -> tuple[np.ndarray, np.ndarray]:
    """A continuous child's evidence as a scaled factor over its parents.

    Returns (values (N, *parent_cards) with row maximum 1, log scale (N,)).
    """
    ll = cpd.log_likelihood(values)
    peak = ll.max(axis=1)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    lik = np.exp(ll - peak[:, None])
    return lik.reshape((len(ll), *parent_cards)), peak


@dataclass(frozen=True)
class FamilyLayout:
    """Where each node's factors sit in a junction tree's factor list.

    ``table_of[node]`` indexes the CPD table factor of a discrete node,
    ``evidence_of[node]`` its evidence factor, ``likelihood_of[node]`` the likelihood
    factor of a continuous node; ``family[node]`` the variable names of the family
    (parents first, child last; for continuous nodes, the parents only).
    """

    scopes: tuple
    batched: tuple
    table_of: dict
    evidence_of: dict
    likelihood_of: dict
    family: dict


def layout_families(nodes: Sequence[tuple[str, tuple[str, ...], bool]], extra=()) -> FamilyLayout:
    """Factor scopes for nodes given as (name, parent variable names, discrete)."""
    scopes: list[tuple] = []
    batched: list[bool] = []
    table_of: dict = {}
    evidence_of: dict = {}
    likelihood_of: dict = {}
    family: dict = {}
    for name, pa, discrete in nodes:
        if discrete:
            table_of[name] = len(scopes)
            scopes.append((*pa, name))
            batched.append(False)
            family[name] = (*pa, name)
    for name, pa, discrete in nodes:
        if discrete:
            evidence_of[name] = len(scopes)
            scopes.append((name,))
            batched.append(True)
        else:
            likelihood_of[name] = len(scopes)
            scopes.append(tuple(pa))
            batched.append(True)
            family[name] = tuple(pa)
    for scope in extra:
        scopes.append(tuple(scope))
        batched.append(True)
    return FamilyLayout(tuple(scopes), tuple(batched), table_of, evidence_of, likelihood_of, family)


def indicator(codes: np.ndarray, card: int, soft: np.ndarray | None = None) -> np.ndarray | None:
    """Evidence factor (N, card): one-hot where observed, ones where not, times the soft
    likelihoods if given; None when nothing is observed (the factor would be all ones)."""
    observed = np.flatnonzero(codes >= 0)
    if soft is None and not observed.size:
        return None
    out = np.ones((len(codes), card)) if soft is None else np.array(soft, dtype=float)
    onehot = np.zeros((observed.size, card))
    onehot[np.arange(observed.size), codes[observed]] = 1.0
    out[observed] *= onehot
    return out

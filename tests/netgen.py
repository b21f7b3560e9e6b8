"""Random discrete Bayesian networks for property tests (oracle vs engine).

``random_network`` draws a DAG in topological order and Dirichlet tables;
``network_spec`` turns the CPDs into a spec dict for ``dbn.load``, so a test can run
the same network through the enumeration oracle and the junction tree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dbn.cpds import TabularCPD

__all__ = ["random_network", "network_spec", "random_evidence"]


def random_network(
    rng: np.random.Generator,
    n_nodes: int,
    max_parents: int = 3,
    max_card: int = 4,
    *,
    alpha: float = 1.0,
    zero_fraction: float = 0.0,
    prefix: str = "X",
) -> list[TabularCPD]:
    """A random discrete network, nodes ``X0, X1, ...`` in topological order.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_nodes : int
    max_parents : int
        Each node draws between 0 and ``min(i, max_parents)`` parents uniformly from
        the nodes before it.
    max_card : int
        Cardinalities are uniform in ``2 .. max_card``.
    alpha : float
        Dirichlet concentration of every table row (small values give peaked rows).
    zero_fraction : float
        Probability that an entry is set to an exact zero (structural zeros, to
        exercise deterministic rows); every row keeps at least one non-zero entry.
    prefix : str
        Node names are ``f"{prefix}{i}"``.

    Returns
    -------
    list of TabularCPD
        One CPD per node, parents listed in increasing index order.
    """
    cards = rng.integers(2, max_card + 1, size=n_nodes)
    cpds = []
    for i in range(n_nodes):
        k = int(rng.integers(0, min(i, max_parents) + 1))
        parents = sorted(rng.choice(i, size=k, replace=False).tolist()) if k else []
        pcards = [int(cards[p]) for p in parents]
        n_configs = int(np.prod(pcards)) if pcards else 1
        table = rng.dirichlet(np.full(int(cards[i]), alpha), size=n_configs)
        if zero_fraction > 0:
            zero = rng.random(table.shape) < zero_fraction
            keep = rng.integers(0, table.shape[1], size=n_configs)
            zero[np.arange(n_configs), keep] = False
            table = np.where(zero, 0.0, table)
            table /= table.sum(axis=1, keepdims=True)
        cpds.append(TabularCPD(f"{prefix}{i}", table, [f"{prefix}{p}" for p in parents], pcards))
    return cpds


def network_spec(cpds: Sequence[TabularCPD], name: str = "random") -> dict[str, Any]:
    """A ``bayesian_network`` spec dict of discrete CPDs (states ``s0, s1, ...``)."""
    nodes = {}
    for cpd in cpds:
        table = cpd.table[0] if not cpd.parents else cpd.table
        nodes[cpd.child] = {
            "type": "discrete",
            "states": [f"s{j}" for j in range(cpd.card)],
            "parents": list(cpd.parents),
            "cpd": {"table": np.asarray(table).tolist()},
        }
    return {"kind": "bayesian_network", "name": name, "nodes": nodes}


def random_evidence(
    rng: np.random.Generator, cpds: Sequence[TabularCPD], n_observed: int
) -> dict[str, int]:
    """Observe ``n_observed`` distinct random nodes at random states (may be impossible
    when the tables have zeros; the caller decides what to do then)."""
    chosen = rng.choice(len(cpds), size=min(n_observed, len(cpds)), replace=False)
    return {cpds[i].child: int(rng.integers(0, cpds[i].card)) for i in sorted(chosen)}

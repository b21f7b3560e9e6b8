"""Random 2TBNs and their unrolled static networks: the oracle of the interface algorithm."""

from __future__ import annotations

import numpy as np

from dbn.cpds import TabularCPD
from dbn.dynamic import DynamicBayesianNetwork
from dbn.network import BayesianNetwork
from dbn.variables import Variable

#: AIMA's umbrella world (Russell & Norvig, sec. 15.1), as a spec mapping
UMBRELLA = {
    "kind": "dbn",
    "nodes": {
        "Rain": {
            "type": "discrete",
            "states": ["no", "yes"],
            "parents": [],
            "previous": ["Rain"],
            "initial": {"table": [0.5, 0.5]},
            "cpd": {"table": [[0.7, 0.3], [0.3, 0.7]]},
        },
        "Umbrella": {
            "type": "discrete",
            "states": ["no", "yes"],
            "parents": ["Rain"],
            "cpd": {"table": [[0.8, 0.2], [0.1, 0.9]]},
        },
    },
}


def random_dbn(rng, n_hidden=3, max_card=3, gaussian=True, p_prev=0.6):
    """A random 2TBN: discrete hidden nodes H0..Hk (random intra/inter-slice arcs), a
    discrete observation and optionally a 2-D Gaussian observation."""
    from dbn.cpds import cpd_class

    variables, parents, previous, cpds, initial = [], {}, {}, {}, {}
    cards = {}
    names = [f"H{i}" for i in range(n_hidden)]
    for i, n in enumerate(names):
        cards[n] = int(rng.integers(2, max_card + 1))
        variables.append(Variable(n, states=tuple(f"s{j}" for j in range(cards[n]))))
        pa = [m for m in names[:i] if rng.random() < 0.5]
        pr = [m for m in names if rng.random() < p_prev]
        if i == 0 and names[0] not in pr:
            pr = [names[0]]
        parents[n], previous[n] = pa, pr
    obs = "Y"
    cards[obs] = int(rng.integers(2, 4))
    variables.append(Variable(obs, states=tuple(f"o{j}" for j in range(cards[obs]))))
    parents[obs] = [names[-1]] + ([names[0]] if n_hidden > 1 and rng.random() < 0.5 else [])
    previous[obs] = []
    if gaussian:
        variables.append(Variable("G", dim=2, type="gaussian"))
        parents["G"] = [names[0]]
        previous["G"] = []
    for n in [*names, obs]:
        pa = previous[n] + parents[n]
        P = int(np.prod([cards[p] for p in pa])) if pa else 1
        cpds[n] = TabularCPD(
            n, rng.dirichlet(np.ones(cards[n]), size=P), pa, [cards[p] for p in pa]
        )
        if previous[n]:
            P0 = int(np.prod([cards[p] for p in parents[n]])) if parents[n] else 1
            initial[n] = TabularCPD(
                n,
                rng.dirichlet(np.ones(cards[n]), size=P0),
                parents[n],
                [cards[p] for p in parents[n]],
            )
    if gaussian:
        G = cpd_class("gaussian")
        k = cards[names[0]]
        cov = np.stack([np.eye(2) * (0.5 + rng.random()) for _ in range(k)])
        cpds["G"] = G("G", rng.normal(size=(k, 2)) * 2, cov, [names[0]], [k])
    return DynamicBayesianNetwork(variables, parents, previous, cpds, initial)


def unroll(dbn: DynamicBayesianNetwork, T: int) -> BayesianNetwork:
    """The static network of T slices: node X in slice t is named 'X@t'."""
    variables, parents, cpds = [], {}, {}
    for t in range(T):
        for n in dbn.order:
            v = dbn.variables[n]
            name = f"{n}@{t}"
            variables.append(Variable(name, states=v.states, dim=v.dim, type=v.type))
            part = 0 if t == 0 else 1
            pa = dbn.family_parents(n, part)
            n_prev = len(dbn.previous[n]) if part == 1 else 0
            parents[name] = [f"{p}@{t - 1}" if i < n_prev else f"{p}@{t}" for i, p in enumerate(pa)]
            cpd = dbn.cpd_at(n, part)
            clone = _rename(cpd, name, parents[name])
            cpds[name] = clone
    return BayesianNetwork(variables, parents, cpds)


def _rename(cpd, child, parents):
    import copy

    new = copy.copy(cpd)
    new.child = child
    new.parents = tuple(parents)
    return new


def unrolled_evidence(seq: dict, T: int) -> dict:
    ev = {}
    for n, vals in seq.items():
        for t in range(T):
            v = vals[t]
            if isinstance(v, (int, np.integer)):
                if v >= 0:
                    ev[f"{n}@{t}"] = int(v)
            elif not np.all(np.isnan(v)):
                ev[f"{n}@{t}"] = np.asarray(v, float)
    return ev

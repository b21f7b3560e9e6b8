"""A paper-scale two-level HHMM written directly as a generic ``kind: dbn`` spec (as in
tests/test_bnt_reference.py), so the engine benchmarks need nothing from models/."""

from __future__ import annotations

import numpy as np


def hhmm_dbn_spec(K=10, J=19, dim=26, components=2, seed=0, covariance="diag"):
    """Q1 (K tasks), Q2 (J primitives), F2 (bottom finished), O (GMM on Q2)."""
    rng = np.random.default_rng(seed)
    pi1 = rng.dirichlet(np.ones(K))
    A1 = rng.dirichlet(np.ones(K), size=K)
    pi2 = rng.dirichlet(np.ones(J) * 0.5, size=K)
    A2 = rng.dirichlet(np.ones(J) * 0.3, size=(K, J)) * 0.4 + np.eye(J)[None] * 0.6
    term2 = rng.uniform(0.05, 0.3, size=(K, J))
    q1_rows, q1_fixed = [], []
    for i in range(K):
        for f in (0, 1):
            q1_rows.append(np.eye(K)[i] if f == 0 else A1[i])
            q1_fixed.append(f == 0)
    q2_rows, q2_tie = [], []
    for i in range(J):
        for f in (0, 1):
            for k in range(K):
                q2_rows.append(A2[k, i] if f == 0 else pi2[k])
                q2_tie.append(10**6 + k if f == 1 else i * K + k)
    means = rng.normal(size=(J, components, dim)) * 1.5
    var = 0.5 + rng.random((J, components, dim))
    weights = rng.dirichlet(np.ones(components), size=J)
    return {
        "kind": "dbn",
        "nodes": {
            "Q1": {
                "type": "discrete",
                "states": [f"t{k}" for k in range(K)],
                "previous": ["Q1", "F2"],
                "initial": {"table": pi1.tolist()},
                "cpd": {"table": np.array(q1_rows).tolist(), "fixed": q1_fixed},
            },
            "Q2": {
                "type": "discrete",
                "states": [f"p{j}" for j in range(J)],
                "parents": ["Q1"],
                "previous": ["Q2", "F2"],
                "initial": {"table": pi2.tolist()},
                "cpd": {"table": np.array(q2_rows).tolist(), "tie": q2_tie},
            },
            "F2": {
                "type": "discrete",
                "states": ["false", "true"],
                "parents": ["Q1", "Q2"],
                "cpd": {"table": np.stack([1 - term2, term2], -1).reshape(K * J, 2).tolist()},
            },
            "O": {
                "type": "gmm",
                "dim": dim,
                "components": components,
                "covariance": covariance,
                "parents": ["Q2"],
                "cpd": {"weights": weights.tolist(), "mean": means.tolist(), "cov": var.tolist()},
            },
        },
    }

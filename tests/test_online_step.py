"""The engine's online step (``InterfaceEngine.stepper``): the batched likelihood of
diagonal Gaussian-family nodes against scipy, and one clear error per bad frame on
both the chain's and the junction trees' steppers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm

import dbn
from dbn.cpds import cpd_class
from dbn.cpds.gmm import StackedDiagonal


def _reference(cpd, code, x, weight):
    """weight * log sum_m w N(x_o) per state, from scipy's univariate densities."""
    P = cpd.n_parent_configs
    M = getattr(cpd, "n_components", 1)
    mean = cpd._g.means.reshape(P, M, cpd.dim)
    var = cpd._g.variances().reshape(P, M, cpd.dim)
    w = cpd.weights if M > 1 or hasattr(cpd, "weights") else np.ones((P, 1))
    o = ~np.isnan(x)
    if not o.any():
        return np.zeros(len(code))
    out = []
    for c in code:
        comp = norm.logpdf(x[o], mean[c][:, o], np.sqrt(var[c][:, o])).sum(axis=1)
        out.append(logsumexp(comp, b=w[c]))
    return weight * np.asarray(out)


def test_stacked_diagonal_equals_scipy_with_missing_values():
    rng = np.random.default_rng(3)
    gmm, gauss = cpd_class("gmm"), cpd_class("gaussian")
    cpds = [
        gmm(
            "A",
            rng.dirichlet(np.ones(2), size=4),
            rng.normal(0, 2, (4, 2, 3)),
            rng.uniform(0.2, 2, (4, 2, 3)),
            ["Q"],
            [4],
            covariance="diag",
        ),
        gmm(
            "B",
            rng.dirichlet(np.ones(3), size=2),
            rng.normal(0, 2, (2, 3, 2)),
            rng.uniform(0.2, 2, (2, 3)),
            ["R"],
            [2],
            covariance="spherical",
        ),
        gauss(
            "C",
            rng.normal(0, 1, (4, 1)),
            rng.uniform(0.5, 1, (4, 1)),
            ["Q"],
            [4],
            covariance="diag",
        ),
    ]
    assert all(StackedDiagonal.accepts(c) for c in cpds)
    S = 7  # joint states, each with its own parent configuration of every node
    codes = [rng.integers(0, c.n_parent_configs, S) for c in cpds]
    weights = [0.5, 1.0, 0.2]
    stacked = StackedDiagonal(cpds, weights, codes)
    for missing in ([], [1], [3, 4], [0, 1, 2, 5]):
        x = rng.normal(0, 2, 6)
        x[missing] = np.nan
        parts = np.split(x, [3, 5])
        want = sum(
            _reference(c, k, p, a) for c, k, p, a in zip(cpds, codes, parts, weights, strict=True)
        )
        np.testing.assert_allclose(stacked.log_likelihood(x), want, rtol=1e-12, atol=1e-10)


def test_stacked_diagonal_with_student_t_nodes_equals_scipy():
    """Student t nodes (``dof``) beside Gaussian ones: each t component's density is the
    multivariate t over the observed dimensions (scipy), missing values marginalised."""
    from scipy.stats import multivariate_t

    rng = np.random.default_rng(4)
    gmm, gauss = cpd_class("gmm"), cpd_class("gaussian")
    t_mix = gmm(
        "A",
        rng.dirichlet(np.ones(2), size=3),
        rng.normal(0, 2, (3, 2, 3)),
        rng.uniform(0.2, 2, (3, 2, 3)),
        ["Q"],
        [3],
        covariance="diag",
        dof=4.0,
    )
    plain = gauss("B", rng.normal(0, 1, (3, 1)), rng.uniform(0.5, 1, (3, 1)), ["Q"], [3],
                  covariance="diag")  # fmt: skip
    t_sph = gauss("C", rng.normal(0, 1, (2, 2)), rng.uniform(0.5, 2, 2), ["R"], [2],
                  covariance="spherical", dof=2.5)  # fmt: skip
    cpds = [t_mix, plain, t_sph]
    assert all(StackedDiagonal.accepts(c) for c in cpds)
    S = 6
    codes = [rng.integers(0, c.n_parent_configs, S) for c in cpds]
    weights = [0.3, 1.0, 0.7]
    stacked = StackedDiagonal(cpds, weights, codes)

    def t_reference(cpd, code, x, weight):
        P, M = cpd.n_parent_configs, getattr(cpd, "n_components", 1)
        mean = cpd._g.means.reshape(P, M, cpd.dim)
        var = cpd._g.variances().reshape(P, M, cpd.dim)
        w = cpd.weights if hasattr(cpd, "weights") else np.ones((P, 1))
        o = ~np.isnan(x)
        if not o.any():
            return np.zeros(len(code))
        out = [
            logsumexp(
                [multivariate_t(mean[c, m][o], np.diag(var[c, m][o]), df=cpd.dof).logpdf(x[o])
                 for m in range(M)],
                b=w[c],
            )
            for c in code
        ]  # fmt: skip
        return weight * np.asarray(out)

    for missing in ([], [1], [0, 1, 2], [3, 5], [0, 1, 2, 3, 4, 5]):
        x = rng.normal(0, 3, 6)
        x[missing] = np.nan
        parts = np.split(x, [3, 4])
        want = sum(
            (t_reference if c.dof else _reference)(c, k, p, a)
            for c, k, p, a in zip(cpds, codes, parts, weights, strict=True)
        )
        np.testing.assert_allclose(stacked.log_likelihood(x), want, rtol=1e-12, atol=1e-10)


def _model():
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": ["a", "b"],
                "previous": ["Q"],
                "initial": {"table": [0.5, 0.5]},
                "cpd": {"table": [[0.9, 0.1], [0.0, 1.0]]},
            },
            "Y": {
                "type": "gaussian",
                "dim": 2,
                "parents": ["Q"],
                "covariance": "diag",
                "cpd": {"mean": [[0, 0], [3, 3]], "cov": [[1, 1], [1, 1]], "covariance": "diag"},
            },
        },
    }
    return dbn.load(spec)


@pytest.mark.parametrize("path", ["chain", "tree"])
@pytest.mark.parametrize(
    "frame, match",
    [
        ({"Z": 1}, "frame 0: unknown node 'Z'"),
        ({"Y": [1.0, 2.0, 3.0]}, "frame 0: 'Y' must"),
        ({"Y": [1.0, np.inf]}, "frame 0: 'Y' contains infinite values"),
        ({"Q": "c"}, "frame 0: 'Q' has no state 'c'"),
    ],
)
def test_a_bad_frame_is_one_clear_error(path, frame, match):
    model = _model()
    model.inference_path = path
    with pytest.raises(dbn.errors.EvidenceError, match=match):
        model.online().step(frame)


@pytest.mark.parametrize("path", ["chain", "tree"])
def test_impossible_evidence_names_the_frame(path):
    model = _model()
    model.inference_path = path
    stream = model.online()
    stream.step({"Q": "b"})
    with pytest.raises(dbn.errors.ZeroProbabilityError, match="frame 1:") as info:
        stream.step({"Q": "a"})  # b never goes back to a
    assert info.value.frame == 1

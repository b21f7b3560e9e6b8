"""EM and maximum likelihood: monotone, recovers parameters, handles missing data."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from netgen import network_spec, random_network
from scipy.optimize import minimize
from scipy.special import log_softmax

import dbn
from dbn.em import EMDecreaseWarning
from dbn.enumeration import Enumeration


def _hide(spec, hidden):
    for n in hidden:
        spec["nodes"][n].pop("cpd")
    return spec


@pytest.mark.parametrize("seed", range(8))
def test_em_never_decreases_with_hidden_nodes(seed):
    rng = np.random.default_rng(seed)
    cpds = random_network(rng, 6, max_card=3)
    truth = dbn.load(network_spec(cpds))
    data = truth.sample(400, seed=seed)
    hidden = [cpds[0].child, cpds[2].child]
    for h in hidden:
        data.pop(h)
    # 20% of the remaining values missing at random
    for k in data:
        data[k][rng.random(400) < 0.2] = -1
    model = dbn.load(_hide(network_spec(cpds), hidden))
    with warnings.catch_warnings():
        warnings.simplefilter("error", EMDecreaseWarning)
        model.fit(data, max_iter=40, tol=0, seed=seed)
    h = np.array(model.history_)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:]))
    assert h[-1] > h[0]


def test_complete_data_gives_closed_form_counts():
    rng = np.random.default_rng(3)
    cpds = random_network(rng, 4, max_card=3)
    truth = dbn.load(network_spec(cpds))
    data = truth.sample(2000, seed=1)
    model = dbn.load(_hide(network_spec(cpds), [c.child for c in cpds]))
    model.fit(data, seed=0)
    assert len(model.history_) == 2  # one M-step, then the log-likelihood of the result
    for c in cpds:
        config = c.parent_config(np.stack([data[p] for p in c.parents], 1)) if c.parents else 0
        counts = np.zeros((c.n_parent_configs, c.card))
        np.add.at(counts, (config, data[c.child]), 1.0)
        seen = counts.sum(1) > 0
        expect = counts[seen] / counts[seen].sum(1, keepdims=True)
        np.testing.assert_allclose(model.cpds[c.child].table[seen], expect, atol=1e-12)


def test_em_recovers_a_gaussian_mixture():
    rng = np.random.default_rng(0)
    means = np.array([[-2.0, 0.0], [2.5, 1.0]])
    covs = np.array([[[1.0, 0.3], [0.3, 0.5]], [[0.6, -0.2], [-0.2, 1.2]]])
    weights = np.array([0.35, 0.65])
    n = 6000
    z = rng.choice(2, size=n, p=weights)
    x = np.stack([rng.multivariate_normal(means[k], covs[k]) for k in z])
    spec = {
        "kind": "bayesian_network",
        "nodes": {"X": {"type": "gmm", "dim": 2, "components": 2, "covariance": "full"}},
    }
    model = dbn.load(spec)
    model.fit({"X": x}, max_iter=200, tol=1e-10, seed=1)
    cpd = model.cpds["X"]
    order = np.argsort(cpd.means[0, :, 0]) if hasattr(cpd, "means") else None
    d = cpd.to_dict()
    w, mu, cov = (
        np.array(d["weights"]).reshape(2),
        np.array(d["mean"]).reshape(2, 2),
        np.array(d["cov"]).reshape(2, 2, 2),
    )
    order = np.argsort(mu[:, 0])
    # standard errors at n = 6000 are ~0.02 for means, ~0.02 for (co)variances
    np.testing.assert_allclose(w[order], weights, atol=0.02)
    np.testing.assert_allclose(mu[order], means, atol=0.06)
    np.testing.assert_allclose(cov[order], covs, atol=0.08)


def test_missing_at_random_matches_direct_maximisation():
    """A -> B -> C binary, B missing in 30% of records: EM's answer maximises the
    observed-data likelihood, found independently with scipy on the enumeration oracle."""
    spec = {
        "kind": "bayesian_network",
        "nodes": {
            "A": {"states": ["0", "1"], "cpd": {"table": [0.3, 0.7]}},
            "B": {
                "states": ["0", "1"],
                "parents": ["A"],
                "cpd": {"table": [[0.8, 0.2], [0.25, 0.75]]},
            },
            "C": {
                "states": ["0", "1"],
                "parents": ["B"],
                "cpd": {"table": [[0.9, 0.1], [0.4, 0.6]]},
            },
        },
    }
    truth = dbn.load(spec)
    rng = np.random.default_rng(7)
    data = truth.sample(1500, seed=7)
    data["B"][rng.random(1500) < 0.3] = -1
    model = dbn.load(_hide(dbn.load(spec).to_spec(), ["A", "B", "C"]))
    model.fit(data, max_iter=500, tol=1e-12, seed=0)
    em_ll = model.history_[-1]

    from dbn.cpds import TabularCPD

    records = list(zip(data["A"], data["B"], data["C"], strict=True))
    uniq, counts = np.unique(np.array(records), axis=0, return_counts=True)

    def nll(theta):
        t = theta.reshape(5, 2)
        tabs = [np.exp(log_softmax(t[i])) for i in range(5)]
        cp = [
            TabularCPD("A", tabs[0]),
            TabularCPD("B", np.stack(tabs[1:3]), ["A"], [2]),
            TabularCPD("C", np.stack(tabs[3:5]), ["B"], [2]),
        ]
        oracle = Enumeration(cp)
        total = 0.0
        for (a, b, c), k in zip(uniq, counts, strict=True):
            ev = {"A": int(a), "C": int(c)}
            if b >= 0:
                ev["B"] = int(b)
            total += k * oracle.log_probability(ev)
        return -total

    best = minimize(nll, np.zeros(10), method="BFGS", options={"gtol": 1e-8})
    assert em_ll == pytest.approx(-best.fun, abs=1e-6)
    t = best.x.reshape(5, 2)
    direct = np.exp(log_softmax(t, axis=1))
    np.testing.assert_allclose(model.cpds["A"].table[0], direct[0], atol=1e-4)
    np.testing.assert_allclose(model.cpds["B"].table, direct[1:3], atol=1e-4)
    np.testing.assert_allclose(model.cpds["C"].table, direct[3:5], atol=1e-4)


def test_frozen_cpds_and_dirichlet_prior():
    spec = {
        "kind": "bayesian_network",
        "nodes": {
            "A": {"states": ["0", "1"], "cpd": {"table": [0.5, 0.5], "frozen": True}},
            "B": {"states": ["0", "1"], "parents": ["A"], "prior": 1.0},
        },
    }
    model = dbn.load(spec)
    data = {"A": np.array([0, 0, 0, 1]), "B": np.array([0, 0, 1, 1])}
    model.fit(data, seed=0)
    np.testing.assert_allclose(model.cpds["A"].table[0], [0.5, 0.5])
    # counts A=0: B=(2, 1) + 1 pseudo-count each -> (3/5, 2/5); A=1: (0, 1) + 1 -> (1/3, 2/3)
    np.testing.assert_allclose(model.cpds["B"].table, [[0.6, 0.4], [1 / 3, 2 / 3]], atol=1e-12)


def test_parallel_e_step_equals_serial():
    rng = np.random.default_rng(4)
    cpds = random_network(rng, 5, max_card=3)
    data = dbn.load(network_spec(cpds)).sample(3000, seed=2)
    data.pop(cpds[1].child)
    a = dbn.load(_hide(network_spec(cpds), [cpds[1].child]))
    b = dbn.load(_hide(network_spec(cpds), [cpds[1].child]))
    a.fit(data, max_iter=5, tol=0, seed=3)
    b.fit(data, max_iter=5, tol=0, seed=3, n_jobs=2)
    np.testing.assert_allclose(a.history_, b.history_, rtol=1e-10)
    for n in a.cpds:
        np.testing.assert_allclose(a.cpds[n].table, b.cpds[n].table, atol=1e-10)

"""The GMM's component log-densities are computed once per E-step (the likelihood
factors, then the responsibilities), and never reused across parameter changes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import dbn
from dbn.cpds.gmm import GMMCPD
from dbn.dynamic import StatsKey

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _hhmm_dbn import hhmm_dbn_spec  # noqa: E402


def _model():
    return dbn.load(hhmm_dbn_spec(K=3, J=4, dim=3, components=2, seed=5))


def _count_evaluations(monkeypatch) -> list:
    """The rows of every GMM component evaluation from now on (a list that grows)."""
    calls = []
    real = GMMCPD._compute_log_joint

    def counting(self, rows, configs=None):
        calls.append(len(rows))
        return real(self, rows, configs)

    monkeypatch.setattr(GMMCPD, "_compute_log_joint", counting)
    return calls


def test_e_step_evaluates_the_mixture_once(monkeypatch):
    model = _model()
    seqs = [{"O": s["O"]} for s in model.sample(3, [12, 7, 9], seed=1)]
    real = GMMCPD._compute_log_joint
    calls = _count_evaluations(monkeypatch)
    stats, _ = model._e_step(seqs)
    assert calls == [28]  # all frames once, for inference and for the statistics
    # the statistics equal a fresh CPD's (no memo), computed independently
    monkeypatch.setattr(GMMCPD, "_compute_log_joint", real)
    fresh = _model()
    ref, _ = fresh._e_step(seqs)
    for name in stats[StatsKey(1, "O")]:
        np.testing.assert_allclose(
            stats[StatsKey(1, "O")][name], ref[StatsKey(1, "O")][name], rtol=1e-12, atol=1e-12
        )


def test_memo_is_not_read_after_maximize():
    model = _model()
    cpd = model.cpds["O"]
    x = np.random.default_rng(0).normal(size=(10, 3))
    before = cpd.log_likelihood(x)
    stats = cpd.init_stats()
    stats = cpd.accumulate(stats, np.full((10, cpd.n_parent_configs), 1 / cpd.n_parent_configs), x)
    new = cpd.maximize(stats)
    after = new.log_likelihood(x)
    rebuilt = GMMCPD.from_dict(
        new.to_dict(), "O", new.parents, new.parent_cards, dim=3, components=2
    )
    np.testing.assert_allclose(after, rebuilt.log_likelihood(x), rtol=1e-12)
    assert not np.allclose(after, before)
    after[0, 0] = 1.0  # the caller's own copy
    assert new.log_likelihood(x)[0, 0] != 1.0


def _direct_diag_gmm(x, weights, mean, var):
    """log sum_m w_pm N(x; mu_pm, diag v_pm) by the textbook formula, (N, P)."""
    d = x[:, None, None, :] - mean[None]  # (N, P, M, D)
    log_n = -0.5 * (np.sum(d * d / var + np.log(2 * np.pi * var), axis=-1))
    joint = log_n + np.log(weights)[None]
    peak = joint.max(axis=-1)
    return peak + np.log(np.exp(joint - peak[..., None]).sum(axis=-1))


def test_cached_diagonal_terms_follow_the_parameters():
    # the online step evaluates one row at a time with the density's parameter-only
    # terms and log weights cached: each row, and a CPD with new parameters, must
    # still give the textbook value
    rng = np.random.default_rng(3)
    P, M, D = 2, 3, 4
    w = rng.dirichlet(np.ones(M), size=P)
    mean, var = rng.normal(size=(P, M, D)), rng.uniform(0.2, 2.0, size=(P, M, D))
    cpd = GMMCPD("O", w, mean, var, parents=("Q",), parent_cards=(P,), covariance="diag")
    for row in rng.normal(size=(5, 1, D)):
        ref = _direct_diag_gmm(row, w, mean, var)
        np.testing.assert_allclose(cpd.log_likelihood(row), ref, rtol=1e-12)
    w2, mean2, var2 = rng.dirichlet(np.ones(M), size=P), mean + 1.0, var * 2.0
    new = GMMCPD("O", w2, mean2, var2, parents=("Q",), parent_cards=(P,), covariance="diag")
    x = rng.normal(size=(3, D))
    np.testing.assert_allclose(
        new.log_likelihood(x), _direct_diag_gmm(x, w2, mean2, var2), rtol=1e-12
    )
    np.testing.assert_allclose(cpd.log_likelihood(x), _direct_diag_gmm(x, w, mean, var), rtol=1e-12)
    # a copy with new weights (how maximize builds its CPD) does not reuse the old logs
    copy = cpd._replace(weights=w2)
    np.testing.assert_allclose(
        copy.log_likelihood(x), _direct_diag_gmm(x, w2, mean, var), rtol=1e-12
    )


def test_reachable_configurations_only_give_the_full_statistics():
    """On the chain, the GMM is evaluated (likelihoods and responsibilities) only at
    the parent configurations the reachable states give it; the statistics and the
    log-likelihood equal the junction trees', which evaluate every configuration."""
    rng = np.random.default_rng(4)
    K, M, D = 4, 2, 3
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": ["a", "b", "c", "d"],
                "previous": ["Q"],
                "initial": {"table": [0.5, 0.5, 0.0, 0.0], "frozen": True},
                # c is never entered: its Gaussians can get no data
                "cpd": {
                    "table": [
                        [0.8, 0.1, 0.0, 0.1],
                        [0.2, 0.7, 0.0, 0.1],
                        [0.3, 0.3, 0.4, 0.0],
                        [0.1, 0.1, 0.0, 0.8],
                    ],
                    "frozen": True,
                },
            },
            "O": {
                "type": "gmm",
                "dim": D,
                "components": M,
                "covariance": "diag",
                "parents": ["Q"],
                "cpd": {
                    "weights": rng.dirichlet(np.ones(M), size=K).tolist(),
                    "mean": rng.normal(0, 2, (K, M, D)).tolist(),
                    "cov": rng.uniform(0.5, 1.5, (K, M, D)).tolist(),
                },
            },
        },
    }
    chain, tree = dbn.load(spec), dbn.load(spec)
    chain.inference_path, tree.inference_path = "chain", "tree"
    seqs = [{"O": s["O"]} for s in chain.sample(3, [12, 7, 9], seed=1)]
    seqs[1]["O"] = seqs[1]["O"].copy()
    seqs[1]["O"][2, 1] = np.nan  # a missing component
    calls = []
    real = GMMCPD._compute_log_joint

    def counting(self, x, configs=None):
        calls.append(None if configs is None else len(configs))
        return real(self, x, configs)

    GMMCPD._compute_log_joint = counting
    try:
        stats, ll = chain._e_step(seqs)
    finally:
        GMMCPD._compute_log_joint = real
    P = chain.cpds["O"].n_parent_configs
    assert calls and all(c is not None and c < P for c in calls)  # a subset, once
    ref, ll_ref = tree._e_step(seqs)
    assert ll == pytest.approx(ll_ref, abs=1e-9)
    for name in ref[StatsKey(1, "O")]:
        np.testing.assert_allclose(
            stats[StatsKey(1, "O")][name], ref[StatsKey(1, "O")][name], rtol=1e-9, atol=1e-10
        )


def test_log_likelihood_over_a_subset_is_the_full_one_sliced():
    cpd = _model().cpds["O"]
    x = np.random.default_rng(2).normal(size=(6, 3))
    x[1, 0] = np.nan
    configs = np.array([0, 2, 3])
    np.testing.assert_allclose(
        cpd.log_likelihood(x, configs), cpd.log_likelihood(x)[:, configs], rtol=1e-13
    )


def test_memo_sees_rows_changed_in_place_and_nan_rows_hit(monkeypatch):
    """The memo keeps its own copy of the rows: the caller's array changed in place
    is a miss (the new rows' densities), the same rows with NaN holes a hit."""
    cpd = _model().cpds["O"]
    x = np.random.default_rng(1).normal(size=(8, 3))
    x[2, 1] = np.nan
    first = cpd.log_likelihood(x)
    calls = _count_evaluations(monkeypatch)
    np.testing.assert_array_equal(cpd.log_likelihood(x.copy()), first)  # NaN: still a hit
    assert calls == []
    x[0, 0] += 1.0
    changed = cpd.log_likelihood(x)
    assert calls == [8]
    fresh = _model().cpds["O"]
    np.testing.assert_allclose(changed, fresh.log_likelihood(x), rtol=1e-12)
    assert not np.allclose(changed[0], first[0])

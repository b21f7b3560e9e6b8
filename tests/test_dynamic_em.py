"""EM over sequences: monotone, semi-supervised beats unsupervised, parallel E-steps
agree, and a Gaussian HMM declared as a DBN equals hmmlearn."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import dbn
from dbn.em import EMDecreaseWarning


def gaussian_hmm_spec(startprob, transmat, means, variances, with_params=True):
    K = len(startprob)
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {"type": "discrete", "states": [f"q{k}" for k in range(K)], "previous": ["Q"]},
            "Y": {
                "type": "gaussian",
                "dim": means.shape[1],
                "parents": ["Q"],
                "covariance": "diag",
            },
        },
    }
    if with_params:
        spec["nodes"]["Q"]["initial"] = {"table": np.asarray(startprob).tolist()}
        spec["nodes"]["Q"]["cpd"] = {"table": np.asarray(transmat).tolist()}
        spec["nodes"]["Y"]["cpd"] = {"mean": means.tolist(), "cov": variances.tolist()}
    return spec


def _truth(seed=0, K=3, D=2, sep=1.0):
    rng = np.random.default_rng(seed)
    startprob = rng.dirichlet(np.ones(K) * 2)
    transmat = rng.dirichlet(np.ones(K), size=K) * 0.3 + np.eye(K) * 0.7
    means = rng.normal(size=(K, D)) * sep
    variances = 0.5 + rng.random((K, D))
    return startprob, transmat, means, variances


def test_em_on_many_sequences_never_decreases():
    truth = dbn.load(gaussian_hmm_spec(*_truth(1)))
    seqs = truth.sample(12, [30, 50, 80] * 4, seed=1)
    for s in seqs:
        s.pop("Q")
        s["Y"][np.random.default_rng(0).random(s["Y"].shape) < 0.1] = np.nan
    model = dbn.load(gaussian_hmm_spec(*_truth(1), with_params=False))
    with warnings.catch_warnings():
        warnings.simplefilter("error", EMDecreaseWarning)
        model.fit(seqs, max_iter=30, tol=0, seed=4)
    h = np.array(model.history_)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:])) and h[-1] > h[0] + 1


def test_semi_supervised_beats_unsupervised_on_held_out_data():
    truth_params = _truth(2, K=4, D=2, sep=0.9)
    truth = dbn.load(gaussian_hmm_spec(*truth_params))
    train = truth.sample(6, 60, seed=10)
    test = truth.sample(20, 60, seed=11)
    rng = np.random.default_rng(3)
    unsup = [{"Y": s["Y"]} for s in train]
    semi = []
    for s in train:
        q = s["Q"].copy()
        q[rng.random(len(q)) > 0.15] = -1  # 15% of frames labelled
        semi.append({"Y": s["Y"], "Q": q})
    scores = {}
    for name, data in (("unsupervised", unsup), ("semi", semi)):
        model = dbn.load(gaussian_hmm_spec(*truth_params, with_params=False))
        model.fit(data, max_iter=60, tol=1e-8, seed=5)
        pred = model.predict([{"Y": s["Y"]} for s in test])
        acc = np.mean(np.concatenate([p["Q"] == s["Q"] for p, s in zip(pred, test, strict=True)]))
        scores[name] = (acc, model.log_probability([{"Y": s["Y"]} for s in test]).sum())
    # labels anchor the states: the semi-supervised model decodes the true states
    assert scores["semi"][0] > scores["unsupervised"][0] + 0.1
    assert scores["semi"][0] > 0.6
    assert scores["semi"][1] > scores["unsupervised"][1] - 1.0


def _fit_copy(seqs, **kwargs):
    model = dbn.load(gaussian_hmm_spec(*_truth(3), with_params=False))
    return model.fit(seqs, max_iter=4, tol=0, seed=7, **kwargs)


def test_parallel_and_dask_e_steps_equal_serial():
    truth = dbn.load(gaussian_hmm_spec(*_truth(3)))
    seqs = [{"Y": s["Y"]} for s in truth.sample(8, 40, seed=3)]
    serial = _fit_copy(seqs)
    local = _fit_copy(seqs, n_jobs=2)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster) as client:
            dask = _fit_copy(seqs, executor=client.get_executor())
    for other in (local, dask):
        np.testing.assert_allclose(other.history_, serial.history_, rtol=1e-10)
        np.testing.assert_allclose(other.cpds["Q"].table, serial.cpds["Q"].table, atol=1e-10)
        np.testing.assert_allclose(
            other.cpds["Y"].to_dict()["mean"], serial.cpds["Y"].to_dict()["mean"], atol=1e-10
        )


def test_gaussian_hmm_equals_hmmlearn():
    hmm = pytest.importorskip("hmmlearn.hmm")
    startprob, transmat, means, variances = _truth(4, K=4, D=3)
    ref = hmm.GaussianHMM(n_components=4, covariance_type="diag")
    ref.startprob_, ref.transmat_, ref.means_ = startprob, transmat, means
    ref.covars_ = variances
    model = dbn.load(gaussian_hmm_spec(startprob, transmat, means, variances))
    X, _ = ref.sample(200, random_state=0)
    assert model.log_probability({"Y": X}) == pytest.approx(ref.score(X), abs=1e-8)
    np.testing.assert_allclose(model.predict_proba({"Y": X})["Q"], ref.predict_proba(X), atol=1e-9)
    lp, path = ref.decode(X, algorithm="viterbi")
    ours, our_lp = model.viterbi({"Y": X}, return_log_probability=True)
    assert our_lp == pytest.approx(lp, abs=1e-8)
    assert np.array_equal(ours["Q"], path)


def test_fully_observed_sequences_give_closed_form_counts():
    truth = dbn.load(gaussian_hmm_spec(*_truth(6)))
    seqs = truth.sample(10, 50, seed=6)
    model = dbn.load(gaussian_hmm_spec(*_truth(6), with_params=False))
    model.fit(seqs, seed=0)
    assert len(model.history_) == 2
    counts = np.zeros((3, 3))
    for s in seqs:
        np.add.at(counts, (s["Q"][:-1], s["Q"][1:]), 1.0)
    np.testing.assert_allclose(
        model.cpds["Q"].table, counts / counts.sum(1, keepdims=True), atol=1e-12
    )
    x = np.concatenate([s["Y"] for s in seqs])
    q = np.concatenate([s["Q"] for s in seqs])
    means = np.stack([x[q == k].mean(0) for k in range(3)])
    np.testing.assert_allclose(model.cpds["Y"].to_dict()["mean"], means, atol=1e-10)

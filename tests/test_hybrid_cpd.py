"""The hybrid CPD (dbn/cpds/hybrid.py) in use: in an HMM against the true model, its
fit against independent references, model files, parallel E-steps, specs and speed.

The contract checks it shares with every CPD run in tests/test_cpds.py.
"""

from __future__ import annotations

import concurrent.futures as cf
import time
import warnings

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

import dbn
from dbn.cpds import HybridCPD, add_stats
from dbn.cpds.hybrid import _shapes, loss_and_grad
from dbn.em import EMDecreaseWarning
from dbn.errors import ParameterError, SpecError

# a 3-state HMM with Gaussian emissions (overlapping classes, so accuracy is < 1)
START = np.array([0.5, 0.3, 0.2])
TRANS = np.array([[0.90, 0.07, 0.03], [0.05, 0.90, 0.05], [0.04, 0.06, 0.90]])
MEANS = np.array([[0.0, 0.0], [1.6, 0.4], [0.3, 1.7]])
COVS = np.array([[[1.0, 0.3], [0.3, 0.8]], [[0.7, -0.2], [-0.2, 1.1]], [[1.2, 0.0], [0.0, 0.6]]])


def _draw_hmm(rng, n: int, T: int) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for _ in range(n):
        q = np.empty(T, dtype=int)
        q[0] = rng.choice(3, p=START)
        for t in range(1, T):
            q[t] = rng.choice(3, p=TRANS[q[t - 1]])
        noise = np.einsum("tde,te->td", np.linalg.cholesky(COVS)[q], rng.standard_normal((T, 2)))
        out.append((q, MEANS[q] + noise))
    return out


def _true_posteriors(x: np.ndarray) -> np.ndarray:
    """The true model's smoothed posteriors by a log-space forward-backward (T, 3)."""
    logb = np.stack([stats.multivariate_normal(MEANS[k], COVS[k]).logpdf(x) for k in range(3)], 1)
    logA = np.log(TRANS)
    T = len(x)
    la, lb = np.zeros((T, 3)), np.zeros((T, 3))
    la[0] = np.log(START) + logb[0]
    for t in range(1, T):
        la[t] = logsumexp(la[t - 1][:, None] + logA, axis=0) + logb[t]
    for t in range(T - 2, -1, -1):
        lb[t] = logsumexp(logA + (logb[t + 1] + lb[t + 1])[None, :], axis=1)
    g = la + lb
    return np.exp(g - logsumexp(g, axis=1, keepdims=True))


def _spec(obs: dict | None = None, **cpd) -> dict:
    x = {"type": "hybrid", "dim": 2, "parents": ["Q"], **(obs or {})}
    if cpd:
        x["cpd"] = cpd
    return {
        "kind": "dbn",
        "nodes": {"Q": {"type": "discrete", "states": ["a", "b", "c"], "previous": ["Q"]}, "X": x},
    }


@pytest.fixture(scope="module")
def hmm_data():
    rng = np.random.default_rng(0)
    return _draw_hmm(rng, 12, 150), _draw_hmm(rng, 12, 150)


@pytest.fixture(scope="module")
def supervised(hmm_data):
    train, _ = hmm_data
    model = dbn.load(_spec())
    return model.fit([{"Q": q, "X": x} for q, x in train], seed=0)


# ---------------------------------------------------------------------- (1) in an HMM
@pytest.mark.parametrize("hidden", [0, 8])
def test_hybrid_hmm_decodes_as_well_as_the_true_model(hmm_data, hidden):
    """Trained on labelled frames, the hybrid HMM's smoothing and Viterbi accuracy on
    new sequences is within 3 points of the true model's, and its posteriors are close
    to the true ones (an independent log-space forward-backward)."""
    train, test = hmm_data
    model = dbn.load(_spec({"hidden": hidden} if hidden else None))
    model.fit([{"Q": q, "X": x} for q, x in train], seed=0)
    truth = np.concatenate([q for q, _ in test])
    ref = np.concatenate([_true_posteriors(x) for _, x in test])
    post = np.concatenate([p["Q"] for p in model.predict_proba([{"X": x} for _, x in test])])
    path = np.concatenate([p["Q"] for p in model.viterbi([{"X": x} for _, x in test])])
    true_acc = np.mean(ref.argmax(1) == truth)
    assert 0.75 < true_acc < 0.97  # the case is neither trivial nor hopeless
    assert np.mean(post.argmax(1) == truth) > true_acc - 0.03
    assert np.mean(path == truth) > true_acc - 0.04
    assert np.mean(np.abs(post - ref).sum(axis=1)) < 0.2


def test_semi_supervised_em_runs_without_decrease_warnings(hmm_data):
    """EM with 20% of the frames labelled: the hybrid node makes EM non-monotone by
    design (CPD.em_monotone), so no EMDecreaseWarning; the labels anchor the states."""
    train, test = hmm_data
    rng = np.random.default_rng(1)
    data = [{"Q": np.where(rng.random(len(q)) < 0.2, q, -1), "X": x} for q, x in train]
    model = dbn.load(_spec())
    with warnings.catch_warnings():
        warnings.simplefilter("error", EMDecreaseWarning)
        model.fit(data, seed=0, max_iter=10)
    truth = np.concatenate([q for q, _ in test])
    pred = np.concatenate([p["Q"] for p in model.predict([{"X": x} for _, x in test])])
    ref = np.concatenate([_true_posteriors(x).argmax(1) for _, x in test])
    assert np.mean(pred == truth) > np.mean(ref == truth) - 0.06


def test_scaled_likelihood_recovers_the_generative_log_ratio():
    """Equal-covariance Gaussian classes: the true posterior is a linear softmax, so on
    40,000 labelled rows the fitted log P(q|x) - log P(q) approaches log p(x|q) - log p(x)
    (scipy densities) on new points."""
    rng = np.random.default_rng(2)
    cov = np.array([[1.0, 0.4], [0.4, 0.7]])
    prior = np.array([0.2, 0.5, 0.3])
    n = 40_000
    q = rng.choice(3, size=n, p=prior)
    x = MEANS[q] + rng.multivariate_normal(np.zeros(2), cov, size=n)
    start = HybridCPD.initialize("X", ["Q"], [3], rng, x, dim=2)
    fitted = start.maximize(start.accumulate(start.init_stats(), np.eye(3)[q], x))
    grid = rng.multivariate_normal([0.6, 0.7], 2 * cov, size=500)
    logpdf = np.stack([stats.multivariate_normal(m, cov).logpdf(grid) for m in MEANS], 1)
    ref = logpdf - logsumexp(logpdf + np.log(prior), axis=1, keepdims=True)
    np.testing.assert_allclose(fitted.state_prior, prior, atol=0.01)
    assert np.mean(np.abs(fitted.log_likelihood(grid) - ref)) < 0.05


# ---------------------------------------------------------------------- (2) the fit
def test_one_hot_soft_labels_equal_the_hard_label_fit():
    """One-hot responsibilities give sklearn's multinomial logistic regression on the
    hard labels (C = 1 / l2, unpenalised intercepts, compared up to their common shift)."""
    linear_model = pytest.importorskip("sklearn.linear_model")
    rng = np.random.default_rng(3)
    n, l2 = 600, 2.0
    q = rng.integers(3, size=n)
    x = MEANS[q] + rng.standard_normal((n, 2)) * 1.2
    start = HybridCPD.initialize("X", ["Q"], [3], rng, x, dim=2, l2=l2)
    fitted = start.maximize(start.accumulate(start.init_stats(), np.eye(3)[q], x))
    z = (x - start.mean) / start.scale
    ref = linear_model.LogisticRegression(C=1 / l2, tol=1e-12, max_iter=10_000).fit(z, q)
    np.testing.assert_allclose(fitted.W, ref.coef_.T, atol=1e-5)
    np.testing.assert_allclose(
        fitted.b - fitted.b.mean(), ref.intercept_ - ref.intercept_.mean(), atol=1e-5
    )
    # the same labels as integer-weighted one-hot rows, split in chunks: the same fit
    w = rng.integers(1, 3, size=n)
    rep = start.accumulate(start.init_stats(), np.eye(3)[np.repeat(q, w)], np.repeat(x, w, 0))
    parts = start.init_stats()
    for chunk in np.array_split(np.arange(n), 5):
        parts = add_stats(
            parts, start.accumulate(start.init_stats(), np.eye(3)[q[chunk]], x[chunk], w[chunk])
        )
    np.testing.assert_array_equal(start.maximize(parts).W, start.maximize(rep).W)


@pytest.mark.parametrize("hidden", [0, 3])
def test_gradient_matches_finite_differences(hidden):
    rng = np.random.default_rng(4)
    D, P, n = 3, 4, 50
    shapes = _shapes(D, hidden, P)
    theta = rng.standard_normal(sum(int(np.prod(s)) for s in shapes)) * 0.5
    z = rng.standard_normal((n, D))
    r = rng.dirichlet(np.ones(P), size=n) * rng.uniform(0.5, 2.0, size=(n, 1))
    f, g = loss_and_grad(theta, z, r, shapes, 0.7)
    h = 1e-6
    numeric = np.array(
        [
            (
                loss_and_grad(theta + h * e, z, r, shapes, 0.7)[0]
                - loss_and_grad(theta - h * e, z, r, shapes, 0.7)[0]
            )
            / (2 * h)
            for e in np.eye(len(theta))
        ]
    )
    np.testing.assert_allclose(g, numeric, rtol=1e-6, atol=1e-8)


# ---------------------------------------------------------------------- (3) model files
@pytest.mark.parametrize("hidden", [0, 4])
def test_save_load_round_trip_is_exact(hmm_data, tmp_path, hidden):
    train, test = hmm_data
    model = dbn.load(_spec({"hidden": hidden, "l2": 0.5}))
    model.fit([{"Q": q, "X": x} for q, x in train[:4]], seed=0)
    path = tmp_path / "hybrid.npz"
    model.save(path)
    again = dbn.load_model(path)
    a, b = model.cpds["X"], again.cpds["X"]
    assert isinstance(b, HybridCPD) and b.hidden == hidden and b.l2 == 0.5
    for key, arr in a.arrays().items():
        np.testing.assert_array_equal(b.arrays()[key], arr)
    seq = {"X": test[0][1]}
    np.testing.assert_array_equal(again.predict_proba(seq)["Q"], model.predict_proba(seq)["Q"])
    with np.load(path, allow_pickle=False) as archive:  # plain arrays only
        assert all(archive[k].dtype.kind in "biuf" for k in archive.files)


# ---------------------------------------------------------------------- (4) parallel E-steps
def test_fit_with_workers_equals_serial(hmm_data):
    """Rows gathered on 2 processes, or on a thread pool, give the serial fit: the
    M-step sees the rows in a canonical order whatever the split."""
    train, _ = hmm_data
    data = [{"X": x} for _, x in train[:6]]

    def fit(**kw):
        return dbn.load(_spec()).fit(data, max_iter=3, tol=0, seed=5, **kw)

    serial = fit()
    with cf.ThreadPoolExecutor(max_workers=3) as pool:
        others = [fit(n_jobs=2), fit(executor=pool)]
    for other in others:
        np.testing.assert_allclose(other.history_, serial.history_, rtol=1e-10)
        np.testing.assert_allclose(other.cpds["Q"].table, serial.cpds["Q"].table, atol=1e-10)
        for key, arr in serial.cpds["X"].arrays().items():
            np.testing.assert_allclose(other.cpds["X"].arrays()[key], arr, atol=1e-8)


def test_rows_in_any_order_give_the_identical_m_step():
    rng = np.random.default_rng(6)
    x = rng.standard_normal((300, 2))
    q = rng.dirichlet(np.ones(3), size=300)
    cpd = HybridCPD.initialize("X", ["Q"], [3], rng, x, dim=2)
    whole = cpd.accumulate(cpd.init_stats(), q, x)
    perm = rng.permutation(300)
    a, b = perm[:130], perm[130:]
    split = add_stats(
        cpd.accumulate(cpd.init_stats(), q[b], x[b]), cpd.accumulate(cpd.init_stats(), q[a], x[a])
    )
    assert cpd.maximize(split).to_dict() == cpd.maximize(whole).to_dict()


# ---------------------------------------------------------------------- (5) specs
@pytest.mark.parametrize(
    "obs,cpd,path",
    [
        ({"hidden": -1}, None, "nodes.X.hidden"),
        ({"hidden": 2.5}, None, "nodes.X.hidden"),
        ({"hidden": "many"}, None, "nodes.X.hidden"),
        ({"l2": 0}, None, "nodes.X.l2"),
        ({"l2": "strong"}, None, "nodes.X.l2"),
        ({"l2": float("nan")}, None, "nodes.X.l2"),
        ({"hiden": 3}, None, "nodes.X"),
        (None, {"l2": -1.0}, "nodes.X.cpd.l2"),
        (None, {"W": [[1.0]], "b": [0.0]}, "nodes.X.cpd"),
    ],
)
def test_bad_options_raise_spec_errors_with_the_yaml_path(obs, cpd, path):
    spec = _spec(obs)
    if cpd is not None:
        good = HybridCPD.initialize("X", ["Q"], [3], np.random.default_rng(0), dim=2).to_dict()
        spec["nodes"]["X"]["cpd"] = {**good, **cpd}
    with pytest.raises(SpecError) as err:
        dbn.load(spec)
    assert err.value.path == path or str(err.value).startswith(path + ":"), str(err.value)


def test_hybrid_options_only_on_hybrid_nodes():
    spec = _spec({"hidden": 3})
    spec["nodes"]["X"]["type"] = "gaussian"
    with pytest.raises(SpecError, match=r"nodes\.X: unknown keys \['hidden'\]"):
        dbn.load(spec)


def test_cpd_and_node_options_must_agree():
    good = HybridCPD.initialize("X", ["Q"], [3], np.random.default_rng(0), dim=2).to_dict()
    spec = _spec({"l2": 3.0}, **good)
    with pytest.raises(SpecError, match=r"nodes\.X\.cpd: l2 of 'X': the node declares 3\.0"):
        dbn.load(spec)


def test_sampling_a_hybrid_model_refuses_clearly(supervised):
    with pytest.raises(ParameterError, match="no distribution to sample from"):
        supervised.sample(1, 5, seed=0)


# ---------------------------------------------------------------------- (6) speed
def _best_of(f, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


@pytest.mark.parametrize("hidden", [0, 16])
def test_likelihood_is_vectorised(hidden):
    """40,000 frames in one call (missing cells included) equal the same frames one call
    each.  The speed of the batched call is the benchmarks' business, not a unit
    test's (no wall-clock thresholds in tests)."""
    rng = np.random.default_rng(7)
    D, P, n = 12, 20, 40_000
    hidden_layer = (
        {"W_hidden": rng.standard_normal((D, hidden)), "b_hidden": rng.standard_normal(hidden)}
        if hidden
        else {}
    )
    cpd = HybridCPD(
        "X",
        rng.standard_normal((hidden or D, P)),
        rng.standard_normal(P),
        np.zeros(D),
        np.ones(D),
        np.full(P, 1 / P),
        ["Q"],
        [P],
        **hidden_layer,
    )
    x = rng.standard_normal((n, D))
    x[rng.random(x.shape) < 0.05] = np.nan
    ll = cpd.log_likelihood(x)
    assert ll.shape == (n, P) and np.all(np.isfinite(ll))
    np.testing.assert_allclose(np.vstack([cpd.log_likelihood(r[None]) for r in x[:50]]), ll[:50])


def _two_level_spec(obs: dict) -> dict:
    """A 2-level HHMM (calm, busy over lo, mid, hi) observing one 2-D column pair."""
    return {
        "kind": "hhmm",
        "levels": [
            {
                "name": "mood",
                "states": ["calm", "busy"],
                "start": [0.5, 0.5],
                "transitions": [[0.5, 0.5], [0.5, 0.5]],
            },
            {
                "name": "activity",
                "states": ["lo", "mid", "hi"],
                "models": {
                    "calm": {
                        "children": ["lo", "mid"],
                        "start": [0.7, 0.3],
                        "transitions": [[0.9, 0.1], [0.2, 0.8]],
                        "end": [0.05, 0.1],
                    },
                    "busy": {
                        "children": ["mid", "hi"],
                        "start": [0.3, 0.7],
                        "transitions": [[0.8, 0.2], [0.1, 0.9]],
                        "end": [0.1, 0.05],
                    },
                },
            },
        ],
        "observations": {"x": {"columns": ["x0", "x1"], "depends_on": ["activity"], **obs}},
    }


def test_a_hybrid_observation_in_a_kind_hhmm_spec_trains_and_recognises(tmp_path):
    """``type: hybrid`` is usable in a kind: hhmm spec through the CPD registry (no
    plugin edit): trained on labelled sequences drawn from a Gaussian-emission HHMM,
    it recognises held-out ones with every label hidden about as well as the
    generating model does, and survives a model file."""
    from models.hhmm import from_spec

    mean = [[-2.0, 0.0], [0.0, 2.0], [2.0, 0.0]]
    cov = [np.eye(2).tolist()] * 3
    truth = from_spec(_two_level_spec({"type": "gaussian", "cpd": {"mean": mean, "cov": cov}}))
    samples = truth.sample(16, 100, seed=4)
    states, moods = truth.states("activity"), truth.states("mood")

    def as_seq(s, labels):
        seq = {"x0": s["x"][:, 0], "x1": s["x"][:, 1]}
        if labels:
            seq["mood"] = [moods[i] for i in s["mood"]]
            seq["activity"] = [states[i] for i in s["activity"]]
        return seq

    model = from_spec(_two_level_spec({"type": "hybrid", "l2": 1.0}))
    assert isinstance(model.dbn.cpds.get("x"), HybridCPD) or model.dbn.cpds.get("x") is None
    model.fit([as_seq(s, True) for s in samples[:10]], max_iter=3, seed=0)
    assert isinstance(model.dbn.cpds["x"], HybridCPD)
    test = [as_seq(s, False) for s in samples[10:]]
    truth_acc = np.mean(
        [
            np.mean(p["activity"] == s["activity"])
            for p, s in zip(truth.predict(test), samples[10:], strict=True)
        ]
    )
    acc = np.mean(
        [
            np.mean(p["activity"] == s["activity"])
            for p, s in zip(model.predict(test), samples[10:], strict=True)
        ]
    )
    assert acc > truth_acc - 0.05, (acc, truth_acc)
    model.save(tmp_path / "hybrid.npz")
    back = dbn.load_model(tmp_path / "hybrid.npz")
    np.testing.assert_allclose(back.log_probability(test), model.log_probability(test))

"""dbn.hmm against hmmlearn (the peer it imitates): with the same parameters, the
posteriors, scores and Viterbi paths are equal; a fit from one seed is as good as the
best of five seeded hmmlearn fits; the scikit-learn estimator protocol; bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hmmlearn import hmm as ref

from dbn import errors, hmm

LENGTHS = [None, [150], [40, 60, 50], [1, 99, 1, 49]]  # 150 frames in all
COVARIANCE_TYPES = ["spherical", "diag", "full", "tied"]
TOL = 1e-8


def _three_state_model(covariance_type="full"):
    """A 3-state 2-D Gaussian HMM (hmmlearn) with overlapping states."""
    model = ref.GaussianHMM(3, covariance_type="full")
    model.startprob_ = np.array([0.6, 0.3, 0.1])
    model.transmat_ = np.array([[0.8, 0.1, 0.1], [0.2, 0.7, 0.1], [0.1, 0.2, 0.7]])
    model.means_ = np.array([[0.0, 0.0], [2.5, 2.5], [-2.5, 2.0]])
    model.covars_ = np.array([[[0.7, 0.3], [0.3, 0.7]], np.eye(2), [[2.0, -0.4], [-0.4, 1.0]]])
    return model


def _fitted_peer(make, X, lengths=None):
    """An hmmlearn model fitted a few iterations (generic, non-symmetric parameters)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # hmmlearn's convergence chatter
        return make().fit(X, lengths)


_PEERS: dict = {}


def _peer(key, make, X):
    """One fitted peer per model and covariance type, shared by the lengths cases."""
    if key not in _PEERS:
        _PEERS[key] = _fitted_peer(make, X)
    return _PEERS[key]


def _copy_parameters(ours, theirs, names):
    for name in ("startprob_", "transmat_", *names):
        setattr(ours, name, getattr(theirs, name))
    return ours


def _assert_same_inference(ours, theirs, X, lengths):
    assert ours.score(X, lengths) == pytest.approx(theirs.score(X, lengths), abs=TOL)
    lp, post = ours.score_samples(X, lengths)
    lp_ref, post_ref = theirs.score_samples(X, lengths)
    assert lp == pytest.approx(lp_ref, abs=TOL)
    assert post.shape == post_ref.shape == (len(X), ours.n_components)
    np.testing.assert_allclose(post, post_ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(ours.predict_proba(X, lengths), post_ref, rtol=0, atol=TOL)
    vlp, path = ours.decode(X, lengths)
    vlp_ref, path_ref = theirs.decode(X, lengths, algorithm="viterbi")
    assert vlp == pytest.approx(vlp_ref, abs=TOL)
    np.testing.assert_array_equal(path, path_ref)
    np.testing.assert_array_equal(ours.predict(X, lengths), theirs.predict(X, lengths))
    mlp, mpath = ours.decode(X, lengths, algorithm="map")
    mlp_ref, mpath_ref = theirs.decode(X, lengths, algorithm="map")
    assert mlp == pytest.approx(mlp_ref, abs=TOL)
    np.testing.assert_array_equal(mpath, mpath_ref)


@pytest.fixture(scope="module")
def gaussian_data():
    X, _ = _three_state_model().sample(150, random_state=1)
    return X


@pytest.mark.parametrize("covariance_type", COVARIANCE_TYPES)
@pytest.mark.parametrize("lengths", LENGTHS)
def test_gaussian_hmm_equals_hmmlearn(gaussian_data, covariance_type, lengths):
    X = gaussian_data
    theirs = _peer(
        ("gaussian", covariance_type),
        lambda: ref.GaussianHMM(3, covariance_type=covariance_type, n_iter=3, random_state=0),
        X,
    )
    ours = hmm.GaussianHMM(3, covariance_type=covariance_type)
    _copy_parameters(ours, theirs, ["means_"])
    ours.covars_ = theirs._covars_  # hmmlearn's storage of the covariance type
    _assert_same_inference(ours, theirs, X, lengths)
    full = ours.covars_
    assert full.shape == (3, 2, 2)
    if covariance_type != "spherical":  # hmmlearn's fitted spherical covars_ is (6, 2, 2)
        np.testing.assert_allclose(full, theirs.covars_, rtol=0, atol=1e-12)
    assert ours.aic(X, lengths) == pytest.approx(theirs.aic(X, lengths), abs=1e-6)
    assert ours.bic(X, lengths) == pytest.approx(theirs.bic(X, lengths), abs=1e-6)


@pytest.mark.parametrize("covariance_type", COVARIANCE_TYPES)
@pytest.mark.parametrize("lengths", LENGTHS[1:])
def test_gmm_hmm_equals_hmmlearn(gaussian_data, covariance_type, lengths):
    X = gaussian_data
    theirs = _peer(
        ("gmm", covariance_type),
        lambda: ref.GMMHMM(2, n_mix=2, covariance_type=covariance_type, n_iter=3, random_state=0),
        X,
    )
    ours = hmm.GMMHMM(2, n_mix=2, covariance_type=covariance_type)
    _copy_parameters(ours, theirs, ["weights_", "means_", "covars_"])
    _assert_same_inference(ours, theirs, X, lengths)
    assert ours.covars_.shape == theirs.covars_.shape


@pytest.mark.parametrize("lengths", LENGTHS)
def test_categorical_hmm_equals_hmmlearn(lengths):
    rng = np.random.default_rng(3)
    X = rng.choice(4, size=(150, 1), p=[0.5, 0.2, 0.2, 0.1])
    theirs = _peer("categorical", lambda: ref.CategoricalHMM(3, n_iter=3, random_state=0), X)
    ours = _copy_parameters(hmm.CategoricalHMM(3), theirs, ["emissionprob_"])
    _assert_same_inference(ours, theirs, X, lengths)
    assert ours.aic(X, lengths) == pytest.approx(theirs.aic(X, lengths), abs=1e-6)


def test_fit_reaches_the_best_of_five_hmmlearn_fits():
    """One fit from random_state=0 scores at least the best of five seeded hmmlearn
    fits (same n_iter and tol) less 0.01 nats per frame."""
    X, _ = _three_state_model().sample(500, random_state=7)
    lengths = [200, 300]
    best = max(
        _fitted_peer(
            lambda s=seed: ref.GaussianHMM(3, "full", n_iter=20, random_state=s), X, lengths
        ).score(X, lengths)
        for seed in range(5)
    )
    ours = hmm.GaussianHMM(3, "full", n_iter=20, random_state=0).fit(X, lengths)
    score = ours.score(X, lengths)
    print(
        f"dbn.hmm {score:.4f}, hmmlearn best of five {best:.4f}, per frame {(score - best) / len(X):+.2e}"
    )
    assert score >= best - 0.01 * len(X)
    assert ours.history_[-1] == pytest.approx(score, abs=1e-6)
    assert np.all(np.diff(ours.history_) > -1e-8)  # EM never decreases
    assert ours.monitor_.history == tuple(ours.history_)
    assert ours.monitor_.iter == len(ours.history_) - 1


@pytest.mark.parametrize(
    "make",
    [
        lambda: hmm.GaussianHMM(2, "spherical", n_iter=5, random_state=0),
        lambda: hmm.GMMHMM(2, n_mix=2, covariance_type="tied", n_iter=3, random_state=0),
        lambda: hmm.GaussianHMM(2, "diag", n_iter=5, random_state=0, params="stc"),
    ],
    ids=["gaussian", "gmm-tied", "means-fixed"],
)
def test_fit_attributes_have_hmmlearn_shapes(gaussian_data, make):
    model = make()
    if "m" not in model.params:
        model.means_ = np.array([[0.0, 0.0], [2.0, 2.0]])
        model.init_params = "stc"
    model.fit(gaussian_data, [100, 50])
    assert model.startprob_.shape == (2,) and model.transmat_.shape == (2, 2)
    np.testing.assert_allclose(model.transmat_.sum(axis=1), 1.0)
    if isinstance(model, hmm.GMMHMM):
        assert model.weights_.shape == (2, 2) and model.means_.shape == (2, 2, 2)
        assert model.covars_.shape == (2, 2, 2)  # one tied matrix per state
    else:
        assert model.means_.shape == (2, 2) and model.covars_.shape == (2, 2, 2)
    if "m" not in model.params:
        np.testing.assert_array_equal(model.means_, [[0.0, 0.0], [2.0, 2.0]])
    X, Z = model.sample(20, random_state=4)
    assert X.shape == (20, 2) and Z.shape == (20,) and Z.dtype.kind == "i"
    np.testing.assert_array_equal(model.sample(20, random_state=4)[0], X)


def test_categorical_fit_and_sample():
    X = np.random.default_rng(0).choice(3, size=(120, 1))
    model = hmm.CategoricalHMM(2, n_iter=5, random_state=0).fit(X)
    assert model.n_features is None  # the parameter is stored unchanged
    assert model.emissionprob_.shape == (2, 3)
    S, Z = model.sample(10, random_state=1)
    assert S.shape == (10, 1) and Z.shape == (10,)


def test_priors_and_decoder_option():
    """Array Dirichlet priors are accepted (EM then raises the posterior, without a
    likelihood-decrease warning); ``algorithm`` picks the decoder of ``predict``."""
    X = np.array([[0], [1], [1], [0], [2]] * 20)
    prior = [[3.0, 1.0], [1.0, 3.0]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = hmm.CategoricalHMM(2, transmat_prior=prior, random_state=0, algorithm="map")
        model.fit(X)
    np.testing.assert_array_equal(model.predict(X), model.decode(X, algorithm="map")[1])
    assert model.get_params()["transmat_prior"] is prior


def test_clone_and_params():
    sklearn_base = pytest.importorskip("sklearn.base")
    model = hmm.GaussianHMM(4, covariance_type="full", random_state=3, n_iter=7)
    twin = sklearn_base.clone(model)
    assert type(twin) is hmm.GaussianHMM and twin.get_params() == model.get_params()
    assert twin.set_params(n_components=2) is twin and twin.n_components == 2
    assert "n_components=4" in repr(model) and "n_iter=7" in repr(model)
    gmm = sklearn_base.clone(hmm.GMMHMM(2, n_mix=3))
    assert gmm.get_params()["n_mix"] == 3
    with pytest.raises(errors.ParameterError, match="n_mixes"):
        gmm.set_params(n_mixes=2)


def test_in_a_scikit_learn_pipeline(gaussian_data):
    pipeline = pytest.importorskip("sklearn.pipeline")
    preprocessing = pytest.importorskip("sklearn.preprocessing")
    steps = [("scale", preprocessing.StandardScaler()), ("hmm", hmm.GaussianHMM(2, n_iter=3))]
    model = pipeline.Pipeline(steps).fit(gaussian_data)
    assert model.predict(gaussian_data).shape == (len(gaussian_data),)
    assert np.isfinite(model.score(gaussian_data))


def test_parameters_set_by_hand_predict_without_fit():
    model = hmm.GaussianHMM(2, covariance_type="spherical")
    model.startprob_ = [0.5, 0.5]
    model.transmat_ = [[0.9, 0.1], [0.1, 0.9]]
    model.means_ = [[0.0], [5.0]]
    model.covars_ = [1.0, 1.0]
    np.testing.assert_array_equal(model.predict([[0.1], [0.2], [5.1], [4.8]]), [0, 0, 1, 1])
    np.testing.assert_allclose(model.covars_, [[[1.0]], [[1.0]]])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda m, X: m.score(X[:, 0]), "X"),
        (lambda m, X: m.score(X[:, :1]), "X"),
        (lambda m, X: m.score(X, [10, 10]), "lengths"),
        (lambda m, X: m.predict(X, [0, 30]), "lengths"),
        (lambda m, X: hmm.GaussianHMM(0).fit(X), "n_components"),
        (lambda m, X: hmm.GaussianHMM(2, covariance_type="banana").fit(X), "covariance_type"),
        (lambda m, X: hmm.GaussianHMM(2, params="stmx").fit(X), "params"),
        (lambda m, X: hmm.GMMHMM(2, n_mix=0).fit(X), "n_mix"),
        (lambda m, X: hmm.GaussianHMM(2).score(X), "startprob_"),
        (lambda m, X: m.set_params(transmat_prior=1).decode(X, algorithm="best"), "algorithm"),
        (lambda m, X: m.sample(0), "n_samples"),
        (lambda m, X: hmm.CategoricalHMM(2).fit(np.array([[0], [-1]])), "X"),
        (lambda m, X: hmm.CategoricalHMM(2, n_features=2).fit(np.array([[0], [2]])), "n_features"),
    ],
)
def test_bad_input_raises_naming_the_parameter(call, message):
    model = hmm.GaussianHMM(2, "diag")
    model.startprob_, model.transmat_ = np.array([0.5, 0.5]), np.full((2, 2), 0.5)
    model.means_, model.covars_ = np.zeros((2, 2)), np.ones((2, 2))
    X = np.zeros((30, 2))
    with pytest.raises(errors.DBNError, match=message):
        call(model, X)


def test_failed_fit_leaves_the_model_unchanged(gaussian_data):
    model = hmm.GaussianHMM(2, n_iter=2, random_state=0).fit(gaussian_data)
    means = model.means_.copy()
    with pytest.raises(errors.EvidenceError, match="lengths"):
        model.fit(np.zeros((4, 3)), [1, 1])
    np.testing.assert_array_equal(model.means_, means)


def test_missing_components_are_marginalised(gaussian_data):
    """NaN in X (refused by hmmlearn): the score of a frame with one component missing
    equals the score of the model on the other component alone."""
    X = gaussian_data[:20].copy()
    X[3, 1] = np.nan
    model = hmm.GaussianHMM(2, "diag")
    model.startprob_, model.transmat_ = [0.5, 0.5], [[0.9, 0.1], [0.2, 0.8]]
    model.means_, model.covars_ = [[0.0, 0.0], [2.0, 2.0]], [[1.0, 2.0], [0.5, 1.5]]
    one = hmm.GaussianHMM(2, "diag")
    one.startprob_, one.transmat_ = model.startprob_, model.transmat_
    one.means_, one.covars_ = [[0.0], [2.0]], [[1.0], [0.5]]
    assert np.isfinite(model.score(X))
    assert model.score(X[3:4]) == pytest.approx(one.score(X[3:4, :1]), abs=1e-12)


def test_bad_attribute_names_the_attribute():
    model = hmm.GaussianHMM(2)
    model.startprob_, model.means_, model.covars_ = [0.5, 0.5], np.zeros((2, 1)), np.ones((2, 1))
    model.transmat_ = [[0.5, 0.6], [0.5, 0.5]]
    with pytest.raises(errors.ParameterError, match="transmat_"):
        model.score(np.zeros((3, 1)))

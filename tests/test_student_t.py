"""The Student-t option (``dof``) of the Gaussian and GMM CPDs (dbn/cpds/_gaussian_math.py).

References are independent of the code under test: ``scipy.stats.t`` and
``scipy.stats.multivariate_t`` for densities, forward-backward over scipy densities for
the engine's paths, the generating parameters for EM.  The contract suite
(tests/test_cpds.py) also runs a Gaussian and a mixture case with ``dof`` through every
CPD check.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

import dbn
from dbn.cpds import GMMCPD, GaussianCPD
from dbn.errors import ParameterError, SpecError
from models.hhmm.model import from_spec

COVARIANCES = ("full", "diag", "spherical", "tied")


def _spd(rng, D):
    A = rng.standard_normal((D, D))
    return A @ A.T / D + 0.5 * np.eye(D)


def _storage(full: np.ndarray, covariance: str):
    """The CPD's ``cov`` argument of a covariance type from full matrices (K, D, D)
    that already have that structure."""
    if covariance == "full":
        return full
    if covariance == "diag":
        return np.diagonal(full, axis1=1, axis2=2)
    if covariance == "spherical":
        return full[:, 0, 0]
    return full[0]


def _structured(rng, K, D, covariance):
    """K scale matrices (K, D, D) with the structure of ``covariance``."""
    full = np.stack([_spd(rng, D) for _ in range(K)])
    if covariance == "diag":
        full = np.diagonal(full, axis1=1, axis2=2)[..., None] * np.eye(D)
    elif covariance == "spherical":
        full = rng.uniform(0.5, 2.0, K)[:, None, None] * np.eye(D)
    elif covariance == "tied":
        full = np.broadcast_to(full[0], full.shape)
    return full


# ---------------------------------------------------------------------- densities
@pytest.mark.parametrize("nu", [0.7, 1.0, 3.0, 30.0])
def test_univariate_density_is_scipys_t(nu):
    cpd = GaussianCPD("X", [[0.5], [-2.0]], [[2.0], [0.3]], ["Q"], [2], covariance="diag", dof=nu)
    x = np.linspace(-40, 40, 81)[:, None]
    ref = np.stack([stats.t(nu, 0.5, np.sqrt(2.0)).logpdf(x[:, 0]),
                    stats.t(nu, -2.0, np.sqrt(0.3)).logpdf(x[:, 0])], axis=1)  # fmt: skip
    np.testing.assert_allclose(cpd.log_likelihood(x), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("covariance", COVARIANCES)
def test_mixture_density_is_scipys_multivariate_t_with_missing_components(covariance):
    """Each row's observed sub-vector o: log sum_m w_m t_nu(x_o; mu_m,o, Sigma_m,oo)."""
    rng = np.random.default_rng(0)
    D, M, nu = 4, 3, 2.5
    full = _structured(rng, M, D, covariance)
    mean, w = rng.normal(0, 2, (M, D)), rng.dirichlet(np.ones(M))
    cpd = GMMCPD("X", w, mean, _storage(full, covariance), covariance=covariance, dof=nu)
    x = rng.standard_t(2.0, (200, D)) * 3
    x[rng.random(x.shape) < 0.3] = np.nan
    ref = np.zeros(len(x))
    for n, row in enumerate(x):
        o = ~np.isnan(row)
        if o.any():
            comps = [
                stats.multivariate_t(mean[m][o], full[m][np.ix_(o, o)], df=nu).logpdf(row[o])
                for m in range(M)
            ]
            ref[n] = logsumexp(np.log(w) + comps)
    np.testing.assert_allclose(cpd.log_likelihood(x)[:, 0], ref, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("covariance", COVARIANCES)
def test_large_dof_is_the_gaussian(covariance):
    """nu = 1e8: log-densities within 1e-6 (relative) of the Gaussian's, and one EM step
    gives the Gaussian's parameters to 1e-6; the gap is the t's own, O(delta^2 / nu) for
    a squared Mahalanobis distance delta (2e-6 at delta = 30), so at nu = 1e12 it is
    below 1e-9 everywhere."""
    rng = np.random.default_rng(1)
    D, M = 3, 2
    full = _structured(rng, 2 * M, D, covariance)
    mean = rng.normal(0, 2, (2, M, D))
    args = dict(covariance=covariance, parents=["Q"], parent_cards=[2])
    cov = _storage(full, covariance)
    cov = cov if covariance == "tied" else cov.reshape((2, M) + cov.shape[1:])
    w = [[0.3, 0.7], [0.5, 0.5]]
    gauss = GMMCPD("X", w, mean, cov, **args)
    t = GMMCPD("X", w, mean, cov, dof=1e8, **args)
    config = rng.integers(2, size=500)
    x = gauss.sample(config, rng)
    x[rng.random(x.shape) < 0.2] = np.nan
    np.testing.assert_allclose(t.log_likelihood(x), gauss.log_likelihood(x), rtol=1e-6)
    far = GMMCPD("X", w, mean, cov, dof=1e12, **args)
    np.testing.assert_allclose(far.log_likelihood(x), gauss.log_likelihood(x), rtol=0, atol=1e-9)
    q = rng.dirichlet(np.ones(2), size=len(x))
    g1 = gauss.maximize(gauss.accumulate(gauss.init_stats(), q, x))
    t1 = t.maximize(t.accumulate(t.init_stats(), q, x))
    np.testing.assert_allclose(t1.weights, g1.weights, atol=1e-6)
    np.testing.assert_allclose(t1.mean, g1.mean, atol=1e-6)
    np.testing.assert_allclose(t1.covariance_matrices(), g1.covariance_matrices(), atol=1e-6)


def test_without_dof_the_statistics_and_spec_are_the_gaussians():
    cpd = GMMCPD("X", [0.5, 0.5], [[0.0], [1.0]], [[1.0], [2.0]], covariance="diag")
    assert cpd.dof is None and set(cpd.init_stats()) == {"sum_w", "sum_x", "sum_xx"}
    assert "dof" not in cpd.to_dict()
    t = GMMCPD("X", [0.5, 0.5], [[0.0], [1.0]], [[1.0], [2.0]], covariance="diag", dof=4)
    assert set(t.init_stats()) == {"sum_w", "sum_u", "sum_x", "sum_xx"}
    assert t.to_dict()["dof"] == 4.0


# ---------------------------------------------------------------------- EM
def _em(cpd, x, n_iter):
    q = np.ones((len(x), cpd.n_parent_configs))
    history = [float(cpd.log_likelihood(x).sum())]
    for _ in range(n_iter):
        cpd = cpd.maximize(cpd.accumulate(cpd.init_stats(), q, x))
        history.append(float(cpd.log_likelihood(x).sum()))
    return cpd, np.array(history)


@pytest.mark.parametrize("covariance", COVARIANCES)
def test_em_recovers_a_t_with_missing_values(covariance):
    """8,000 rows of t_4 (20 % of the entries missing): EM from the data's spread climbs
    the likelihood at every step and ends within ~5 standard errors of the truth (se of
    a location ~ 0.02, of a scale entry ~ 0.03 at this size)."""
    rng = np.random.default_rng(2)
    D, nu = 3, 4.0
    full = _structured(rng, 1, D, covariance)
    mu = np.array([1.0, -2.0, 0.5])
    truth = GaussianCPD("X", mu, _storage(full, covariance), covariance=covariance, dof=nu)
    x = truth.sample(np.zeros(8000, dtype=int), rng)
    x[rng.random(x.shape) < 0.2] = np.nan
    start = GaussianCPD.initialize("X", [], [], rng, x, dim=D, covariance=covariance, dof=nu)
    fitted, history = _em(start, x, 60)
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[:-1]))
    np.testing.assert_allclose(fitted.mean[0], mu, atol=0.1)
    np.testing.assert_allclose(fitted.covariance_matrices()[0], full[0], atol=0.15)
    # the Gaussian's ML covariance would be nu / (nu - 2) = 2 times the scale: the
    # recovered scale is the t's, not the sample covariance
    assert np.trace(fitted.covariance_matrices()[0]) < 0.7 * np.trace(
        np.cov(x[~np.isnan(x).any(1)].T)
    )


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_em_recovers_a_t_mixture(covariance):
    weights = np.array([0.35, 0.65])
    means = np.array([[-2.0, 1.0], [2.5, -1.0]])
    full = np.array([[[1.0, 0.3], [0.3, 0.6]], [[0.5, -0.2], [-0.2, 0.8]]])
    if covariance == "diag":
        full = np.diagonal(full, axis1=1, axis2=2)[..., None] * np.eye(2)
    cov = _storage(full, covariance)
    truth = GMMCPD("X", weights, means, cov, covariance=covariance, dof=3.0)
    rng = np.random.default_rng(3)
    x = truth.sample(np.zeros(6000, dtype=int), rng)
    x[rng.random(x.shape) < 0.1] = np.nan
    start = GMMCPD(
        "X", [0.5, 0.5], means + [[0.8, -0.6], [-0.7, 0.9]], 2.0 * cov, covariance=covariance,
        dof=3.0,
    )  # fmt: skip
    fitted, history = _em(start, x, 80)
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[:-1]))
    np.testing.assert_allclose(fitted.weights[0], weights, atol=0.03)
    np.testing.assert_allclose(fitted.mean[0], means, atol=0.1)
    np.testing.assert_allclose(fitted.covariance_matrices()[0], full, atol=0.15)


def test_m_step_is_the_ecm_update():
    """One step by hand (Liu and Rubin 1995, eq. 7-9) with weighted rows: u = (nu + D) /
    (nu + delta), mu = sum r u x / sum r u, Sigma = sum r u (x - mu)(x - mu)^T / sum r."""
    rng = np.random.default_rng(4)
    D, nu = 2, 5.0
    S0, m0 = _spd(rng, D), np.array([0.3, -0.1])
    cpd = GaussianCPD("X", [m0, m0 + 1], np.stack([S0, 2 * S0]), ["Q"], [2], dof=nu)
    x = rng.standard_t(3.0, (300, D))
    q = rng.dirichlet(np.ones(2), size=300)
    r = q * rng.uniform(0.2, 1.5, size=300)[:, None]
    fitted = cpd.maximize(cpd.accumulate(cpd.init_stats(), q, x, r.sum(1) / q.sum(1)))
    for p, (mu, S) in enumerate([(m0, S0), (m0 + 1, 2 * S0)]):
        d = x - mu
        u = (nu + D) / (nu + np.einsum("ni,ij,nj->n", d, np.linalg.inv(S), d))
        new_mu = (r[:, p] * u) @ x / (r[:, p] * u).sum()
        e = x - new_mu
        new_S = np.einsum("n,ni,nj->ij", r[:, p] * u, e, e) / r[:, p].sum()
        np.testing.assert_allclose(fitted.mean[p], new_mu, rtol=1e-10)
        np.testing.assert_allclose(fitted.covariance_matrices()[p], new_S, rtol=1e-10)


def test_outliers_move_the_t_less_than_the_gaussian():
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(0.0, 1.0, (950, 1)), rng.normal(30.0, 1.0, (50, 1))])
    g, _ = _em(GaussianCPD("X", [0.0], [1.0], covariance="diag"), x, 1)
    t, _ = _em(GaussianCPD("X", [0.0], [1.0], covariance="diag", dof=3.0), x, 50)
    assert abs(g.mean[0, 0]) > 1.4 and abs(t.mean[0, 0]) < 0.2


# ---------------------------------------------------------------------- bad values
@pytest.mark.parametrize("dof", [0, -1.0, float("inf"), float("nan"), "five", True, [3]])
def test_bad_dof_is_refused_naming_it(dof):
    with pytest.raises(ParameterError, match="dof of 'X' must be a finite number > 0") as err:
        GaussianCPD("X", [0.0], [1.0], covariance="diag", dof=dof)
    assert err.value.key == "dof"


def test_dof_of_node_and_cpd_must_agree():
    with pytest.raises(ParameterError, match="the node declares 3 but its cpd says 4"):
        GaussianCPD.from_dict(
            {"mean": [0.0], "cov": [1.0], "dof": 4}, "X", dim=1, covariance="diag", dof=3
        )


# ---------------------------------------------------------------------- the engine's paths
def _hmm_spec(dof=3.0):
    """Two hidden states, a two-component t mixture (diag) per state."""
    return {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": ["a", "b"],
                "previous": ["Q"],
                "initial": {"table": [0.6, 0.4]},
                "cpd": {"table": [[0.9, 0.1], [0.2, 0.8]]},
            },
            "Y": {
                "type": "gmm",
                "dim": 2,
                "components": 2,
                "covariance": "diag",
                "dof": dof,
                "parents": ["Q"],
                "cpd": {
                    "weights": [[0.3, 0.7], [0.5, 0.5]],
                    "mean": [[[0.0, 0.0], [1.0, -1.0]], [[3.0, 2.0], [2.0, 4.0]]],
                    "cov": [[[1.0, 0.5], [0.7, 1.2]], [[0.4, 2.0], [1.0, 1.0]]],
                },
            },
        },
    }


def _reference(y):
    """Forward-backward with scipy's t densities (independent of the CPD): the
    log-likelihood (float), smoothed (T, 2) and filtered (T, 2) marginals of Q."""
    d = _hmm_spec()["nodes"]
    start, A = np.array(d["Q"]["initial"]["table"]), np.array(d["Q"]["cpd"]["table"])
    c = d["Y"]["cpd"]
    logb = np.zeros((len(y), 2))
    for n, row in enumerate(y):
        o = ~np.isnan(row)
        if not o.any():
            continue
        for q in range(2):
            comps = [
                stats.multivariate_t(
                    np.array(c["mean"][q][m])[o], np.diag(np.array(c["cov"][q][m])[o]), df=3.0
                ).logpdf(row[o])
                for m in range(2)
            ]
            logb[n, q] = logsumexp(np.log(c["weights"][q]) + np.asarray(comps))
    b = np.exp(logb)
    alpha, scale = np.zeros_like(b), np.zeros(len(y))
    for t in range(len(y)):
        a = (start if t == 0 else alpha[t - 1] @ A) * b[t]
        scale[t] = a.sum()
        alpha[t] = a / scale[t]
    beta = np.ones_like(b)
    for t in range(len(y) - 2, -1, -1):
        beta[t] = A @ (b[t + 1] * beta[t + 1]) / scale[t + 1]
    post = alpha * beta
    return np.log(scale).sum(), post / post.sum(1, keepdims=True), alpha


def _sequence(T=30, seed=6):
    rng = np.random.default_rng(seed)
    y = rng.standard_t(2.0, (T, 2)) * 2 + 1
    y[rng.random(y.shape) < 0.2] = np.nan
    y[5] = np.nan  # a wholly missing frame
    return y


@pytest.mark.parametrize("path", ["chain", "tree"])
def test_dbn_offline_paths_match_forward_backward(path):
    model = dbn.load(_hmm_spec())
    model.inference_path = path
    assert model.cpds["Y"].dof == 3.0
    y = _sequence()
    ll, post, filt = _reference(y)
    seq = {"Y": y}
    assert model.log_probability(seq) == pytest.approx(ll, abs=1e-9)
    np.testing.assert_allclose(model.predict_proba(seq)["Q"], post, atol=1e-10)
    np.testing.assert_allclose(model.filter(seq)["Q"], filt, atol=1e-10)


def test_dbn_online_and_fixed_lag_match_forward_backward():
    model = dbn.load(_hmm_spec())
    y = _sequence()
    _, _, filt = _reference(y)
    stream = model.online()
    for t in range(len(y)):
        np.testing.assert_allclose(stream.step({"Y": y[t]})["Q"], filt[t], atol=1e-10)
    lag, lagged = 3, model.online(lag=3)
    for t in range(len(y)):
        beliefs = lagged.step({"Y": y[t]})
        if t >= lag:  # about frame t - lag, given frames 0..t
            np.testing.assert_allclose(beliefs["Q"], _reference(y[: t + 1])[1][t - lag], atol=1e-10)


def test_dbn_fit_climbs_and_the_model_file_round_trips(tmp_path):
    truth = dbn.load(_hmm_spec())
    seqs = truth.sample(6, 80, seed=7)
    for s in seqs:
        s.pop("Q")
    spec = _hmm_spec()
    del spec["nodes"]["Y"]["cpd"]  # initialised from the data at fit time
    model = dbn.load(spec).fit(seqs, max_iter=15, seed=0)
    assert model.cpds["Y"].dof == 3.0
    h = np.asarray(model.history_)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[:-1]))
    model.save(tmp_path / "t.npz")
    back = dbn.load_model(tmp_path / "t.npz")
    assert back.to_spec()["nodes"]["Y"]["dof"] == back.to_spec()["nodes"]["Y"]["cpd"]["dof"] == 3
    assert back.cpds["Y"].dof == 3.0
    # (mixture weights are renormalised on loading, which may move their last bit)
    np.testing.assert_allclose(back.log_probability(seqs), model.log_probability(seqs), rtol=1e-13)
    again = dbn.load(model.to_spec())
    np.testing.assert_allclose(again.log_probability(seqs), model.log_probability(seqs), rtol=1e-13)


def test_dbn_spec_errors_quote_the_node():
    spec = _hmm_spec(dof=-2)
    with pytest.raises(SpecError, match="must be a finite number > 0") as err:
        dbn.load(spec)
    assert err.value.path == "nodes.Y.dof"


# ---------------------------------------------------------------------- the HHMM spec
def _hhmm_spec(**obs):
    from test_hhmm import random_spec

    spec = random_spec(2, np.random.default_rng(8), "gaussian", finish=True)
    spec["observations"]["Y"].update(obs)
    return spec


def test_hhmm_observation_declares_dof():
    """An observation node's ``dof`` reaches the compiled CPD (its density is scipy's
    multivariate t, per parent configuration) and the spec round trip; the engine
    equals forward-backward over the flat chain of the same emissions."""
    from test_hhmm import forward_backward, random_sequence

    model = from_spec(_hhmm_spec(dof=4))
    cpd = model.dbn.cpds["Y"]
    assert cpd.dof == 4.0
    assert model.to_spec()["observations"]["Y"]["dof"] == 4.0
    rng = np.random.default_rng(9)
    seq = random_sequence(model, 20, rng)
    y = np.column_stack([seq["y0"], seq["y1"]]).astype(float)
    y = y[~np.isnan(y).any(axis=1)]  # (missing components: tests/test_cpds.py)
    ref = np.stack(
        [
            stats.multivariate_t(m, S, df=4.0).logpdf(y)
            for m, S in zip(cpd.mean, cpd.cov, strict=True)
        ],
        axis=1,
    )
    np.testing.assert_allclose(cpd.log_likelihood(y), ref, rtol=1e-11)
    flat = model.to_flat_hmm()
    ll, post, _ = forward_backward(flat.start, flat.transition, flat.log_emission(seq))
    assert model.log_probability(seq) == pytest.approx(ll, abs=1e-9)
    np.testing.assert_allclose(
        model.predict_proba(seq)["L0"], flat.marginal(post, "L0", 2), atol=1e-9
    )
    assert from_spec(model.to_spec()).dbn.cpds["Y"].dof == 4.0


def test_hhmm_bad_dof_quotes_the_yaml_path():
    with pytest.raises(SpecError, match="finite number > 0") as err:
        from_spec(_hhmm_spec(dof=0), source="x.yaml")
    assert err.value.path == "observations.Y.dof"

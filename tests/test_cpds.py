"""The CPD contract, run over every registered CPD type (pomegranate-style).

Every case in ``CASES`` goes through the same checks: densities against an independent
reference (table look-ups, ``scipy.stats.multivariate_normal`` or, for the Student-t
option (``dof``), ``scipy.stats.multivariate_t`` on the observed sub-vector), factors, sampling frequencies, additive statistics, maximum likelihood,
EM with missing values, spec round trips, frozen CPDs and initialisation.  Type-specific
semantics (bad parameters, tabular fixed/tied rows, degenerate EM) follow.

Tolerances on random quantities are a few standard errors of the estimate at the sample
size used, with fixed seeds, so the tests are deterministic and not fragile.

Where the contract cannot hold for a type, the suite says so where it branches:

- ``hybrid`` (a classifier's posterior divided by the state prior) is a *scaled*
  likelihood, not a density: ``sample`` refuses with a ParameterError, so its values are
  drawn from the Gaussian mixture in the case's ``draw``; its statistics are gathered
  rows (``Rows``) that grow with the data, compared as canonical tables; its M-step fits
  a classifier, so the generative checks (parameters recovered, EM never decreasing the
  likelihood) are replaced by their discriminative counterparts (posteriors recovered)
  here and in tests/test_hybrid_cpd.py.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from dbn.cpds import (
    CPD,
    GMMCPD,
    DegenerateEMWarning,
    DeterministicCPD,
    GaussianCPD,
    HybridCPD,
    TabularCPD,
    add_stats,
    cpd_class,
    cpd_types,
)
from dbn.errors import ParameterError

COVARIANCES = ("full", "diag", "spherical", "tied")


# ---------------------------------------------------------------------- the cases
@dataclass(frozen=True)
class Case:
    """A CPD given as a spec: ``type``, ``data`` (the cpd mapping), parents and the
    node declaration, so that every test builds it the same way."""

    id: str
    type: str
    data: dict
    parents: tuple[str, ...] = ()
    parent_cards: tuple[int, ...] = ()
    node: dict = field(default_factory=dict)
    #: for a type that cannot sample (hybrid): a Gaussian mixture (means (P, D), shared
    #: covariance (D, D)) whose components, one per parent configuration, give the values
    draw: tuple | None = None

    def make(self, **overrides: Any) -> CPD:
        data = {**self.data, **overrides}
        return cpd_class(self.type).from_dict(
            data, "X", self.parents, self.parent_cards, **self.node
        )

    @property
    def n_configs(self) -> int:
        return int(np.prod(self.parent_cards)) if self.parent_cards else 1

    @property
    def discrete(self) -> bool:
        return self.type in ("tabular", "deterministic")


def _spd(rng: np.random.Generator, D: int) -> np.ndarray:
    A = rng.standard_normal((D, D))
    return A @ A.T / D + 0.5 * np.eye(D)


def _cov_spec(full: np.ndarray, covariance: str) -> np.ndarray:
    """Spec ``cov`` of a covariance type from full matrices (..., D, D)."""
    if covariance == "full":
        return full
    if covariance == "diag":
        return np.diagonal(full, axis1=-2, axis2=-1)
    if covariance == "spherical":
        return np.diagonal(full, axis1=-2, axis2=-1).mean(axis=-1)
    return full.reshape(-1, *full.shape[-2:])[0]


def _build_cases() -> list[Case]:
    rng = np.random.default_rng(7)
    cases = [
        Case("tabular-root", "tabular", {"table": [0.2, 0.5, 0.3]}, node={"card": 3}),
        Case(
            "tabular-parents",
            "tabular",
            {"table": rng.dirichlet(np.ones(3), size=6).tolist()},
            ("A", "B"),
            (2, 3),
            {"card": 3},
        ),
        Case(
            "deterministic",
            "deterministic",
            {"function": [0, 2, 1, 1, 0, 2]},
            ("A", "B"),
            (2, 3),
            {"card": 3},
        ),
    ]
    D = 3
    means = np.array([[0.0, 0.0, 0.0], [3.0, -1.0, 1.0], [-2.0, 2.0, 0.5]])
    fulls = np.stack([_spd(rng, D) for _ in range(3)])
    for cov in COVARIANCES:
        covs = np.broadcast_to(fulls[0], fulls.shape) if cov == "tied" else fulls
        cases.append(
            Case(
                f"gaussian-{cov}",
                "gaussian",
                {"mean": means.tolist(), "cov": _cov_spec(covs, cov).tolist()},
                ("Q",),
                (3,),
                {"dim": D, "covariance": cov},
            )
        )
    cases.append(
        Case(
            "gaussian-diag-root",
            "gaussian",
            {"mean": [1.0, -1.0], "cov": [0.5, 2.0]},
            node={"dim": 2, "covariance": "diag"},
        )
    )
    gmeans = np.array([[[-2.0, 0.0], [2.0, 1.0]], [[0.0, 3.0], [1.0, -3.0]]])
    gfull = np.stack([[_spd(rng, 2) for _ in range(2)] for _ in range(2)])
    weights = [[0.3, 0.7], [0.6, 0.4]]
    for cov in COVARIANCES:
        covs = np.broadcast_to(gfull[0, 0], gfull.shape) if cov == "tied" else gfull
        cases.append(
            Case(
                f"gmm-{cov}",
                "gmm",
                {"weights": weights, "mean": gmeans.tolist(), "cov": _cov_spec(covs, cov).tolist()},
                ("Q",),
                (2,),
                {"dim": 2, "components": 2, "covariance": cov},
            )
        )
    cases.append(
        Case(
            "gmm-full-root",
            "gmm",
            {
                "weights": [0.5, 0.2, 0.3],
                "mean": [[0.0], [4.0], [-3.0]],
                "cov": [[[1.0]], [[0.5]], [[2.0]]],
            },
            node={"dim": 1, "components": 3, "covariance": "full"},
        )
    )
    # heavy tails (the ``dof`` option): every component a multivariate Student t; dof 8
    # keeps the fourth moments the sampling check's standard errors need finite
    cases.append(
        Case(
            "gaussian-full-t",
            "gaussian",
            {"mean": means.tolist(), "cov": fulls.tolist(), "dof": 8.0},
            ("Q",),
            (3,),
            {"dim": D, "covariance": "full"},
        )
    )
    cases.append(
        Case(
            "gmm-diag-t",
            "gmm",
            {"weights": weights, "mean": gmeans.tolist(), "cov": _cov_spec(gfull, "diag").tolist()},
            ("Q",),
            (2,),
            {"dim": 2, "components": 2, "covariance": "diag", "dof": 8.0},
        )
    )
    cases += _hybrid_cases(rng)
    return cases


def _hybrid_cases(rng: np.random.Generator) -> list[Case]:
    """Logistic regression whose posterior is exactly that of an equal-covariance
    Gaussian mixture with uniform weights (linear discriminant analysis), so its scaled
    likelihood is log N(x; mu_q, S) - log p(x); and a small MLP with random weights."""
    D = 3
    means = np.array([[0.0, 0.0, 0.0], [2.0, -1.0, 1.0], [-1.5, 1.5, 0.5]])
    S = _spd(rng, D)
    Si = np.linalg.inv(S)
    W_x, b_x = Si @ means.T, -0.5 * np.einsum("pd,de,pe->p", means, Si, means)
    m, sc = np.array([0.5, -0.2, 0.3]), np.array([1.5, 0.8, 1.2])
    # logits = z W_z + b_z with z = (x - m) / sc
    W_z, b_z = sc[:, None] * W_x, b_x + m @ W_x
    linear = {
        "W": W_z.tolist(),
        "b": b_z.tolist(),
        "mean": m.tolist(),
        "scale": sc.tolist(),
        "state_prior": [1 / 3] * 3,
    }
    H = 4
    mlp = {
        "W": rng.standard_normal((H, 4)).tolist(),
        "b": rng.standard_normal(4).tolist(),
        "mean": [0.1, -0.1],
        "scale": [1.0, 2.0],
        "state_prior": rng.dirichlet(np.ones(4) * 5).tolist(),
        "W_hidden": rng.standard_normal((2, H)).tolist(),
        "b_hidden": rng.standard_normal(H).tolist(),
        "hidden": H,
    }
    mlp_means = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 2.0], [0.0, -2.0]])
    return [
        Case("hybrid-linear", "hybrid", linear, ("Q",), (3,), {"dim": D}, (means, S)),
        Case(
            "hybrid-mlp",
            "hybrid",
            mlp,
            ("A", "B"),
            (2, 2),
            {"dim": 2, "hidden": H},
            (mlp_means, np.eye(2)),
        ),
    ]


CASES = _build_cases()
CONTINUOUS = [c for c in CASES if not c.discrete]
LEARNABLE = [c for c in CASES if c.type != "deterministic"]
#: the generative types: EM on them is maximum likelihood and they can sample
GENERATIVE = [c for c in LEARNABLE if c.type != "hybrid"]


def _ids(cases):
    return [c.id for c in cases]


@pytest.fixture(params=CASES, ids=_ids(CASES))
def case(request) -> Case:
    return request.param


# ---------------------------------------------------------------------- independent references
def _dof(case: Case) -> float | None:
    """The Student t's degrees of freedom of a case (None: Gaussian)."""
    return case.data.get("dof", case.node.get("dof"))


def _mixture(case: Case) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """weights (P, M), means (P, M, D), full covariances (P, M, D, D) from the spec data
    (without using the CPD classes); for a Student t the scale matrices."""
    d = case.data
    P, D = case.n_configs, case.node["dim"]
    cov_type = case.node["covariance"]
    if case.type == "gaussian":
        w = np.ones((P, 1))
        mu = np.asarray(d["mean"], dtype=float).reshape(P, 1, D)
    else:
        w = np.asarray(d["weights"], dtype=float).reshape(P, -1)
        mu = np.asarray(d["mean"], dtype=float).reshape(P, w.shape[1], D)
    M = w.shape[1]
    cov = np.asarray(d["cov"], dtype=float)
    if cov_type == "full":
        full = cov.reshape(P, M, D, D)
    elif cov_type == "diag":
        full = cov.reshape(P, M, D)[..., None] * np.eye(D)
    elif cov_type == "spherical":
        full = cov.reshape(P, M)[..., None, None] * np.eye(D)
    else:
        full = np.broadcast_to(cov.reshape(D, D), (P, M, D, D))
    return w, mu, full


def _reference_log_likelihood(case: Case, values: np.ndarray) -> np.ndarray:
    """(N, P) by table look-up or scipy on each row's observed sub-vector."""
    P = case.n_configs
    out = np.zeros((len(values), P))
    if case.discrete:
        if case.type == "deterministic":
            f = np.asarray(case.data["function"])
            table = np.eye(case.node["card"])[f]
        else:
            table = np.asarray(case.data["table"], dtype=float).reshape(P, -1)
        with np.errstate(divide="ignore"):
            for n, v in enumerate(values):
                out[n] = 0.0 if v < 0 else np.log(table[:, v])
        return out
    if case.type == "hybrid":
        return _hybrid_reference(case, values)
    w, mu, full = _mixture(case)
    for n, x in enumerate(values):
        o = ~np.isnan(x)
        if not o.any():
            continue
        for p in range(P):
            if _dof(case) is None:
                dists = [
                    stats.multivariate_normal(mu[p, m][o], full[p, m][np.ix_(o, o)])
                    for m in range(w.shape[1])
                ]
            else:
                dists = [
                    stats.multivariate_t(mu[p, m][o], full[p, m][np.ix_(o, o)], df=_dof(case))
                    for m in range(w.shape[1])
                ]
            comp = [d.logpdf(x[o]) for d in dists]
            out[n, p] = logsumexp(np.asarray(comp) + np.log(w[p]))
    return out


def _hybrid_reference(case: Case, values: np.ndarray) -> np.ndarray:
    """log softmax(logits) - log prior from the spec data, missing components imputed by
    the standardisation's mean, wholly missing rows 0."""
    d = case.data
    z = (values - np.asarray(d["mean"])) / np.asarray(d["scale"])
    z = np.nan_to_num(z, nan=0.0)
    if "W_hidden" in d:
        z = np.tanh(z @ np.asarray(d["W_hidden"]) + np.asarray(d["b_hidden"]))
    logits = z @ np.asarray(d["W"]) + np.asarray(d["b"])
    out = logits - logsumexp(logits, axis=1, keepdims=True) - np.log(d["state_prior"])
    out[np.isnan(values).all(axis=1)] = 0.0
    return out


def _draw(case: Case, cpd: CPD, rng, n: int, missing: float = 0.0):
    """Parent configurations (n,) and child values with a fraction of missing entries."""
    config = rng.integers(case.n_configs, size=n)
    if case.draw is not None:  # a scaled likelihood cannot be sampled from
        means, cov = case.draw
        values = means[config] + rng.multivariate_normal(np.zeros(len(cov)), cov, size=n)
    else:
        values = cpd.sample(config, rng)
    if missing:
        if case.discrete:
            values = np.where(rng.random(n) < missing, -1, values)
        else:
            values = np.where(rng.random(values.shape) < missing, np.nan, values)
    return config, values


def _one_hot(config: np.ndarray, P: int) -> np.ndarray:
    return np.eye(P)[config]


def _loglik(cpd: CPD, config, values) -> float:
    return float(cpd.log_probability(values, config).sum())


# ---------------------------------------------------------------------- registry
def test_every_registered_type_is_covered():
    assert {c.type for c in CASES} == set(cpd_types())
    for c in CASES:
        assert cpd_class(c.type).type_name == c.type


# ---------------------------------------------------------------------- inference
def test_log_likelihood_matches_reference(case):
    cpd = case.make()
    rng = np.random.default_rng(1)
    _, values = _draw(case, cpd, rng, 60, missing=0.3)
    ll = cpd.log_likelihood(values)
    assert ll.shape == (60, case.n_configs)
    np.testing.assert_allclose(ll, _reference_log_likelihood(case, values), rtol=1e-10, atol=1e-10)


def test_wholly_missing_rows_give_zero(case):
    cpd = case.make()
    if case.discrete:
        values = np.array([-1, 0, -1])
    else:
        values = np.full((3, case.node["dim"]), np.nan)
        values[1] = 0.0
    ll = cpd.log_likelihood(values)
    assert np.all(ll[[0, 2]] == 0.0)
    assert np.all(ll[1] != 0.0) or case.discrete


def test_an_empty_batch_is_fine(case):
    cpd = case.make()
    values = np.zeros(0, dtype=int) if case.discrete else np.zeros((0, case.node["dim"]))
    assert cpd.log_likelihood(values).shape == (0, case.n_configs)
    s = cpd.accumulate(cpd.init_stats(), np.zeros((0, case.n_configs)), values)
    for key, zero in cpd.init_stats().items():
        np.testing.assert_array_equal(s[key], zero)


def test_factor_matches_log_likelihood(case):
    cpd = case.make()
    _, values = _draw(case, cpd, np.random.default_rng(2), 25, missing=0.2)
    f = cpd.factor(values)
    assert f.variables == case.parents and f.batch_shape == (25,)
    expected = cpd.log_likelihood(values).reshape((25,) + case.parent_cards)
    np.testing.assert_allclose(f.log_values(), expected, rtol=1e-12, atol=1e-12)
    if case.discrete:
        table = cpd.factor()
        assert table.variables == case.parents + ("X",)
        np.testing.assert_allclose(
            table.to_array().reshape(case.n_configs, -1), cpd.table, atol=1e-15
        )
    else:
        with pytest.raises(ParameterError):
            cpd.factor()


def test_log_probability_picks_the_parent_configuration(case):
    cpd = case.make()
    config, values = _draw(case, cpd, np.random.default_rng(3), 40)
    ll = cpd.log_likelihood(values)
    np.testing.assert_array_equal(cpd.log_probability(values, config), ll[np.arange(40), config])


def test_sample_frequencies(case):
    """Discrete: chi-square goodness of fit per parent configuration; continuous: the
    sample mean and covariance within 5 standard errors of the mixture's moments."""
    cpd = case.make()
    rng = np.random.default_rng(4)
    if case.type == "hybrid":  # the contract does not hold: nothing to sample from
        with pytest.raises(ParameterError, match="no distribution to sample from"):
            cpd.sample(np.zeros(3, dtype=int), rng)
        return
    n = 20_000
    for p in range(case.n_configs):
        x = cpd.sample(np.full(n, p), rng)
        if case.discrete:
            assert x.shape == (n,) and x.dtype.kind in "iu"
            probs = cpd.table[p]
            counts = np.bincount(x, minlength=cpd.card)
            assert np.all(counts[probs == 0] == 0)
            if (probs > 0).sum() > 1:
                res = stats.chisquare(counts[probs > 0], n * probs[probs > 0])
                assert res.pvalue > 1e-4, (p, counts, probs)
            continue
        w, mu, full = _mixture(case)
        if _dof(case) is not None:  # the t's covariance is nu / (nu - 2) times its scale
            full = full * _dof(case) / (_dof(case) - 2.0)
        mean = np.einsum("m,md->d", w[p], mu[p])
        second = np.einsum("m,mde->de", w[p], full[p] + mu[p][:, :, None] * mu[p][:, None, :])
        cov = second - np.outer(mean, mean)
        assert x.shape == (n, case.node["dim"])
        se_mean = np.sqrt(np.diag(cov) / n)
        np.testing.assert_array_less(np.abs(x.mean(0) - mean), 5 * se_mean)
        xc = x - x.mean(0)
        products = xc[:, :, None] * xc[:, None, :]
        se_cov = products.std(axis=0) / np.sqrt(n)
        np.testing.assert_array_less(np.abs(products.mean(0) - cov), 5 * se_cov + 1e-12)


def test_sample_is_reproducible(case):
    cpd = case.make()
    config = np.arange(10) % case.n_configs
    if case.type == "hybrid":  # refuses to sample (test_sample_frequencies)
        return
    a = cpd.sample(config, np.random.default_rng(5))
    b = cpd.sample(config, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------- statistics
def _batch(case: Case, seed: int, n: int, missing: float):
    """The case's CPD, a generator, n values with missing entries, and a random
    posterior over the parent configurations (n, P)."""
    cpd = case.make()
    rng = np.random.default_rng(seed)
    _, values = _draw(case, cpd, rng, n, missing=missing)
    return cpd, rng, values, rng.dirichlet(np.ones(case.n_configs), size=n)


def test_accumulate_in_chunks_equals_at_once(case):
    cpd, rng, values, q = _batch(case, 6, 300, 0.3)
    weight = rng.uniform(0.5, 2.0, size=300)
    whole = cpd.accumulate(cpd.init_stats(), q, values, weight)
    parts = cpd.init_stats()
    for chunk in np.array_split(np.arange(300), 7):
        parts = add_stats(
            parts, cpd.accumulate(cpd.init_stats(), q[chunk], values[chunk], weight[chunk])
        )
    assert set(whole) == set(cpd.init_stats())
    for key in whole:
        if case.type != "hybrid":  # gathered rows (Rows) grow with the data
            assert whole[key].shape == cpd.init_stats()[key].shape
        np.testing.assert_allclose(parts[key], whole[key], rtol=1e-10, atol=1e-10)


def test_integer_weights_equal_repeated_rows(case):
    cpd, rng, values, q = _batch(case, 8, 50, 0.2)
    reps = rng.integers(0, 4, size=50)
    weighted = cpd.accumulate(cpd.init_stats(), q, values, reps)
    repeated = cpd.accumulate(cpd.init_stats(), np.repeat(q, reps, 0), np.repeat(values, reps, 0))
    scalar = cpd.accumulate(cpd.init_stats(), q, values, 2.0)
    doubled = cpd.accumulate(cpd.init_stats(), np.vstack([q, q]), np.concatenate([values, values]))
    for key in weighted:
        np.testing.assert_allclose(weighted[key], repeated[key], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(scalar[key], doubled[key], rtol=1e-10, atol=1e-10)


def test_accumulate_does_not_mutate_its_input(case):
    cpd = case.make()
    config, values = _draw(case, cpd, np.random.default_rng(9), 20)
    start = cpd.init_stats()
    before = {k: v.copy() for k, v in start.items()}
    cpd.accumulate(start, _one_hot(config, case.n_configs), values)
    for key in start:
        np.testing.assert_array_equal(start[key], before[key])


# ---------------------------------------------------------------------- learning
def _params(cpd: CPD) -> dict[str, np.ndarray]:
    """Comparable parameters: tables, or weights / means / full covariance matrices."""
    if cpd.discrete:
        return {"table": cpd.table}
    if isinstance(cpd, HybridCPD):
        return cpd.arrays()
    out = {"mean": cpd.mean, "cov": cpd.covariance_matrices()}
    if isinstance(cpd, GMMCPD):
        out["weights"] = cpd.weights
    return out


@pytest.mark.parametrize("case", GENERATIVE, ids=_ids(GENERATIVE))
def test_maximize_recovers_parameters_from_a_large_sample(case):
    """One M-step from the truth on n = 40,000 rows: estimates within 6 standard errors
    of the truth (se of a mean: sqrt(var / n_eff); of a covariance: sqrt(2 / n_eff) var;
    of a probability: sqrt(p (1 - p) / n_eff), n_eff the rows per parameter)."""
    truth = case.make()
    rng = np.random.default_rng(10)
    n = 40_000
    config, values = _draw(case, truth, rng, n)
    stats_ = truth.accumulate(truth.init_stats(), _one_hot(config, case.n_configs), values)
    fitted = truth.maximize(stats_)
    assert fitted is not truth
    n_eff = n / case.n_configs
    if not case.discrete:
        n_eff *= np.min(_mixture(case)[0])
    for key, true in _params(truth).items():
        got = _params(fitted)[key]
        if key == "table" or key == "weights":
            se = np.sqrt(true * (1 - true) / n_eff)
        else:
            scale = np.max(np.diagonal(_params(truth)["cov"], axis1=-2, axis2=-1))
            se = np.sqrt(scale / n_eff) if key == "mean" else np.sqrt(2 / n_eff) * scale
        np.testing.assert_array_less(np.abs(got - true), 6 * se + 1e-12)


@pytest.mark.parametrize("cov", COVARIANCES)
def test_gaussian_maximize_is_the_weighted_ml_estimate(cov):
    """Exact reference: numpy's weighted means and biased covariances per parent
    configuration (pooled for tied, diagonal for diag, mean variance for spherical);
    with cov_prior_weight 0.01 exactly Sigma_ML + 0.01 I (BNT's default)."""
    rng = np.random.default_rng(11)
    P, D, n = 3, 3, 500
    cpd = GaussianCPD(
        "X",
        np.zeros((P, D)),
        _cov_spec(np.broadcast_to(np.eye(D), (P, D, D)), cov),
        ["Q"],
        [P],
        covariance=cov,
    )
    x = rng.standard_normal((n, D)) @ rng.standard_normal((D, D)) + rng.standard_normal(D)
    q = rng.dirichlet(np.ones(P), size=n)
    w = rng.uniform(0.1, 1.0, size=n)
    s = cpd.accumulate(cpd.init_stats(), q, x, w)
    r = q * w[:, None]
    means = np.stack([np.average(x, axis=0, weights=r[:, p]) for p in range(P)])
    covs = np.stack([np.cov(x.T, aweights=r[:, p], bias=True) for p in range(P)])
    if cov == "diag":
        covs = np.diagonal(covs, axis1=1, axis2=2)[..., None] * np.eye(D)
    elif cov == "spherical":
        covs = np.diagonal(covs, axis1=1, axis2=2).mean(1)[:, None, None] * np.eye(D)
    elif cov == "tied":
        covs = np.broadcast_to(np.einsum("p,pde->de", r.sum(0), covs) / r.sum(), (P, D, D))
    fitted = cpd.maximize(s)
    np.testing.assert_allclose(fitted.mean, means, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fitted.covariance_matrices(), covs, rtol=1e-9, atol=1e-12)
    bnt = cpd.maximize(s, prior={"cov_prior_weight": 0.01})
    np.testing.assert_allclose(
        bnt.covariance_matrices(), covs + 0.01 * np.eye(D), rtol=1e-9, atol=1e-12
    )


@pytest.mark.parametrize("cov", COVARIANCES)
def test_gmm_m_step_matches_scipy_responsibilities(cov):
    """One EM step against responsibilities computed with scipy densities (Bishop PRML
    eq. 9.23-9.27)."""
    case = next(c for c in CASES if c.id == f"gmm-{cov}")
    cpd = case.make()
    rng = np.random.default_rng(12)
    config, x = _draw(case, cpd, rng, 400)
    w, mu, full = _mixture(case)
    dens = np.stack(
        [
            [stats.multivariate_normal(mu[p, m], full[p, m]).pdf(x) for m in range(2)]
            for p in range(2)
        ]
    )  # (P, M, N)
    q = _one_hot(config, 2)
    resp = q.T[:, None, :] * w[:, :, None] * dens / (w[:, :, None] * dens).sum(1, keepdims=True)
    nk = resp.sum(2)
    means = np.einsum("pmn,nd->pmd", resp, x) / nk[..., None]
    diff = x[None, None] - means[:, :, None]
    covs = np.einsum("pmn,pmnd,pmne->pmde", resp, diff, diff) / nk[..., None, None]
    if cov == "diag":
        covs = np.diagonal(covs, axis1=2, axis2=3)[..., None] * np.eye(2)
    elif cov == "spherical":
        covs = np.diagonal(covs, axis1=2, axis2=3).mean(-1)[..., None, None] * np.eye(2)
    elif cov == "tied":
        covs = np.broadcast_to(np.einsum("pm,pmde->de", nk, covs) / nk.sum(), covs.shape)
    fitted = cpd.maximize(cpd.accumulate(cpd.init_stats(), q, x))
    np.testing.assert_allclose(fitted.weights, nk / nk.sum(1, keepdims=True), rtol=1e-9)
    np.testing.assert_allclose(fitted.mean, means, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fitted.covariance_matrices(), covs, rtol=1e-8, atol=1e-12)


def _em(cpd: CPD, config, values, n_iter: int, P: int) -> tuple[CPD, list[float]]:
    q = _one_hot(config, P)
    history = []
    for _ in range(n_iter):
        history.append(_loglik(cpd, config, values))
        cpd = cpd.maximize(cpd.accumulate(cpd.init_stats(), q, values))
    history.append(_loglik(cpd, config, values))
    return cpd, history


@pytest.mark.parametrize("case", GENERATIVE, ids=_ids(GENERATIVE))
def test_em_with_missing_values_never_decreases_the_likelihood(case):
    # not hybrid: its M-step maximises a conditional likelihood (CPD.em_monotone False)
    """30% of the components missing, parents known: EM from a data-driven start must
    climb the observed-data likelihood (the exact E-step; an approximate one need not)."""
    truth = case.make()
    rng = np.random.default_rng(13)
    config, values = _draw(case, truth, rng, 600, missing=0.3)
    start = type(truth).initialize("X", case.parents, case.parent_cards, rng, values, **case.node)
    _, history = _em(start, config, values, 15, case.n_configs)
    steps = np.diff(history)
    assert np.all(steps >= -1e-9 * np.abs(history[:-1])), history
    assert history[-1] > history[0] or case.discrete


@pytest.mark.parametrize("cov", COVARIANCES)
def test_em_with_missing_values_reaches_the_observed_data_mle(cov):
    """At EM's fixed point the observed-data likelihood (scipy, on each row's observed
    sub-vector) is a local maximum: small perturbations of the mean or the covariance
    scale only lower it.  This checks the E-step against the density it should climb."""
    rng = np.random.default_rng(14)
    D, n = 3, 300
    truth = _spd(rng, D)
    x = rng.multivariate_normal([1.0, -1.0, 0.5], truth, size=n)
    x[rng.random(x.shape) < 0.3] = np.nan
    start_cov = _cov_spec(np.eye(D)[None], cov)
    cpd = GaussianCPD("X", [0.0] * D, start_cov, covariance=cov)
    cpd, history = _em(cpd, np.zeros(n, dtype=int), x, 300, 1)
    assert np.all(np.diff(history) >= -1e-9)

    def observed_ll(mean, full):
        total = 0.0
        for row in x:
            o = ~np.isnan(row)
            if o.any():
                total += stats.multivariate_normal(mean[o], full[np.ix_(o, o)]).logpdf(row[o])
        return total

    mean, full = cpd.mean[0], cpd.covariance_matrices()[0]
    best = observed_ll(mean, full)
    assert best == pytest.approx(history[-1], rel=1e-10)
    for d in range(D):
        for h in (-1e-3, 1e-3):
            assert observed_ll(mean + h * np.eye(D)[d], full) < best
    for h in (0.99, 1.01):
        assert observed_ll(mean, h * full) < best


@pytest.mark.parametrize("cov", COVARIANCES)
def test_gmm_em_recovers_a_two_component_mixture(cov):
    """EM from a perturbed start (means shifted, weights swapped towards uniform,
    covariances inflated) on 6,000 rows recovers the generating mixture."""
    weights = np.array([0.35, 0.65])
    means = np.array([[-2.0, 1.0], [2.5, -1.0]])
    full = np.array([[[1.0, 0.3], [0.3, 0.6]], [[0.5, -0.2], [-0.2, 0.8]]])
    if cov == "tied":
        full = np.broadcast_to(full[0], full.shape)
    truth = GMMCPD("X", weights, means, _cov_spec(full, cov), covariance=cov)
    rng = np.random.default_rng(15)
    n = 6000
    x = truth.sample(np.zeros(n, dtype=int), rng)
    start = GMMCPD(
        "X",
        [0.5, 0.5],
        means + [[0.8, -0.6], [-0.7, 0.9]],
        _cov_spec(2.0 * full, cov),
        covariance=cov,
    )
    fitted, history = _em(start, np.zeros(n, dtype=int), x, 60, 1)
    assert np.all(np.diff(history) >= -1e-9 * abs(history[0]))
    # standard errors at n_eff = 0.35 * 6000 = 2100: ~0.02 for means, ~0.03 for covariances
    np.testing.assert_allclose(fitted.weights[0], weights, atol=0.03)
    np.testing.assert_allclose(fitted.mean[0], means, atol=0.1)
    np.testing.assert_allclose(
        fitted.covariance_matrices()[0], truth.covariance_matrices()[0], atol=0.15
    )


# ---------------------------------------------------------------------- data
def test_to_dict_from_dict_round_trip_through_json(case):
    if case.type == "hybrid":
        cpd = case.make(l2=0.5)  # its regularisation is l2, not a covariance prior
    elif case.type == "deterministic":
        cpd = case.make()
    else:
        cpd = case.make(prior=_a_prior(case))
    data = json.loads(json.dumps(cpd.to_dict()))
    again = cpd_class(case.type).from_dict(data, "X", case.parents, case.parent_cards, **case.node)
    assert again.to_dict() == cpd.to_dict()
    for key, value in _params(cpd).items():
        np.testing.assert_array_equal(_params(again)[key], value)
    _, values = _draw(case, cpd, np.random.default_rng(16), 20, missing=0.2)
    np.testing.assert_array_equal(again.log_likelihood(values), cpd.log_likelihood(values))
    assert all(np.asarray(v).dtype.kind in "biuf" for v in cpd.arrays().values())


def _a_prior(case: Case):
    if case.type == "tabular":
        return 1.0
    if case.type == "gmm":
        return {"cov_prior_weight": 0.01, "weight_prior": 1.0}
    return {"cov_prior_weight": 0.01}


def test_frozen_cpd_is_unchanged_by_maximize(case):
    cpd = case.make(frozen=True)
    assert cpd.frozen
    config, values = _draw(case, cpd, np.random.default_rng(17), 200)
    s = cpd.accumulate(cpd.init_stats(), _one_hot(config, case.n_configs), values)
    assert cpd.maximize(s) is cpd
    if case.type != "deterministic":
        assert cpd.to_dict()["frozen"] is True
        assert not case.make().frozen


@pytest.mark.parametrize("case", LEARNABLE, ids=_ids(LEARNABLE))
def test_initialize_is_reproducible_and_valid(case):
    cls = cpd_class(case.type)
    truth = case.make()
    _, values = _draw(case, truth, np.random.default_rng(18), 300, missing=0.2)
    for data in (values, None):
        a = cls.initialize(
            "X", case.parents, case.parent_cards, np.random.default_rng(3), data, **case.node
        )
        b = cls.initialize(
            "X", case.parents, case.parent_cards, np.random.default_rng(3), data, **case.node
        )
        assert a.to_dict() == b.to_dict()
        assert a.parents == case.parents and a.n_parent_configs == case.n_configs
        ll = a.log_likelihood(values)
        assert np.all(np.isfinite(ll))
        if case.type == "hybrid":
            assert a.dim == case.node["dim"] and a.hidden == case.node.get("hidden", 0)
            # different configurations start apart, so EM can break the symmetry
            assert not np.allclose(ll[:, 0], ll[:, 1])
        elif not case.discrete:
            assert a.dim == case.node["dim"] and a.covariance == case.node["covariance"]
            # different configurations start apart, so EM can break the symmetry
            if case.n_configs > 1:
                assert not np.allclose(a.mean[0], a.mean[1])


def test_initialize_a_deterministic_cpd_needs_its_function():
    with pytest.raises(ParameterError, match="function"):
        DeterministicCPD.initialize("X", ["A"], [2], np.random.default_rng(0), card=3)


def test_initialize_starts_from_the_data_spread():
    rng = np.random.default_rng(19)
    x = rng.normal(100.0, 5.0, size=(2000, 2))
    x[rng.random(x.shape) < 0.3] = np.nan
    g = GaussianCPD.initialize("X", ["Q"], [4], rng, x, dim=2, covariance="full")
    assert np.all(np.abs(g.mean - 100.0) < 25.0)
    np.testing.assert_allclose(g.covariance_matrices()[0], 25.0 * np.eye(2), atol=3.0)
    m = GMMCPD.initialize("X", [], [], rng, x, dim=2, components=3, covariance="diag")
    assert m.weights.shape == (1, 3) and m.cov.shape == (1, 3, 2)


# ---------------------------------------------------------------------- bad parameters
def _g(kind="full", **kw):
    args = {
        "child": "X",
        "mean": [[0.0, 0.0], [1.0, 1.0]],
        "cov": np.stack([np.eye(2)] * 2),
        "parents": ["Q"],
        "parent_cards": [2],
        "covariance": kind,
    }
    args.update(kw)
    return lambda: GaussianCPD(**args)


def _m(kind="full", **kw):
    args = {
        "child": "X",
        "weights": [[0.5, 0.5]],
        "mean": [[[0.0, 0.0], [1.0, 1.0]]],
        "cov": [[np.eye(2), np.eye(2)]],
        "covariance": kind,
    }
    args.update(kw)
    return lambda: GMMCPD(**args)


BAD = [
    (
        "tabular-shape",
        lambda: TabularCPD("X", [[0.5, 0.5]], ["A"], [2]),
        r"table of 'X' has shape \(1, 2\), expected \(2, card\)",
    ),
    (
        "tabular-rows",
        lambda: TabularCPD("X", [[0.5, 0.6], [0.5, 0.5]], ["A"], [2]),
        r"table of 'X': rows must sum to 1 \(row 0 sums to 1.1",
    ),
    (
        "tabular-negative",
        lambda: TabularCPD("X", [1.5, -0.5]),
        r"table of 'X': entry \[0, 1\] = -0.5",
    ),
    (
        "tabular-tie",
        lambda: TabularCPD("X", [[0.5, 0.5], [0.2, 0.8]], ["A"], [2], tie=[0, 0]),
        r"tie of 'X': row 1 is tied to row 0",
    ),
    (
        "deterministic-state",
        lambda: DeterministicCPD("X", [0, 3], 3, ["A"], [2]),
        r"function of 'X' names a state outside",
    ),
    (
        "deterministic-shape",
        lambda: DeterministicCPD("X", [0], 3, ["A"], [2]),
        r"function of 'X' must list 2",
    ),
    (
        "gaussian-mean-shape",
        _g(mean=[[0.0, 0.0]]),
        r"mean of 'X' has shape \(1, 2\), expected \(2, D\)",
    ),
    (
        "gaussian-cov-shape",
        _g(cov=np.stack([np.eye(3)] * 2)),
        r"cov of 'X' has shape \(2, 3, 3\), expected \(2, 2, 2\)",
    ),
    (
        "gaussian-not-pd",
        _g(cov=np.stack([np.eye(2), [[1.0, 2.0], [2.0, 1.0]]])),
        r"covariance of 'X' for parent configuration 1 is not positive definite",
    ),
    (
        "gaussian-not-symmetric",
        _g(cov=np.stack([np.eye(2), [[1.0, 0.5], [0.0, 1.0]]])),
        r"covariance of 'X' for parent configuration 1 is not symmetric",
    ),
    (
        "gaussian-full-negative-variance",
        _g(cov=np.stack([np.eye(2), -np.eye(2)])),
        r"cov of 'X' has a negative variance -1 for parent configuration 1",
    ),
    (
        "gaussian-diag-negative",
        _g("diag", cov=[[1.0, 1.0], [1.0, -2.0]]),
        r"negative variance -2 for parent configuration 1, dimension 1",
    ),
    (
        "gaussian-diag-zero",
        _g("diag", cov=[[1.0, 0.0], [1.0, 1.0]]),
        r"zero variance 0 for parent configuration 0",
    ),
    (
        "gaussian-diag-offdiagonal",
        _g("diag", cov=np.stack([np.eye(2), [[1.0, 0.1], [0.1, 1.0]]])),
        r"cov of 'X' for parent configuration 1 must be diagonal",
    ),
    (
        "gaussian-spherical-negative",
        _g("spherical", cov=[1.0, -1.0]),
        r"negative variance -1 for parent configuration 1",
    ),
    (
        "gaussian-spherical-shape",
        _g("spherical", cov=[1.0, 1.0, 1.0]),
        r"cov of 'X' has shape \(3,\), expected \(2,\) variances",
    ),
    (
        "gaussian-tied-different",
        _g("tied", cov=np.stack([np.eye(2), 2 * np.eye(2)])),
        r"with covariance 'tied' every matrix must be the same",
    ),
    (
        "gaussian-tied-not-pd",
        _g("tied", cov=[[1.0, 2.0], [2.0, 1.0]]),
        r"covariance of 'X' is not positive definite",
    ),
    ("gaussian-nan", _g(mean=[[0.0, np.nan], [1.0, 1.0]]), r"mean of 'X' has non-finite entries"),
    (
        "gaussian-type",
        _g("banana"),
        r"covariance of 'X' must be one of full, diag, spherical, tied \(got 'banana'\)",
    ),
    (
        "gaussian-prior",
        _g(prior={"cov_prior_wieght": 0.01}),
        r"prior of 'X': unknown key 'cov_prior_wieght'",
    ),
    (
        "gaussian-prior-negative",
        _g(prior={"cov_floor": -1.0}),
        r"prior of 'X': cov_floor must be finite and >= 0",
    ),
    (
        "gmm-weights-sum",
        _m(weights=[[0.5, 0.6]]),
        r"weights of 'X': rows must sum to 1 \(row 0 sums to 1.1",
    ),
    (
        "gmm-weights-negative",
        _m(weights=[[1.5, -0.5]]),
        r"weights of 'X': entry \[0, 1\] = -0.5 is negative",
    ),
    (
        "gmm-weights-shape",
        _m(weights=[[0.5, 0.5], [0.5, 0.5]]),
        r"weights of 'X' have shape \(2, 2\), expected \(1, M\)",
    ),
    (
        "gmm-mean-components",
        _m(mean=[[[0.0, 0.0]]]),
        r"mean of 'X' has shape \(1, 1, 2\), expected \(1, 2, D\)",
    ),
    (
        "gmm-not-pd",
        _m(cov=[[np.eye(2), [[1.0, 3.0], [3.0, 1.0]]]]),
        r"covariance of 'X' for component 1 is not positive definite",
    ),
    (
        "gmm-diag-negative",
        _m("diag", cov=[[[1.0, 1.0], [-1.0, 1.0]]]),
        r"negative variance -1 for component 1, dimension 0",
    ),
    (
        "gmm-spherical-shape",
        _m("spherical", cov=[[1.0, 1.0, 1.0]]),
        r"cov of 'X' has shape \(1, 3\), expected \(1, 2\) variances",
    ),
]


@pytest.mark.parametrize("make,message", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_parameters_raise_naming_the_parameter(make, message):
    with pytest.raises(ParameterError, match=message):
        make()


def test_from_dict_checks_the_node_declaration():
    data = {"mean": [[0.0, 0.0]], "cov": [np.eye(2).tolist()]}
    with pytest.raises(ParameterError, match="dimension 2 but the node declares dim: 3"):
        GaussianCPD.from_dict(data, "X", dim=3)
    with pytest.raises(ParameterError, match="the node declares 'diag' but its cpd says 'full'"):
        GaussianCPD.from_dict({**data, "covariance": "full"}, "X", covariance="diag")
    with pytest.raises(ParameterError, match="needs 'cov'"):
        GaussianCPD.from_dict({"mean": [0.0]}, "X")
    with pytest.raises(ParameterError, match="unknown key 'covarance'"):
        GaussianCPD.from_dict({**data, "covarance": "full"}, "X")
    gmm = {
        "weights": [0.5, 0.5],
        "mean": [[0.0], [1.0]],
        "cov": [1.0, 1.0],
        "covariance": "spherical",
    }
    with pytest.raises(ParameterError, match="2 components but the node declares components: 3"):
        GMMCPD.from_dict(gmm, "X", dim=1, components=3)
    assert GMMCPD.from_dict(gmm, "X", dim=1, components=2).n_components == 2


def test_equivalent_covariance_forms_are_accepted():
    """diag as diagonal matrices, spherical as scaled identities, tied as identical
    matrices, and flat lists without parents, all mean the same CPD."""
    x = np.random.default_rng(20).standard_normal((10, 2))
    eye = np.eye(2)
    pairs = [
        (
            GaussianCPD("X", [0.0, 1.0], [2.0, 3.0], covariance="diag"),
            GaussianCPD("X", [[0.0, 1.0]], [np.diag([2.0, 3.0])], covariance="diag"),
        ),
        (
            GaussianCPD("X", [0.0, 1.0], 2.0, covariance="spherical"),
            GaussianCPD("X", [0.0, 1.0], [2 * eye], covariance="spherical"),
        ),
        (
            GaussianCPD("X", [[0, 0], [1, 1]], eye, ["Q"], [2], covariance="tied"),
            GaussianCPD("X", [[0, 0], [1, 1]], [eye, eye], ["Q"], [2], covariance="tied"),
        ),
        (GaussianCPD("X", [0.0, 1.0], eye), GaussianCPD("X", [[0.0, 1.0]], [eye])),
        (
            GMMCPD("X", [0.4, 0.6], [[0.0, 0.0], [1.0, 1.0]], [1.0, 2.0], covariance="spherical"),
            GMMCPD(
                "X",
                [[0.4, 0.6]],
                [[[0.0, 0.0], [1.0, 1.0]]],
                [[eye, 2 * eye]],
                covariance="spherical",
            ),
        ),
    ]
    for a, b in pairs:
        np.testing.assert_array_equal(a.log_likelihood(x), b.log_likelihood(x))
        assert a.to_dict() == b.to_dict()


def test_parameters_are_read_only():
    g = GMMCPD("X", [0.4, 0.6], [[0.0], [1.0]], [[[1.0]], [[2.0]]])
    for arr in (g.weights, g.mean, g.cov):
        with pytest.raises(ValueError):
            arr[...] = 0.0


def test_bad_values_raise_evidence_errors():
    from dbn.errors import EvidenceError

    g = GaussianCPD("X", [0.0, 0.0], np.eye(2))
    with pytest.raises(
        EvidenceError, match=r"values of 'X' have shape \(4, 3\), expected \(N, 2\)"
    ):
        g.log_likelihood(np.zeros((4, 3)))
    with pytest.raises(EvidenceError, match="infinities"):
        g.log_likelihood([[0.0, np.inf]])
    with pytest.raises(EvidenceError, match=r"family marginal for 'X' has shape \(3, 2\)"):
        g.accumulate(g.init_stats(), np.ones((3, 2)), np.zeros((3, 2)))


# ---------------------------------------------------------------------- degenerate EM
def test_gaussian_config_without_data_keeps_its_parameters():
    cpd = GaussianCPD("X", [[0.0], [5.0], [9.0]], [[[1.0]], [[2.0]], [[3.0]]], ["Q"], [3])
    x = np.array([[0.1], [0.4], [5.2], [4.1]])
    q = _one_hot(np.array([0, 0, 1, 1]), 3)
    with pytest.warns(DegenerateEMWarning, match="no expected data for parent configuration 2"):
        fitted = cpd.maximize(cpd.accumulate(cpd.init_stats(), q, x))
    assert fitted.mean[2, 0] == 9.0 and fitted.cov[2, 0, 0] == 3.0
    assert fitted.mean[0, 0] == pytest.approx(0.25)


def test_empty_gmm_component_keeps_its_parameters():
    cpd = GMMCPD("X", [0.5, 0.5], [[0.0, 0.0], [1e3, 1e3]], [np.eye(2), np.eye(2)])
    x = np.random.default_rng(21).standard_normal((200, 2))
    with pytest.warns(DegenerateEMWarning, match="component 1"):
        fitted = cpd.maximize(cpd.accumulate(cpd.init_stats(), np.ones((200, 1)), x))
    np.testing.assert_array_equal(fitted.mean[0, 1], [1e3, 1e3])
    np.testing.assert_array_equal(fitted.cov[0, 1], np.eye(2))
    assert fitted.weights[0, 1] == 0.0
    assert np.all(np.isfinite(fitted.log_likelihood(x)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a component of weight 0 is reported once, not every step
        fitted.maximize(fitted.accumulate(fitted.init_stats(), np.ones((200, 1)), x))


@pytest.mark.parametrize("cov", COVARIANCES)
def test_singular_covariance_is_floored_not_a_crash(cov):
    """Identical rows (and a constant column) give a singular ML covariance: it is
    floored at cov_floor, reported, and the CPD stays usable."""
    cpd = GaussianCPD("X", [0.0, 0.0], _cov_spec(np.eye(2)[None], cov), covariance=cov)
    x = np.tile([[1.0, 2.0]], (50, 1))
    with pytest.warns(DegenerateEMWarning, match="cov_floor"):
        fitted = cpd.maximize(cpd.accumulate(cpd.init_stats(), np.ones((50, 1)), x))
    mats = fitted.covariance_matrices()
    assert np.all(np.isfinite(mats)) and np.linalg.eigvalsh(mats).min() >= 1e-6 * (1 - 1e-9)
    assert np.all(np.isfinite(fitted.log_likelihood(x)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a prior that regularises enough is silent
        cpd.maximize(
            cpd.accumulate(cpd.init_stats(), np.ones((50, 1)), x), {"cov_prior_weight": 0.01}
        )


def test_gmm_weight_prior_and_configuration_without_data():
    """A configuration without data keeps its weights (and says so); a Dirichlet
    weight_prior adds its pseudo-counts, so without data it gives the prior's mean."""
    covs = [[[[1.0]], [[1.0]]]] * 2
    cpd = GMMCPD("X", [[0.5, 0.5], [0.2, 0.8]], [[[0.0], [3.0]], [[0.0], [3.0]]], covs, ["Q"], [2])
    x = np.array([[0.0], [0.1], [-0.1], [0.2]])
    s = cpd.accumulate(cpd.init_stats(), _one_hot(np.zeros(4, dtype=int), 2), x)
    with pytest.warns(DegenerateEMWarning) as record:
        fitted = cpd.maximize(s)
    messages = " | ".join(str(w.message) for w in record)
    assert "parent configuration(s) [1]; kept their mixture weights" in messages
    assert "parent configuration 1, component 0; parent configuration 1, component 1" in messages
    np.testing.assert_allclose(fitted.weights[0], s["sum_w"][0] / 4)
    np.testing.assert_array_equal(fitted.weights[1], [0.2, 0.8])
    with pytest.warns(DegenerateEMWarning, match="kept the previous mean and covariance"):
        fitted = cpd.maximize(s, {"weight_prior": 1.0})  # its Gaussians still have no data
    np.testing.assert_allclose(fitted.weights[0], (s["sum_w"][0] + 1.0) / 6)
    np.testing.assert_allclose(fitted.weights[1], [0.5, 0.5])


# ---------------------------------------------------------------------- tabular semantics
def test_tabular_fixed_rows_and_entries_survive_maximize():
    table = [[0.9, 0.1, 0.0], [0.2, 0.3, 0.5], [0.1, 0.6, 0.3]]
    fixed = [[True, True, True], [False, False, False], [True, False, False]]
    cpd = TabularCPD("X", table, ["A"], [3], fixed=fixed)
    counts = {"counts": np.array([[1.0, 5.0, 4.0], [3.0, 1.0, 0.0], [7.0, 2.0, 6.0]])}
    fitted = cpd.maximize(counts)
    np.testing.assert_array_equal(fitted.table[0], table[0])
    np.testing.assert_allclose(fitted.table[1], [0.75, 0.25, 0.0])
    # row 2: entry 0 fixed at 0.1; the rest share 0.9 in proportion 2 : 6
    np.testing.assert_allclose(fitted.table[2], [0.1, 0.9 * 2 / 8, 0.9 * 6 / 8])


def test_tabular_tied_rows_are_pooled():
    cpd = TabularCPD("X", [[0.5, 0.5]] * 3, ["A"], [3], tie=[0, 1, 0])
    counts = {"counts": np.array([[3.0, 1.0], [1.0, 1.0], [1.0, 3.0]])}
    fitted = cpd.maximize(counts)
    np.testing.assert_allclose(fitted.table, [[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]])
    counts = {"counts": np.array([[3.0, 1.0], [1.0, 4.0], [5.0, 3.0]])}
    fitted = cpd.maximize(counts)
    np.testing.assert_allclose(fitted.table[[0, 2]], [[8 / 12, 4 / 12]] * 2)
    np.testing.assert_allclose(fitted.table[1], [0.2, 0.8])


def test_tabular_hidden_child_counts_come_from_the_family_marginal():
    cpd = TabularCPD("X", [[0.5, 0.5], [0.5, 0.5]], ["A"], [2])
    rng = np.random.default_rng(22)
    family = rng.dirichlet(np.ones(4), size=(5, 3)).reshape(5, 3, 2, 2)
    s = cpd.accumulate(cpd.init_stats(), family)
    np.testing.assert_allclose(s["counts"], family.reshape(-1, 2, 2).sum(0))
    s2 = cpd.accumulate(cpd.init_stats(), family, weight=np.full(15, 2.0))
    np.testing.assert_allclose(s2["counts"], 2 * s["counts"])


def test_tabular_missing_child_spreads_by_the_table():
    cpd = TabularCPD("X", [[0.2, 0.8], [0.6, 0.4]], ["A"], [2])
    s = cpd.accumulate(cpd.init_stats(), np.array([[1.0, 0.0], [0.5, 0.5]]), np.array([1, -1]))
    np.testing.assert_allclose(s["counts"], [[0.1, 1.4], [0.3, 0.2]])

"""Tests of dbn.factor.Factor against plain numpy on the same tables.

Every operation is checked against the obvious numpy expression (einsum products,
sums, maxima, indexing) on moderate values, then on extreme log-values where plain
arithmetic would underflow but the scaled representation must not.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.special import logsumexp

from dbn.factor import Factor

CARDS = {"A": 2, "B": 3, "C": 4, "D": 2}


def _table(rng, variables, batch=()):
    return rng.uniform(0.05, 1.0, size=tuple(batch) + tuple(CARDS[v] for v in variables))


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# ---------------------------------------------------------------------- construction
def test_from_values_and_from_log_agree(rng):
    t = _table(rng, "ABC")
    f = Factor.from_values(("A", "B", "C"), t)
    g = Factor.from_log(("A", "B", "C"), np.log(t))
    np.testing.assert_allclose(f.to_array(), t, rtol=1e-14)
    np.testing.assert_allclose(g.log_values(), np.log(t), rtol=1e-14)
    assert f.values.max() == 1.0  # scaled representation: peak 1, scale in log_scale
    assert f.cards == {"A": 2, "B": 3, "C": 4}
    assert f.log_total() == pytest.approx(np.log(t.sum()), rel=1e-14)


def test_zeros_are_minus_infinity_in_log_space():
    f = Factor.from_values(("A",), [0.0, 0.5])
    np.testing.assert_array_equal(f.log_values(), [-np.inf, np.log(0.5)])
    z = Factor.from_values(("A",), [0.0, 0.0])
    assert z.log_total() == -np.inf and np.all(z.values == 0)


def test_invalid_construction_raises():
    with pytest.raises(ValueError, match="non-negative"):
        Factor.from_values(("A",), [0.5, -0.1])
    with pytest.raises(ValueError, match="needs 2 dimensions"):
        Factor(("A", "B"), np.ones(3), 0.0)
    with pytest.raises(ValueError, match="repeat"):
        Factor(("A", "A"), np.ones((2, 2)), 0.0)
    with pytest.raises(ValueError, match="not a permutation"):
        Factor.from_values(("A", "B"), np.ones((2, 3))).transpose(("A", "C"))


# ---------------------------------------------------------------------- algebra vs numpy
def test_product_matches_einsum(rng):
    a, b, c = _table(rng, "AB"), _table(rng, "BC"), _table(rng, "CAD")
    fa, fb, fc = (Factor.from_values(tuple(v), t) for v, t in (("AB", a), ("BC", b), ("CAD", c)))
    prod = fa.product(fb, fc)
    assert prod.variables == ("A", "B", "C", "D")
    np.testing.assert_allclose(prod.to_array(), np.einsum("ab,bc,cad->abcd", a, b, c), rtol=1e-13)
    np.testing.assert_allclose((fa * fb).to_array(), np.einsum("ab,bc->abc", a, b), rtol=1e-13)


def test_product_with_disjoint_and_scalar_factors(rng):
    a, d = _table(rng, "A"), _table(rng, "D")
    outer = Factor.from_values(("A",), a) * Factor.from_values(("D",), d)
    np.testing.assert_allclose(outer.to_array(), np.outer(a, d), rtol=1e-14)
    scalar = Factor.from_log((), np.log(3.0))
    np.testing.assert_allclose((outer * scalar).to_array(), 3.0 * np.outer(a, d), rtol=1e-14)


@pytest.mark.parametrize("keep", [("A",), ("B", "C"), ("A", "C"), ()])
def test_sum_and_max_match_numpy(rng, keep):
    t = _table(rng, "ABC")
    f = Factor.from_values(("A", "B", "C"), t)
    axes = tuple(i for i, v in enumerate("ABC") if v not in keep)
    np.testing.assert_allclose(f.sum_to(keep).to_array(), t.sum(axis=axes), rtol=1e-13)
    np.testing.assert_allclose(f.max_to(keep).to_array(), t.max(axis=axes), rtol=1e-13)
    drop = [v for v in "ABC" if v not in keep]
    np.testing.assert_allclose(f.marginalize(drop).to_array(), t.sum(axis=axes), rtol=1e-13)
    assert f.sum_to(keep).variables == tuple(v for v in "ABC" if v in keep)


def test_reduce_matches_indexing(rng):
    t = _table(rng, "ABC")
    f = Factor.from_values(("A", "B", "C"), t)
    r = f.reduce({"B": 2, "D": 1})  # D is not in the factor: ignored
    assert r.variables == ("A", "C")
    np.testing.assert_allclose(r.to_array(), t[:, 2, :], rtol=1e-14)
    np.testing.assert_allclose(f.reduce({"A": 1, "C": 0}).to_array(), t[1, :, 0], rtol=1e-14)


def test_normalize_and_transpose(rng):
    t = _table(rng, "AB")
    f = Factor.from_values(("A", "B"), t)
    n = f.normalize()
    np.testing.assert_allclose(n.to_array(), t / t.sum(), rtol=1e-14)
    assert np.all(n.log_scale == 0.0)
    tr = f.transpose(("B", "A"))
    assert tr.variables == ("B", "A")
    np.testing.assert_allclose(tr.to_array(), t.T, rtol=1e-14)
    assert Factor.from_values(("A",), [0.0, 0.0]).normalize().log_total() == -np.inf


# ---------------------------------------------------------------------- batch axes
def test_batch_product_broadcasts_over_records(rng):
    """A factor with a batch axis of N records times one without, and two batched ones."""
    n = 5
    lik = _table(rng, "A", batch=(n,))
    prior = _table(rng, "AB")
    other = _table(rng, "B", batch=(n,))
    fl = Factor.from_values(("A",), lik, batch_ndim=1)
    fp = Factor.from_values(("A", "B"), prior)
    fo = Factor.from_values(("B",), other, batch_ndim=1)
    prod = fl * fp * fo
    assert prod.batch_shape == (n,) and prod.variables == ("A", "B")
    np.testing.assert_allclose(
        prod.to_array(), np.einsum("na,ab,nb->nab", lik, prior, other), rtol=1e-13
    )
    np.testing.assert_allclose(
        prod.sum_to(("B",)).to_array(), np.einsum("na,ab,nb->nb", lik, prior, other), rtol=1e-13
    )
    np.testing.assert_allclose(
        prod.log_total(), np.log(np.einsum("na,ab,nb->n", lik, prior, other)), rtol=1e-13
    )
    np.testing.assert_allclose(prod.normalize().to_array().sum(axis=(1, 2)), np.ones(n), rtol=1e-14)
    np.testing.assert_allclose(
        prod.reduce({"A": 1}).to_array(), prod.to_array()[:, 1, :], rtol=1e-14
    )


def test_batch_scales_are_per_record():
    """Records whose log-likelihoods differ by thousands keep their own scale."""
    logs = np.array([[0.0, -1.0], [-3000.0, -3001.0], [-np.inf, -np.inf]])
    f = Factor.from_log(("A",), logs, batch_ndim=1)
    np.testing.assert_allclose(f.log_values()[:2], logs[:2], rtol=1e-15)
    np.testing.assert_allclose(f.log_total()[:2], logsumexp(logs[:2], axis=1), rtol=1e-15)
    assert f.log_total()[2] == -np.inf
    np.testing.assert_allclose(f.normalize().to_array()[1], np.exp(logs[0] - logsumexp(logs[0])))


def test_two_batch_axes(rng):
    t = _table(rng, "AB", batch=(3, 4))
    f = Factor.from_values(("A", "B"), t, batch_ndim=2)
    assert f.batch_shape == (3, 4)
    np.testing.assert_allclose(f.max_to(("B",)).to_array(), t.max(axis=2), rtol=1e-14)
    np.testing.assert_allclose(f.log_total(), np.log(t.sum(axis=(2, 3))), rtol=1e-14)


# ---------------------------------------------------------------------- immutability
def test_factors_are_immutable(rng):
    t = _table(rng, "AB")
    original = t.copy()
    f = Factor.from_values(("A", "B"), t)
    with pytest.raises(ValueError):
        f.values[0, 0] = 5.0
    with pytest.raises(ValueError):
        f.log_scale[...] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.variables = ("B", "A")
    before = f.values.copy()
    g = Factor.from_values(("B", "C"), _table(rng, "BC"))
    for result in (
        f * g,
        f.sum_to(("A",)),
        f.max_to(("B",)),
        f.reduce({"A": 0}),
        f.normalize(),
        f.transpose(("B", "A")),
    ):
        assert result is not f
    np.testing.assert_array_equal(f.values, before)
    np.testing.assert_array_equal(t, original)  # the caller's array is not captured
    t[0, 0] = 99.0
    np.testing.assert_array_equal(f.values, before)


# ---------------------------------------------------------------------- extreme values
def test_long_products_do_not_underflow():
    """300 factors of probability ~e^-5 each: the plain product is e^-1500 = 0.0 in
    floating point, the scaled one is exact."""
    rng = np.random.default_rng(1)
    logs = [rng.uniform(-6.0, -4.0, size=(2, 3)) for _ in range(300)]
    f = Factor.from_log(("A", "B"), logs[0])
    for lv in logs[1:]:
        f = f * Factor.from_log(("A", "B"), lv)
    np.testing.assert_allclose(f.log_values(), np.sum(logs, axis=0), rtol=1e-12)
    assert np.prod(np.exp(logs), axis=0).max() == 0.0  # what plain arithmetic gives
    np.testing.assert_allclose(
        f.sum_to(("A",)).log_values(), logsumexp(np.sum(logs, axis=0), axis=1), rtol=1e-12
    )


def test_extreme_log_values_survive_sum_and_max():
    logs = np.array([[-1e4, -1e4 - 2.0], [-1e4 - 1.0, -2e4]])
    f = Factor.from_log(("A", "B"), logs)
    np.testing.assert_allclose(f.sum_to(("A",)).log_values(), logsumexp(logs, axis=1), rtol=1e-15)
    np.testing.assert_allclose(f.max_to(("B",)).log_values(), logs.max(axis=0), rtol=1e-15)
    assert f.log_total() == pytest.approx(logsumexp(logs), rel=1e-15)


def test_products_of_reduced_factors_do_not_underflow():
    f = Factor.from_log(("A", "B"), [[0.0, 0.0], [-500.0, -500.0]])
    g = Factor.from_log(("C", "B"), [[0.0, 0.0], [-500.0, -500.0]])
    r = f.reduce({"A": 1}) * g.reduce({"C": 1})
    np.testing.assert_allclose(r.log_values(), [-1000.0, -1000.0], rtol=1e-14)

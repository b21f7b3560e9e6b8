"""The passes over every frame that run a chunk of rows at a time (the chain's reads
after its backward loop, the likelihood factor's scaling): with chunks of a few rows,
so that chunk boundaries fall inside and between sequences, the numbers equal the
junction trees' (an independent computation) and plain numpy's."""

from __future__ import annotations

import numpy as np
import pytest

import dbn
import dbn.interface as interface
from tests.test_chain_reachable import _assert_same, _grammar_spec, _pair, _sequences


@pytest.fixture
def tiny_chunks(monkeypatch):
    # 7 rows of the 5-state chain per chunk (never a divisor of the frames' count)
    monkeypatch.setattr(interface, "_CHUNK_ENTRIES", 37)


def _hmm_spec(K=4, seed=0) -> dict:
    """A plain HMM: the chain's state is the interface, one node (its marginal is
    gamma itself, divided in place)."""
    rng = np.random.default_rng(seed)
    return {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": [str(k) for k in range(K)],
                "previous": ["Q"],
                "initial": {"table": rng.dirichlet(np.ones(K)).tolist()},
                "cpd": {"table": rng.dirichlet(np.ones(K), size=K).tolist()},
            },
            "Y": {
                "type": "gaussian",
                "dim": 2,
                "parents": ["Q"],
                "covariance": "diag",
                "cpd": {
                    "mean": (rng.normal(size=(K, 2)) * 2).tolist(),
                    "cov": (0.5 + rng.random((K, 2))).tolist(),
                },
            },
        },
    }


@pytest.mark.parametrize("spec", [_grammar_spec(), _grammar_spec(fixed=False), _hmm_spec()])
def test_chunked_smoothing_equals_trees(tiny_chunks, spec):
    a, b = _pair(spec)
    assert a.engine.chain is not None
    obs = next(iter(n for n in spec["nodes"] if spec["nodes"][n]["type"] != "discrete"))
    seqs = [{obs: s[obs]} for s in a.sample(5, [9, 4, 1, 7, 12], seed=3)]
    for ra, rb in zip(a.predict_proba(seqs), b.predict_proba(seqs), strict=True):
        _assert_same(ra, rb)
    (sa, la), (sb, lb) = a._e_step(seqs), b._e_step(seqs)
    assert la == pytest.approx(lb, abs=1e-9)
    fa, fb = ({(k, n): v for k in s for n, v in s[k].items()} for s in (sa, sb))
    assert fa.keys() == fb.keys()
    for key, v in fa.items():  # every CPD's expected counts, the Gaussian's statistics
        np.testing.assert_allclose(v, fb[key], atol=1e-9, err_msg=str(key))


def test_chunked_smoothing_equals_one_chunk(monkeypatch):
    """The chunked reads give the numbers of a single chunk over every frame."""
    model = dbn.load(_grammar_spec())
    seqs = _sequences(model, lengths=(9, 4, 1, 7))
    whole = model.predict_proba(seqs)
    monkeypatch.setattr(interface, "_CHUNK_ENTRIES", 37)
    for ra, rb in zip(model.predict_proba(seqs), whole, strict=True):
        _assert_same(ra, rb, tol=1e-15)


@pytest.mark.parametrize("P", [1, 3, 19, 190])
def test_scale_rows_chunks_equal_plain_numpy(monkeypatch, P):
    monkeypatch.setattr(interface, "_CHUNK_ENTRIES", 5 * P + 3)
    rng = np.random.default_rng(P)
    ll = rng.normal(size=(23, P)) * 40
    ll[4] = -np.inf  # nothing explains the row: peak 0, floor 0
    ll[9, 0] = -np.inf  # one impossible configuration: the floor skips it
    scaled, peak, low = interface._scale_rows(ll)
    finite = np.isfinite(ll)
    want_peak = np.where(finite.any(axis=1), np.where(finite, ll, -np.inf).max(axis=1), 0.0)
    want_low = np.where(finite.any(axis=1), np.where(finite, ll, np.inf).min(axis=1), 0.0)
    np.testing.assert_array_equal(peak, want_peak)
    np.testing.assert_array_equal(low, want_low)
    np.testing.assert_allclose(scaled, np.exp(ll - want_peak[:, None]), rtol=1e-15, atol=0)
    assert (scaled[4] == 0).all() and scaled[9, 0] == 0

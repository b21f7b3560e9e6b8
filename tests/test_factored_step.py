"""The chain's step in factored form (dbn._factored): blocks and grouped rank read off
the transition's numbers, each equal to the dense product (plain numpy), and the
engine's posteriors, log P(y) and EM statistics the same on every form its cost model
can pick as on the junction trees (an independent computation)."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import dbn
from dbn._factored import StepOperator
from dbn.errors import ParameterError
from dbn.interface import encode_batch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
from _hhmm_dbn import hhmm_dbn_spec  # noqa: E402

FORMS = ("auto", "dense", "factored")


def _check(pieces, n=5, form="factored", seed=0):
    rng = np.random.default_rng(seed)
    K = sum(pieces[1:], pieces[0])
    S, R = K.shape
    op = StepOperator(pieces, n, form)
    a, w = rng.random((n, S)), rng.random((n, R))
    np.testing.assert_allclose(op.forward(a), a @ K, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(op.backward(w), w @ K.T, rtol=1e-13, atol=1e-15)
    split = np.stack([w @ M.T for M in pieces], axis=1)
    np.testing.assert_allclose(op.backward_pieces(w), split, rtol=1e-13, atol=1e-15)
    out = np.full((n, R), np.nan)  # written wholly, whatever was in it
    np.testing.assert_allclose(op.forward(a, out), a @ K, rtol=1e-13, atol=1e-15)
    return op


def _blocks(rng, shapes, S, R, perm=True):
    """A matrix whose positive entries form blocks of ``shapes``, its rows and columns
    shuffled when ``perm`` (then no block is a contiguous run)."""
    M = np.zeros((S, R))
    r0 = c0 = 0
    for r, c in shapes:
        M[r0 : r0 + r, c0 : c0 + c] = rng.random((r, c)) + 0.1
        r0, c0 = r0 + r, c0 + c
    if perm:
        M = M[rng.permutation(S)][:, rng.permutation(R)]
    return M


def _grouped(rng, S, R, G, H):
    """M(i, j) = u_i C(g(i), h(j)) v_j with random groups."""
    g, h = rng.integers(0, G, S), rng.integers(0, H, R)
    C = rng.random((G, H)) + 0.1
    return rng.random(S)[:, None] * C[g][:, h] * rng.random(R)[None]


@pytest.mark.parametrize("perm", [False, True])
def test_block_matrices_equal_the_dense_product(perm):
    rng = np.random.default_rng(1)
    # two shapes of block, copy entries (1 x 1), a zero row and a zero column
    M = _blocks(rng, [(3, 3)] * 4 + [(2, 4)] * 2 + [(1, 1)] * 5, 23, 26, perm)
    op = _check([M])
    assert op.factored


def test_grouped_rank_matrices_equal_the_dense_product():
    rng = np.random.default_rng(2)
    M = _grouped(rng, 40, 36, 4, 3)
    M[5] = 0.0  # a row that reaches nothing
    op = _check([M], n=200)
    assert op.factored and op.cost < op.dense_cost


def test_sums_of_pieces_and_dense_fallback():
    rng = np.random.default_rng(3)
    S = 30
    pieces = [
        _blocks(rng, [(5, 5)] * 6, S, S, perm=False),
        _grouped(rng, S, S, 6, 6),
        rng.random((S, S)),  # no structure: kept dense
    ]
    _check(pieces)
    _check(pieces, form="auto")
    dense = _check([rng.random((S, S))], form="auto")
    assert not dense.factored and dense.cost == dense.dense_cost
    _check([np.zeros((S, S))])  # nothing reachable


def test_near_proportional_rows_are_not_grouped():
    """Rows that agree only to 1e-9: a grouped form would be wrong at 1e-9, so it is
    refused (the check of the factors) and the step stays exact."""
    rng = np.random.default_rng(4)
    M = _grouped(rng, 20, 20, 2, 2)
    M[3] *= 1 + 1e-9 * rng.random(20)
    op = StepOperator([M], 4, "factored")
    a = rng.random((4, 20))
    np.testing.assert_allclose(op.forward(a), a @ M, rtol=1e-14)


def test_paper_scale_hhmm_is_factored_by_the_cost_model():
    """The dense 10 x 19 HHMM: F2 = 0 is 10 blocks of 19 x 19 (Q1 copied), F2 = 1 a
    rank-10 term (Murphy-Paskin's K J J + K J + K K + K J); the cost model takes it for
    a batch of 40."""
    model = dbn.load(hhmm_dbn_spec())
    eng = model.engine
    mats = eng.chain.matrices(*eng.tables())
    op = eng.step_operator(mats, 40)
    assert op.factored and op.cost < op.dense_cost / 2
    kinds = [(len(t.blocks), t.U is not None, t.dense is not None) for t in op._pieces]
    assert kinds == [(1, False, False), (0, True, False)]
    assert op._pieces[0].blocks[0].mats.shape == (10, 19, 19)
    assert op._pieces[1].U.shape == (190, 10)
    eng.step_form = "bad"
    with pytest.raises(ParameterError, match="step_form"):
        eng.step_operator(mats, 40)


def _small_hhmm(seed=0):
    return hhmm_dbn_spec(K=3, J=4, dim=2, seed=seed)


def _flat_chain(model):
    """The (Q1, Q2) chain with F2 summed into the transition, written by hand."""
    K, J = model.variables["Q1"].card, model.variables["Q2"].card
    a1 = model.cpds["Q1"].table.reshape(K, 2, K)
    a2 = model.cpds["Q2"].table.reshape(J, 2, K, J)
    fe = model.cpds["F2"].table.reshape(K, J, 2)
    trans = np.einsum("kif,kfc,ifcj->kicj", fe, a1, a2).reshape(K * J, K * J)
    start = model.initial_cpds["Q1"].table[0][:, None] * model.initial_cpds["Q2"].table
    return start.reshape(-1), trans


def _flat_posteriors(model, seq):
    """Q1 and Q2 posteriors and log P(y) of one sequence by brute-force forward-
    backward in the log domain over the flat chain."""
    from scipy.special import logsumexp

    start, trans = _flat_chain(model)
    K = model.variables["Q1"].card
    log_b = np.tile(model.cpds["O"].log_likelihood(seq["O"]), (1, K))
    T, S = log_b.shape
    with np.errstate(divide="ignore"):
        lt, ls = np.log(trans), np.log(start)
    la, lb = np.zeros((T, S)), np.zeros((T, S))
    la[0] = ls + log_b[0]
    for t in range(1, T):
        la[t] = logsumexp(la[t - 1][:, None] + lt, axis=0) + log_b[t]
    for t in range(T - 2, -1, -1):
        lb[t] = logsumexp(lt + (log_b[t + 1] + lb[t + 1])[None], axis=1)
    ll = logsumexp(la[-1])
    post = np.exp(la + lb - ll).reshape(T, K, -1)
    return post.sum(2), post.sum(1), ll


@pytest.mark.parametrize("form", FORMS)
def test_engine_forms_equal_the_flat_chain_and_trees(form):
    spec = _small_hhmm()
    model, tree = dbn.load(spec), dbn.load(spec)
    tree.inference_path = "tree"
    model.engine.step_form = form
    seqs = [{"O": s["O"]} for s in model.sample(4, [30, 12, 1, 20], seed=5)]
    got = model.predict_proba(seqs)
    ref = tree.predict_proba(seqs)
    ll = model.log_probability(seqs)
    for k, seq in enumerate(seqs):
        q1, q2, lp = _flat_posteriors(model, seq)
        np.testing.assert_allclose(got[k]["Q1"], q1, atol=1e-10)
        np.testing.assert_allclose(got[k]["Q2"], q2, atol=1e-10)
        np.testing.assert_allclose(got[k]["F2"], ref[k]["F2"], atol=1e-10)
        assert ll[k] == pytest.approx(lp, abs=1e-9)
    batch = encode_batch(model, seqs)
    op = model.engine.step_operator(model.engine.inputs(batch).chain, batch.B)
    assert op.factored == (form == "factored")  # 12 states: the cost model keeps dense


@pytest.mark.parametrize("form", ["dense", "factored"])
def test_engine_forms_give_the_trees_statistics(form):
    spec = _small_hhmm(seed=1)
    model, tree = dbn.load(spec), dbn.load(spec)
    tree.inference_path = "tree"
    model.engine.step_form = form
    seqs = [{"O": s["O"]} for s in model.sample(3, [9, 5, 2], seed=6)]
    sa, la = model._e_step(seqs)
    sb, lb = tree._e_step(seqs)
    assert la == pytest.approx(lb, abs=1e-9)
    for key in sb:
        for name in sb[key]:
            np.testing.assert_allclose(sa[key][name], sb[key][name], atol=1e-9, err_msg=key)


def test_factored_step_under_flushing_likelihoods():
    """Observations far from every mean (log-likelihoods of -1e4 a frame, and far
    apart across states): the scaled passes' certificate still holds on the factored
    step, and log P(y) and the posteriors match the trees."""
    spec = _small_hhmm(seed=2)
    model, tree = dbn.load(spec), dbn.load(spec)
    tree.inference_path = "tree"
    model.engine.step_form = "factored"
    seqs = [{"O": s["O"] * 60.0} for s in model.sample(2, [25, 14], seed=7)]
    np.testing.assert_allclose(model.log_probability(seqs), tree.log_probability(seqs), rtol=1e-12)
    for ra, rb in zip(model.predict_proba(seqs), tree.predict_proba(seqs), strict=True):
        for node in ra:
            np.testing.assert_allclose(ra[node], rb[node], atol=1e-9, err_msg=node)

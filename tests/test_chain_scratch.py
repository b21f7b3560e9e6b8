"""The chain passes' kept work buffers and their loop for a batch of equal lengths:
a result never shares memory with a later call's buffers, and the loop without
slicing gives the numbers of the general one (and the junction trees')."""

from __future__ import annotations

import numpy as np

import dbn
from dbn.interface import encode_batch
from tests.test_chain_chunks import _hmm_spec
from tests.test_chain_reachable import _assert_same, _grammar_spec, _pair, _sequences


def _batch(model, obs, lengths, seed):
    seqs = [{obs: s[obs]} for s in model.sample(len(lengths), list(lengths), seed=seed)]
    return seqs, encode_batch(model, seqs)


def test_results_survive_later_calls():
    """The engine's smoothing and filtering results, read after calls of other shapes
    (which reuse and overwrite its work buffers), are unchanged and equal a fresh
    engine's."""
    for spec in (_grammar_spec(), _hmm_spec()):  # an HMM: gamma formed in the betas
        model = dbn.load(spec)
        obs = "O" if "O" in spec["nodes"] else "Y"
        engine = model.engine
        beliefs = tuple(n for n, v in spec["nodes"].items() if v["type"] == "discrete")
        _, first = _batch(model, obs, [12, 12, 12], 1)
        smoothed = engine.smooth(first, beliefs)
        filtered = engine.forward(first, beliefs)
        kept = [{k: v.copy() for k, v in smoothed.smoothed.items()}, filtered.alpha.copy()]
        for lengths in ([12, 12, 12], [12, 5, 9], [8, 8]):  # in the same memory
            engine.smooth(_batch(model, obs, lengths, 2)[1], beliefs)
            engine.forward(_batch(model, obs, lengths, 2)[1], beliefs)
        fresh = dbn.load(spec).engine
        for v, m in smoothed.smoothed.items():
            np.testing.assert_array_equal(m, kept[0][v])
            np.testing.assert_allclose(m, fresh.smooth(first, beliefs).smoothed[v], atol=1e-12)
        np.testing.assert_array_equal(filtered.alpha, kept[1])


def test_equal_lengths_loop_equals_the_general_one():
    """A batch of equal lengths takes the backward loop without slicing, the same
    sequences beside a shorter one the general loop: the same certified pass (no
    sequence left to the log domain) and posteriors, and the trees' numbers."""
    chain, trees = _pair(_grammar_spec())
    seqs = _sequences(chain, lengths=(9, 9, 9))
    engine = chain.engine
    beliefs = ("Q1", "Q2")
    results = []
    for batch in (encode_batch(chain, seqs), encode_batch(chain, seqs + _sequences(chain, (3,)))):
        inputs = engine.inputs(batch)
        fwd = engine._scaled_forward(batch, inputs)
        bw = engine._chain_backward(batch, inputs, fwd, beliefs, False, np.ones(batch.B))
        assert not bw.uncertain.any()
        rows = np.argsort(batch.order)[:3]  # the three long sequences, in input order
        results.append({v: bw.smoothed[v][:, rows] for v in beliefs})
    for v in beliefs:
        np.testing.assert_allclose(results[0][v], results[1][v], rtol=0, atol=1e-13)
    for a, t in zip(chain.predict_proba(seqs), trees.predict_proba(seqs), strict=True):
        _assert_same(a, t, tol=1e-10)

"""The flattened chain over reachable states (dbn._chain): structural zeros pruned,
finish-flag-like nodes deferred into the next step; every number equal to the
junction trees' (an independent computation) on scaled and log-domain passes."""

from __future__ import annotations

import numpy as np
import pytest

import dbn
from dbn._chain import support
from dbn.cpds.tabular import TabularCPD
from dbn.interface import encode_batch

#: a small grammar HHMM: task k calls only CHILDREN[k] (of J = 5 primitives)
CHILDREN = [[0, 1], [1, 2, 3], [4]]
K, J = 3, 5


def _grammar_spec(fixed: bool = True, seed: int = 0) -> dict:
    """Q1 (tasks), Q2 (primitives), F2 (finished) and a 1-D Gaussian on Q2, as
    models.hhmm compiles them: copy rows fixed, the grammar's zeros fixed when
    ``fixed`` (free zeros otherwise)."""
    rng = np.random.default_rng(seed)
    allowed = np.zeros((K, J), bool)
    for k, ch in enumerate(CHILDREN):
        allowed[k, ch] = True

    def rows(mask):
        r = rng.dirichlet(np.ones(J), size=mask.shape[0]) * mask
        return r / r.sum(axis=1, keepdims=True)

    A1 = rng.dirichlet(np.ones(K), size=K)
    q1 = [np.eye(K)[i] if f == 0 else A1[i] for i in range(K) for f in (0, 1)]
    q1_fixed = [[f == 0] * K for i in range(K) for f in (0, 1)]
    pi2 = rows(allowed)
    A2 = np.stack([rows(np.repeat(allowed[k][None], J, axis=0)) for k in range(K)])
    q2, q2_fixed = [], []
    for i in range(J):
        for f in (0, 1):
            for k in range(K):
                q2.append(A2[k, i] if f == 0 else pi2[k])
                q2_fixed.append((~allowed[k]).tolist() if fixed else [False] * J)
    term = rng.uniform(0.1, 0.4, size=(K, J))
    return {
        "kind": "dbn",
        "nodes": {
            "Q1": {
                "type": "discrete",
                "states": [f"t{k}" for k in range(K)],
                "previous": ["Q1", "F2"],
                "initial": {"table": rng.dirichlet(np.ones(K)).tolist()},
                "cpd": {"table": np.array(q1).tolist(), "fixed": q1_fixed},
            },
            "Q2": {
                "type": "discrete",
                "states": [f"p{j}" for j in range(J)],
                "parents": ["Q1"],
                "previous": ["Q2", "F2"],
                "initial": {
                    "table": pi2.tolist(),
                    "fixed": (~allowed if fixed else np.zeros_like(allowed)).tolist(),
                },
                "cpd": {"table": np.array(q2).tolist(), "fixed": q2_fixed},
            },
            "F2": {
                "type": "discrete",
                "states": ["no", "yes"],
                "parents": ["Q1", "Q2"],
                "cpd": {"table": np.stack([1 - term, term], -1).reshape(K * J, 2).tolist()},
            },
            "O": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["Q2"],
                "cpd": {"mean": np.arange(J, dtype=float)[:, None].tolist(), "cov": [[[0.6]]] * J},
            },
        },
    }


def _pair(spec, path_a="chain", path_b="tree"):
    a, b = dbn.load(spec), dbn.load(spec)
    a.inference_path, b.inference_path = path_a, path_b
    return a, b


def _sequences(model, lengths=(9, 4, 1, 7), seed=3):
    return [{"O": s["O"]} for s in model.sample(len(lengths), list(lengths), seed=seed)]


def _assert_same(res_a, res_b, tol=1e-10):
    assert res_a.keys() == res_b.keys()
    for k in res_a:
        np.testing.assert_allclose(res_a[k], res_b[k], atol=tol, err_msg=k)


def test_support_counts_free_zeros_as_possible():
    table = np.array([[0.0, 1.0], [0.5, 0.5]])
    free = TabularCPD("A", table, ["P"], [2])
    assert support(free).all()  # EM (a prior) may make the zero positive
    fixed = TabularCPD("A", table, ["P"], [2], fixed=[[True, False], [False, False]])
    assert support(fixed).tolist() == [[False, True], [True, True]]
    frozen = TabularCPD("A", table, ["P"], [2], frozen=True)
    assert support(frozen).tolist() == [[False, True], [True, True]]


def test_grammar_zeros_are_pruned_and_finish_flag_deferred():
    model = dbn.load(_grammar_spec())
    chain = model.engine.chain
    assert chain is not None and chain.deferred == ("F2",)
    assert chain.interface == ("Q1", "Q2")
    # reachable (task, primitive) pairs: the children of each task, counted by hand
    assert chain.n_J == chain.n_I == sum(len(c) for c in CHILDREN)
    pairs = {(int(k), int(j)) for k, j in zip(*np.unravel_index(chain.R_J, (K, J)), strict=True)}
    assert pairs == {(k, j) for k, ch in enumerate(CHILDREN) for j in ch}
    # free zeros: nothing pruned
    free = dbn.load(_grammar_spec(fixed=False)).engine.chain
    assert free.n_J == K * J


@pytest.mark.parametrize("fixed", [True, False])
def test_reduced_chain_equals_trees(fixed):
    a, b = _pair(_grammar_spec(fixed))
    seqs = _sequences(a)
    for ra, rb in zip(a.predict_proba(seqs), b.predict_proba(seqs), strict=True):
        _assert_same(ra, rb)
    for ra, rb in zip(a.filter(seqs), b.filter(seqs), strict=True):
        _assert_same(ra, rb)
    np.testing.assert_allclose(a.log_probability(seqs), b.log_probability(seqs), atol=1e-10)


def test_reduced_chain_statistics_equal_trees():
    """Expected counts of every CPD (the deferred F2's too: its last frames have no
    step after them) and the Gaussian's sufficient statistics."""
    a, b = _pair(_grammar_spec())
    seqs = _sequences(a, lengths=(8, 8, 3, 1, 5))
    sa, la = a._e_step(seqs)
    sb, lb = b._e_step(seqs)
    assert la == pytest.approx(lb, abs=1e-9)
    assert sa.keys() == sb.keys()
    for key in sa:
        for name in sa[key]:
            np.testing.assert_allclose(sa[key][name], sb[key][name], atol=1e-9, err_msg=key)


def test_observed_finish_flag_is_carried_in_the_state():
    """Evidence on a deferred node: the chain keeps it as a state for that batch."""
    a, b = _pair(_grammar_spec())
    seqs = a.sample(3, [6, 5, 2], seed=4)
    obs = [
        {"O": s["O"], "F2": np.where(np.arange(len(s["F2"])) % 2 == 0, s["F2"], -1)} for s in seqs
    ]
    for ra, rb in zip(a.predict_proba(obs), b.predict_proba(obs), strict=True):
        _assert_same(ra, rb)
    sa, _ = a._e_step(obs)
    sb, _ = b._e_step(obs)
    for key in sa:
        for name in sa[key]:
            np.testing.assert_allclose(sa[key][name], sb[key][name], atol=1e-9, err_msg=key)


def test_log_domain_chain_equals_trees():
    """The exact (log-domain) chain passes, used for sequences the scaled pass cannot
    certify, on the reduced and deferred chain."""
    a, b = _pair(_grammar_spec())
    seqs = _sequences(a, lengths=(7, 3, 1))
    eng = a.engine
    batch = encode_batch(a, seqs)
    nodes = a.hidden_nodes
    exact = eng._exact_smooth(batch, eng.inputs(batch), nodes, True)
    ref = b.engine.smooth(encode_batch(b, seqs), beliefs=nodes, stats=True)
    np.testing.assert_allclose(exact.log_lik, ref.log_lik, atol=1e-10)
    _assert_same(exact.smoothed, ref.smoothed)
    _assert_same(exact.posteriors, ref.posteriors)
    _assert_same(exact.counts, ref.counts, tol=1e-9)
    log_alpha, log_c, filtered = eng._exact_forward(batch, eng.inputs(batch), nodes)
    _assert_same(filtered, b.engine.forward(encode_batch(b, seqs), beliefs=nodes).filtered)


def test_auto_picks_the_reduced_chain_and_tree_stays_selectable():
    model = dbn.load(_grammar_spec())
    assert model.inference_path == "auto" and model.engine.chain is not None
    model.inference_path = "tree"
    assert model.engine.chain is None


def test_support_change_rebuilds_the_reachable_set():
    """A CPD replaced with one whose zeros are free again: the next call reaches more."""
    a, b = _pair(_grammar_spec(), "chain", "tree")
    seqs = _sequences(a)
    a.predict_proba(seqs)
    free = _grammar_spec(fixed=False)["nodes"]["Q2"]
    cpd = a.cpds["Q2"]
    table = np.array(free["cpd"]["table"])
    table = 0.9 * table + 0.1 / J  # every primitive now possible in every task
    a.cpds["Q2"] = TabularCPD("Q2", table, cpd.parents, cpd.parent_cards)
    b.cpds["Q2"] = TabularCPD("Q2", table, cpd.parents, cpd.parent_cards)
    for ra, rb in zip(a.predict_proba(seqs), b.predict_proba(seqs), strict=True):
        _assert_same(ra, rb)


@pytest.mark.parametrize("seed", range(6))
def test_random_2tbns_build_and_equal_trees_on_the_chain(seed):
    """Random 2TBNs with three hidden nodes (random_dbn(seed 0, n_hidden=3) has a
    deferred node that no other deferred node depends on: building its chain raised an
    einsum error) give the trees' posteriors and log P on the chain."""
    from dbn_helpers import random_dbn

    chain = random_dbn(np.random.default_rng(seed), n_hidden=3)
    tree = random_dbn(np.random.default_rng(seed), n_hidden=3)
    chain.inference_path, tree.inference_path = "chain", "tree"
    seqs = chain.sample(3, [7, 4, 1], seed=seed)
    seqs = [{k: v for k, v in s.items() if k not in chain.hidden_nodes} for s in seqs]
    for ra, rb in zip(chain.predict_proba(seqs), tree.predict_proba(seqs), strict=True):
        _assert_same(ra, rb)
    np.testing.assert_allclose(chain.log_probability(seqs), tree.log_probability(seqs), atol=1e-10)

"""The static query path batched by tree level (dbn/_levels.py) against brute-force
enumeration and against the message schedule, on both paths the cost model can pick.

The level pass is HUGIN's (multiply upward, divide downward) over one flat array of
every clique's table, a Python loop over the tree's depth; the message pass is
Shafer-Shenoy, one contraction per message.  They share no code beyond the compiled
tree, so agreement to rounding between them, and with enumeration, checks both.
"""

from __future__ import annotations

from pathlib import Path

import networkx as nx
import numpy as np
import pytest

import dbn
from dbn.enumeration import Enumeration
from dbn.errors import ZeroProbabilityError
from dbn.readwrite import read_bif
from tests.netgen import network_spec, random_evidence, random_network

BIF = Path(__file__).parent / "data" / "bif"
NETWORKS = ["asia", "cancer", "earthquake", "sachs", "survey", "child", "insurance", "alarm"]


def _factors(bn, records, soft=None):
    cols, n, _ = bn._batch(records)
    factors, _ = bn._factors(cols, n, soft)
    return factors, n


def _random_records(rng, bn, n_records, n_observed):
    nodes = list(bn.layout.table_of)
    records = [{}]
    for _ in range(n_records - 1):
        chosen = rng.choice(len(nodes), size=min(n_observed, len(nodes)), replace=False)
        records.append({nodes[i]: int(rng.integers(bn.variables[nodes[i]].card)) for i in chosen})
    return records


@pytest.mark.parametrize("name", NETWORKS)
def test_levels_equal_messages_on_the_literature_networks(name):
    bn = dbn.load(read_bif(BIF / f"{name}.bif"))
    nodes = tuple(bn.layout.table_of)
    rng = np.random.default_rng(7)
    records = _random_records(rng, bn, 6, 3)
    target = nodes[len(nodes) // 2]
    soft = {target: rng.random((6, bn.variables[target].card)) + 0.05}
    for kw in ({}, {"soft": soft}):
        factors, n = _factors(bn, records, **kw)
        lz_l, m_l = bn.tree.query(factors, n, [(v,) for v in nodes], path="levels")
        lz_m, m_m = bn.tree.query(factors, n, [(v,) for v in nodes], path="messages")
        ok = np.isfinite(lz_m)
        np.testing.assert_array_equal(np.isfinite(lz_l), ok)
        np.testing.assert_allclose(lz_l[ok], lz_m[ok], rtol=0, atol=1e-10)
        for v, a, b in zip(nodes, m_l, m_m, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=f"{name} {v}")
        up_l, none = bn.tree.query(factors, n, None, path="levels")
        assert none is None
        np.testing.assert_allclose(up_l[ok], lz_m[ok], rtol=0, atol=1e-10)


@pytest.mark.parametrize("seed", range(12))
def test_levels_match_enumeration_on_random_networks_with_zeros(seed):
    rng = np.random.default_rng(seed)
    cpds = random_network(rng, int(rng.integers(4, 9)), max_parents=3, zero_fraction=0.25)
    bn = dbn.load(network_spec(cpds))
    oracle = Enumeration(cpds)
    nodes = tuple(bn.layout.table_of)
    records = [random_evidence(rng, cpds, int(rng.integers(0, 4))) for _ in range(5)]
    factors, n = _factors(bn, records)
    log_z, marg = bn.tree.query(factors, n, [(v,) for v in nodes], path="levels")
    for i, record in enumerate(records):
        expected = oracle.log_probability(record)
        if not np.isfinite(expected):  # impossible evidence: -inf and a zero row
            assert log_z[i] == -np.inf
            assert all(not m[i].any() for m in marg)
            continue
        assert log_z[i] == pytest.approx(expected, abs=1e-10)
        exact = oracle.marginals(record)
        for v, m in zip(nodes, marg, strict=True):
            np.testing.assert_allclose(m[i], exact[v], rtol=0, atol=1e-12, err_msg=v)


def test_disconnected_components_and_a_single_clique():
    # two components (joined by an empty separator) and a one-clique network
    cpds = random_network(np.random.default_rng(3), 3, max_parents=1, prefix="A")
    cpds += random_network(np.random.default_rng(4), 3, max_parents=1, prefix="B")
    for network in (cpds, cpds[:2]):
        bn = dbn.load(network_spec(network))
        oracle = Enumeration(network)
        record = {network[-1].child: 1}
        factors, n = _factors(bn, [record])
        nodes = [(v,) for v in bn.layout.table_of]
        log_z, marg = bn.tree.query(factors, n, nodes, path="levels")
        assert log_z[0] == pytest.approx(oracle.log_probability(record), abs=1e-12)
        exact = oracle.marginals(record)
        for v, m in zip(bn.layout.table_of, marg, strict=True):
            np.testing.assert_allclose(m[0], exact[v], rtol=0, atol=1e-12)


def test_the_loop_is_over_the_trees_radius_not_its_cliques():
    bn = dbn.load(read_bif(BIF / "alarm.bif"))
    tree = bn.tree
    factors, n = _factors(bn, [{}])
    result = tree.calibrate_levels(factors, n)
    graph = nx.Graph([(c, p) for c, p in tree.parent.items() if p is not None])
    # rooted at the centre: as many levels below the root as the tree's radius
    assert len(result.plan.levels) == nx.radius(graph)
    assert len(result.plan.levels) < len(tree.cliques) / 3
    # alarm's 27 small cliques: the cost model picks the level path
    present = tuple(f is not None for f in factors)
    assert tree._levels_cheaper(present, 4, True)


def test_marginals_and_log_probability_go_through_the_query_path():
    bn = dbn.load(read_bif(BIF / "asia.bif"))
    records = [{"smoke": "yes"}, {"xray": "yes", "dysp": "no"}]
    got = bn.marginals(records)
    factors, n = _factors(bn, records)
    nodes = tuple(bn.layout.table_of)
    _, expected = bn.tree.query(factors, n, [(v,) for v in nodes], path="messages")
    for i in range(2):
        for v, m in zip(nodes, expected, strict=True):
            np.testing.assert_allclose(got[i][v], m[i], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="path must be"):
        bn.tree.query(factors, n, [(v,) for v in nodes], path="fast")


def test_impossible_evidence_is_named_on_the_query_path():
    cpds = random_network(np.random.default_rng(0), 4, zero_fraction=0.0)
    spec = network_spec(cpds)
    spec["nodes"]["X1"]["parents"] = ["X0"]
    spec["nodes"]["X1"]["cpd"] = {"table": [[1.0, 0.0], [0.0, 1.0]]}
    spec["nodes"]["X0"]["states"] = ["s0", "s1"]
    spec["nodes"]["X0"]["cpd"] = {"table": [0.5, 0.5]}
    spec["nodes"]["X1"]["states"] = ["s0", "s1"]
    for node in ("X2", "X3"):  # keep the rest consistent with X0, X1's cards
        spec["nodes"][node]["parents"] = []
        card = len(spec["nodes"][node]["states"])
        spec["nodes"][node]["cpd"] = {"table": (np.ones(card) / card).tolist()}
    bn = dbn.load(spec)
    with pytest.raises(ZeroProbabilityError, match="record 1"):
        bn.marginals([{"X0": "s0"}, {"X0": "s0", "X1": "s1"}])
    with pytest.raises(ZeroProbabilityError, match="record 0"):
        bn.log_probability([{"X0": "s1", "X1": "s0"}])


@pytest.mark.parametrize("name", ["asia", "child", "alarm"])
def test_family_marginals_equal_on_both_paths_and_em_follows(name):
    bn = dbn.load(read_bif(BIF / f"{name}.bif"))
    families = list(bn.layout.family.values())
    records = _random_records(np.random.default_rng(2), bn, 12, 3)
    factors, n = _factors(bn, records)
    possible = np.isfinite(bn.tree.calibrate(factors, n).log_z)
    records = [r for r, ok in zip(records, possible, strict=True) if ok][:5]
    factors, n = _factors(bn, records)
    _, by_levels = bn.tree.query(factors, n, families, path="levels")
    cal = bn.tree.calibrate(factors, n)
    for fam, got in zip(families, by_levels, strict=True):
        np.testing.assert_allclose(got, cal.belief(fam), rtol=0, atol=1e-12, err_msg=str(fam))
    # family_marginals (the EM statistics' posteriors) go through the query path
    fm = bn.family_marginals(records)
    for node, fam in bn.layout.family.items():
        np.testing.assert_allclose(
            fm[3][node], cal.belief(fam)[3], rtol=0, atol=1e-12, err_msg=node
        )
